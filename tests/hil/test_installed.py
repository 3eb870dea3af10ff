"""pm3r-hil installed on its own (`pip install ./hil` into a fresh venv with its dependencies,
tests/conftest.py installed_hil) runs the main job's open-loop check on this bus: the three
drives on coning, checked against the reference. What is not package data is given by option
(the reference library, pm3r-drive), as a user of the installed package gives it."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

from conftest import CHANNEL, _drive_program

from pm3r_hil.reference import default_library_path


def test_installed_pm3r_hil_runs_on_the_bus(installed_hil: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = [str(installed_hil / "bin" / "pm3r-hil"), "run", "--bus", "native"]
    argv += ["--channel", CHANNEL, "--trajectory", "coning", "--duration", "0.2", "--no-plots"]
    argv += ["--ref-lib", str(default_library_path()), "--drive", str(_drive_program())]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PM3R_")}
    done = subprocess.run(
        [*argv, "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    # Every planned setpoint went out on this bus and the three drives' statuses passed.
    assert report["passed"] is True
    assert report["config"]["channel"] == CHANNEL
    assert report["setpoints"]["sent"] == report["setpoints"]["planned"] > 0
