"""pm3r-hil installed on its own (`pip install ./hil` into a fresh venv with its dependencies,
tests/conftest.py's installed_hil, run by run_installed) runs the main job's open-loop check on
this bus: the three drives on coning, checked against the reference. What is not package data
is given by option (the reference library, pm3r-drive), as a user of the installed package
gives it."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable
from pathlib import Path

from conftest import CHANNEL, _drive_program

from pm3r_hil.model.reference import default_library_path


def test_installed_pm3r_hil_runs_on_the_bus(
    run_installed: Callable[..., subprocess.CompletedProcess[str]], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    argv = ["run", "--bus", "native", "--channel", CHANNEL, "--trajectory", "coning"]
    argv += ["--duration", "0.2", "--no-plots", "--ref-lib", str(default_library_path())]
    argv += ["--drive", str(_drive_program()), "--out", str(out)]
    done = run_installed(tmp_path, "pm3r-hil", *argv, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    # Every planned setpoint went out on this bus and the three drives' statuses passed.
    assert report["passed"] is True
    assert report["config"]["channel"] == CHANNEL
    assert report["setpoints"]["sent"] == report["setpoints"]["planned"] > 0
