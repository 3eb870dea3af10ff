"""What every part of `make bench` shares: the tree's paths, the implementations the host part
times, the firmware scripts' target folders, BenchError and the way a program is run."""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, Final

TOOLS: Final = Path(__file__).resolve().parent.parent
TOP: Final = TOOLS.parent
PARAMS: Final = TOP / "host" / "params"
DEFAULT_MACHINE: Final = PARAMS / "default.json"
MISMATCH: Final = PARAMS / "mismatch.json"
# The identification part's trajectories for the identified model's prediction (not the
# excitation).
IDENT_TRAJECTORIES: Final = ("coning", "random_sines")

IMPLS: Final = ("f32_full", "f32_fast", "q31_full", "q31_fast", "ref")
IMPL_LABEL: Final = {
    "f32_full": "float core, full path",
    "f32_fast": "float core, fast path",
    "q31_full": "fixed-point core, full path",
    "q31_fast": "fixed-point core, fast path",
    "ref": "Eigen reference (double)",
}
# tools/NAME.py (the firmware engineers' scripts, not typed): imported by name (tools/ is on
# the path wherever this package is found).
FW_ICOUNT: Final[ModuleType] = importlib.import_module("fw_icount")
FW_REPORT: Final[ModuleType] = importlib.import_module("fw_report")
FW_TARGETS: Final[ModuleType] = importlib.import_module("fw_targets")
# Each CPU's folder, firmware/targets/CPU/target.mk: its name, variants and goals.
TARGET_FOLDERS: Final[dict[str, Any]] = dict(FW_TARGETS.load())
CPU_NAME: Final[dict[str, str]] = {cpu: str(t.name) for cpu, t in TARGET_FOLDERS.items()}


class BenchError(Exception):
    """A part of the benchmark could not be run."""


def run(cmd: Sequence[str], timeout: float, **kw: Any) -> subprocess.CompletedProcess[str]:
    """cmd to its end; BenchError if it could not start, did not finish or exited non-zero."""
    try:
        res = subprocess.run(
            list(cmd), capture_output=True, text=True, timeout=timeout, check=False, **kw
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BenchError(f"{Path(cmd[0]).name}: {exc}") from exc
    if res.returncode != 0:
        tail = (res.stderr.strip() or res.stdout.strip())[-1500:]
        raise BenchError(f"{' '.join(cmd[:3])} ...: exit {res.returncode}: {tail}")
    return res


def pm3r_hil(
    args: argparse.Namespace, command: str, folder: Path, stream: tuple[float, float], *options: str
) -> list[str]:
    """`pm3r-hil COMMAND OPTIONS` into folder on the bench's bus (--hil-bus) and drive (--drive),
    quietly and without plots; stream: (setpoints per s of trajectory, s of trajectory)."""
    rate, duration = stream
    cmd = [str(args.hil_cli), command, *options, "--rate", repr(float(rate))]
    cmd += ["--duration", repr(float(duration)), "--bus", str(args.hil_bus), "--out", str(folder)]
    cmd += ["--no-plots", "--quiet"]
    if args.drive is not None:
        cmd += ["--drive", str(args.drive)]
    return cmd


def run_logged(
    cmd: Sequence[str], what: str, log: Path, out: Path, timeout: float
) -> subprocess.CompletedProcess[str]:
    """cmd to its end whatever its exit, what it printed written to log; matplotlib's cache in
    out unless MPLCONFIGDIR says where. BenchError (naming what) if it could not start or did
    not finish."""
    env = dict(os.environ)
    env.setdefault("MPLCONFIGDIR", str(out / "mplconfig"))
    try:
        res = subprocess.run(
            list(cmd), capture_output=True, text=True, timeout=timeout, check=False, env=env
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BenchError(f"{what} did not finish: {exc}") from exc
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text(res.stdout + res.stderr, encoding="utf-8")
    return res


def exit_text(what: str, res: subprocess.CompletedProcess[str]) -> str:
    """A program that left no result: its exit status and the end of what it printed."""
    tail = (res.stderr.strip() or res.stdout.strip())[-800:]
    return f"{what} exit {res.returncode}: {tail}"
