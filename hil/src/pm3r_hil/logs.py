"""Logging for the command-line entries: -v/--verbose and -q/--quiet, one handler on stderr.

Library modules only log (logging.getLogger(__name__); runner's `.tx`/`.rx` children carry
every frame sent and received, at DEBUG); configure() is called once by each program's main.
The PASS/FAIL table and the summaries are the programs' output and go to stdout, not here.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import Final

ROOT: Final = "pm3r_hil"


def add_verbosity_options(parser: argparse.ArgumentParser) -> None:
    """-v/--verbose (repeatable) and -q/--quiet, which exclude each other."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="more messages on stderr: -v what is being done, -vv every CAN frame too",
    )
    group.add_argument(
        "-q", "--quiet", action="store_true", help="errors only on stderr (no progress lines)"
    )


def level_of(verbose: int, quiet: bool) -> int:
    """WARNING by default, INFO for -v, DEBUG for -vv and more, ERROR for --quiet."""
    if quiet:
        return logging.ERROR
    return {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)


def verbosity_argv(verbose: int, quiet: bool) -> list[str]:
    """The same options for a child program (the exchange inside the VM)."""
    return ["--quiet"] if quiet else ["-v"] * verbose


class _Stderr(logging.StreamHandler):  # type: ignore[type-arg]
    """A handler on whatever sys.stderr is when a record comes (a test's capture included)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


class _Format(logging.Formatter):
    """`PROG: message` for information, `PROG: warning: message` and `PROG: error: message`
    as the programs wrote them before; at DEBUG the logger's name too."""

    def __init__(self, prog: str) -> None:
        super().__init__()
        self.prog = prog

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.levelno >= logging.WARNING:
            text = f"{record.levelname.lower()}: {text}"
        elif record.levelno < logging.INFO:
            text = f"{record.name}: {text}"
        return f"{self.prog}: {text}"


def configure(prog: str, verbose: int = 0, quiet: bool = False) -> int:
    """The package's messages at that verbosity on stderr, prefixed with prog; replaces what an
    earlier call set up (a program's main may run more than once in a process). Returns the
    level."""
    level = level_of(verbose, quiet)
    logger = logging.getLogger(ROOT)
    for old in [h for h in logger.handlers if isinstance(h, _Stderr)]:
        logger.removeHandler(old)
    handler = _Stderr(sys.stderr)
    handler.setFormatter(_Format(prog))
    logger.addHandler(handler)
    logger.setLevel(level)
    return level
