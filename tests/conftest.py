"""Shared by the pytest suites below tests/ (tests/python, tests/hil): no silent skip in CI, and
pm3r-hil installed on its own (the fixtures installed_hil and run_installed), and a synthetic
servo log of a known machine (write_servo_log).

With CI=true in the environment, a test that is skipped (a skip mark, pytest.skip, a module
skipped at collection) fails instead, unless its node id is listed in tests/allowed_skips.txt
with the reason it may be skipped there. Expected failures (xfail) are not skips. Outside CI a
skip stays a skip, so that a run outside make, without the programs it sets, still says why.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Generator
from pathlib import Path
from typing import Any

import pytest

ALLOWED_SKIPS = Path(__file__).resolve().parent / "allowed_skips.txt"
TOP = Path(__file__).resolve().parents[1]
# The wheels of pm3r-hil's dependencies (and setuptools, its build backend), as pinned by
# hil/requirements.txt: `make deps` downloads them (build/.deps-wheels in the top Makefile).
WHEELS = Path(os.environ.get("PM3R_WHEELS", TOP / "build" / "wheels"))


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() == "true"


def load_allowed(path: Path) -> dict[str, str]:
    """Node id -> reason, from lines `NODE_ID REASON...` (blank lines and # comments ignored).
    A line without a reason, or a node id listed twice, is refused."""
    allowed: dict[str, str] = {}
    if not path.is_file():
        return allowed
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        node, _, reason = line.partition(" ")
        if not reason.strip():
            raise pytest.UsageError(f"{path}:{n}: {node}: no reason given for the allowed skip")
        if node in allowed:
            raise pytest.UsageError(f"{path}:{n}: {node} listed twice")
        allowed[node] = reason.strip()
    return allowed


def _refuse(report: pytest.TestReport | pytest.CollectReport, allowed: dict[str, str]) -> None:
    """Turns a skip that is not allowed into a failure that says so."""
    if not (in_ci() and report.skipped) or hasattr(report, "wasxfail"):
        return
    if report.nodeid in allowed:
        return
    why = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    report.outcome = "failed"
    report.longrepr = (
        f"skipped in CI ({why}), and {report.nodeid} is not in {ALLOWED_SKIPS.name}: "
        "fix the cause, or list it there with the reason it may be skipped"
    )


_ALLOWED = pytest.StashKey[dict[str, str]]()


def pytest_configure(config: pytest.Config) -> None:
    config.stash[_ALLOWED] = load_allowed(ALLOWED_SKIPS)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    report = yield
    _refuse(report, item.config.stash[_ALLOWED])
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(
    collector: pytest.Collector,
) -> Generator[None, pytest.CollectReport, pytest.CollectReport]:
    report = yield
    _refuse(report, collector.config.stash[_ALLOWED])
    return report


@pytest.fixture(scope="session")
def installed_hil(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with `pip install ./hil` in it, dependencies and all, offline from WHEELS:
    no .pth and no system site-packages, so it sees nothing of the project venv, and what
    hil/pyproject.toml does not declare is missing. Returns the venv's folder."""
    if not any(WHEELS.glob("*.whl")):
        pytest.fail(f"no wheels in {WHEELS}: make build/.deps-wheels downloads them")
    work = tmp_path_factory.mktemp("install")
    source = work / "hil"
    # A copy with its data links resolved (as an sdist would be), without the editable
    # install's metadata.
    shutil.copytree(
        TOP / "hil", source, ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "build")
    )
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python")]
    pip += ["--disable-pip-version-check", "--no-cache-dir"]
    # --no-compile: byte-compiling every module of the dependencies (numpy, matplotlib) was
    # two thirds of the install's time (20 s against 7 s here; 100 s in the guest), and none
    # of it is checked: the interpreter compiles what the tests import.
    install = ["install", "-q", "--no-compile", "--no-index", "--find-links", str(WHEELS)]
    done = subprocess.run(
        [*pip, *install, str(source)],
        capture_output=True,
        text=True,
        check=False,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return venv


# One command of the fresh venv: (cwd, program in its bin/, arguments..., timeout=s).
InstalledRun = Callable[..., subprocess.CompletedProcess[str]]


@pytest.fixture(scope="session")
def run_installed(installed_hil: Path) -> InstalledRun:
    """Runs a program of installed_hil's bin/ (pm3r-hil, python) in cwd as a user of the
    installed package would, with none of the project's PM3R_ variables; whatever its exit."""

    def run(
        cwd: Path, program: str, *argv: str, timeout: float = 120.0
    ) -> subprocess.CompletedProcess[str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("PM3R_")}
        cmd = [str(installed_hil / "bin" / program), *argv]
        where: dict[str, Any] = {"cwd": cwd, "env": env, "timeout": timeout}
        return subprocess.run(cmd, capture_output=True, text=True, check=False, **where)

    return run


# Writes FOLDER/servo.csv: (reference, true machine, trajectory, folder, n=samples or None).
ServoLogWriter = Callable[..., None]


@pytest.fixture(scope="session")
def write_servo_log() -> ServoLogWriter:
    """A synthetic servo log (pm3r-ident's input): what ideal drives would log on a known
    machine at 1 kHz, each motor's encoder angle (the reference's theta, quantised to the
    default 2^20 counts a turn) and the mean torque over each setpoint period (the true
    machine's Y p at the period's middle), as the commanded and the motor torque alike. The
    whole trajectory (n: its first n + 1 samples), into folder/servo.csv."""
    import numpy as np  # noqa: PLC0415  (only the suites that write logs need it)

    from pm3r_hil.model.params_layout import ParamsStruct  # noqa: PLC0415
    from pm3r_hil.model.reference import Reference, Trajectory  # noqa: PLC0415
    from pm3r_hil.run.exchange import SERVO_CSV_HEADER  # noqa: PLC0415

    rate, cpr = 1000.0, 2**20  # Hz, setpoints; counts per motor turn (the plant's default)

    def write(
        ref: Reference, truth: ParamsStruct, traj: Trajectory, folder: Path, n: int | None = None
    ) -> None:
        p = ref.id_vector(truth)
        count = int(traj.duration * rate) if n is None else n
        lines = [SERVO_CSV_HEADER]
        for k in range(count + 1):
            t = k / rate
            theta = ref.evaluate(truth, traj.sample(t)).theta
            theta = np.round(theta * cpr / (2.0 * math.pi)) * 2.0 * math.pi / cpr
            mid = traj.sample(max(t - 0.5 / rate, 0.0))
            tau = ref.id_regressor(truth, mid.phi, mid.dphi, mid.ddphi) @ p
            cells = [f"{t:.6f}", *(f"{v:.10g}" for v in theta), *(f"{v:.10g}" for v in tau)]
            lines.append(",".join([*cells, *(f"{v:.10g}" for v in tau)]))
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "servo.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")

    return write
