"""Every top-level make target works from a clean clone: what its recipes run from the build tree
is among its prerequisites, so that no target relies on one that happened to run before it.

A clean clone is simulated by pointing BUILD at an empty folder inside build/ and asking make
what it would do (make -n, nothing is run): the recipes it prints and the targets it considers
(--debug=v). A path in a recipe that make knows how to build must be a prerequisite of the
target; a recipe that runs a program of the project venv must have the venv stamp
($(BUILD)/.deps-venv) among its prerequisites. A program a tool finds by itself (not named in a
recipe) cannot be seen this way: the tools are given their programs by option or variable
(`make bench` gives tools/bench_run.py pm3r-ref by --ref-cli, which then sets PM3R_REF_CLI)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

TOP = Path(__file__).resolve().parents[2]
# Targets that build nothing and run nothing from the build tree.
NOT_BUILDING = frozenset({"help", "clean"})
CONSIDERING = re.compile(r"Considering target file '([^']+)'")


def _env() -> dict[str, str]:
    # Run as a fresh make, not as part of the one that runs this suite (its jobserver, -k, -n).
    drop = {"MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES", "MAKE_TERMOUT", "MAKE_TERMERR"}
    return {k: v for k, v in os.environ.items() if k not in drop}


@pytest.fixture(scope="module")
def build() -> Iterator[str]:
    """An empty build folder (relative, as BUILD is), removed afterwards: firmware.mk writes
    its flag files at parse time, even under make -n."""
    rel = f"build/clean-clone-{uuid.uuid4().hex[:8]}"
    yield rel
    shutil.rmtree(TOP / rel, ignore_errors=True)


def _make(build: str, *argv: str) -> str:
    done = subprocess.run(
        ["make", "-n", "-C", str(TOP), f"BUILD={build}", *argv],
        capture_output=True,
        text=True,
        check=False,
        env=_env(),
        timeout=120,
    )
    assert done.returncode == 0, f"make -n {' '.join(argv)}: {done.stderr[-2000:]}"
    return done.stdout


def _database(build: str) -> tuple[list[str], set[str]]:
    """The phony targets (the top-level ones) and every file target make has a rule for."""
    text = _make(build, "-p", "help")
    phony: list[str] = []
    files: set[str] = set()
    not_target = False
    for line in text.splitlines():
        if line.startswith("# Not a target"):
            not_target = True
            continue
        m = re.match(r"^([^\s#:=][^:=]*?):(?!=)(.*)$", line)
        if m is None:
            continue
        names, rest = m.group(1).split(), m.group(2)
        if names == [".PHONY"]:
            phony = rest.split()
        elif not not_target:
            files.update(n for n in names if "%" not in n and n.startswith(build + "/"))
        not_target = False
    return phony, files


def _paths(recipes: str, build: str) -> set[str]:
    """Every path under the build folder a recipe names (absolute through $(CURDIR) or not).
    A compiler's -D definition is left out: a path there is what the compiled program runs later
    (tests/unit/test_drive_cli.c runs pm3r-drive), and the target that runs it must have it."""
    found = set()
    recipes = re.sub(r"(^|\s)-D\S+", " ", recipes)
    path = rf"(?:{re.escape(str(TOP))}/)?({re.escape(build)}/[^\s'\":;,)]+)"
    for m in re.finditer(path, recipes):
        found.add(m.group(1).rstrip("/"))
    return found


@pytest.fixture(scope="module")
def database(build: str) -> tuple[list[str], set[str]]:
    return _database(build)


def test_the_database_is_read(database: tuple[list[str], set[str]], build: str) -> None:
    # The parse this file's checks rest on: the top-level targets and the programs they build.
    phony, files = database
    assert {"bench", "hil", "sim", "test", "firmware", "ident"} <= set(phony)
    assert {f"{build}/host/pm3r-ref", f"{build}/host/libpm3r_ref.so"} <= files


def _targets() -> list[str]:
    # Collected at import time from the Makefile itself, in a build folder of its own.
    rel = f"build/clean-clone-{uuid.uuid4().hex[:8]}"
    try:
        done = subprocess.run(
            ["make", "-n", "-p", "-C", str(TOP), f"BUILD={rel}", "help"],
            capture_output=True,
            text=True,
            check=False,
            env=_env(),
            timeout=120,
        )
    finally:
        shutil.rmtree(TOP / rel, ignore_errors=True)
    for line in done.stdout.splitlines():
        if line.startswith(".PHONY:"):
            return sorted(set(line.split()[1:]) - NOT_BUILDING)
    return []


@pytest.mark.parametrize("target", _targets())
def test_target_has_what_its_recipes_run(
    target: str, build: str, database: tuple[list[str], set[str]]
) -> None:
    _, files = database
    trace = _make(build, "--debug=v", target)
    considered = set(CONSIDERING.findall(trace))
    recipes = "\n".join(
        line for line in _make(build, target).splitlines() if not line.startswith("make")
    )
    missing = sorted(p for p in _paths(recipes, build) if p in files and p not in considered)
    assert not missing, f"make {target} runs or reads {missing} without depending on them"
    if re.search(r"(^|[\s/])\.venv/bin/", recipes, re.MULTILINE):
        assert f"{build}/.deps-venv" in considered, f"make {target} runs .venv without its stamp"
