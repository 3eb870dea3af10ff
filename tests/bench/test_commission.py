"""`pm3r-hil commission` end to end on tests/bench/closed_loop_sim (short: 0.5 s measuring runs,
a 2 s excitation of 3 harmonics): the FF on/off ratio before identification, identification
from a closed-loop run, the machine to the drives (closed_loop_sim has no bus: its drives take
the file), the ratio after. Plants: host/params/mismatch.json and one the tests do
not tune to (tools/gen_mismatch.py with another base and spread, q31 drives). The goal is the
issue's: after identification the RMS following error with the feedforward off over that
with it on is at least 50 on every axis, over the whole run from rest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pm3r_hil.check.goals import CLOSED_LOOP
from pm3r_hil.params.service import machine_set, set_id

TOP = Path(__file__).resolve().parents[2]
SIM = Path(os.environ.get("PM3R_CL_SIM", TOP / "build" / "tests" / "bench" / "closed_loop_sim"))
PARAMS = TOP / "host" / "params"
GOAL = 1.0 / CLOSED_LOOP.ratio_identified  # 50: FF off / FF on, every axis

pytestmark = pytest.mark.skipif(not SIM.is_file(), reason=f"{SIM} not built (make bench)")


def _other_plant(tmp_path: Path) -> Path:
    out = tmp_path / "asymmetric-mismatch.json"
    cmd = [sys.executable, str(TOP / "tools" / "gen_mismatch.py"), "--base"]
    cmd += [str(PARAMS / "asymmetric.json"), "--spread", "0.15,0.5", "--out", str(out)]
    subprocess.run(cmd, check=True)
    return out


@pytest.mark.parametrize("case", ["mismatch", "asymmetric-other"])
def test_identification_in_the_loop_takes_the_ratio_past_the_goal(
    tmp_path: Path, case: str
) -> None:
    if case == "mismatch":
        nominal, plant, variant = PARAMS / "default.json", PARAMS / "mismatch.json", "f32"
    else:
        nominal, plant, variant = PARAMS / "asymmetric.json", _other_plant(tmp_path), "q31"
    out = tmp_path / "commission"
    cmd = [sys.executable, "-m", "pm3r_hil", "commission", "--params", str(nominal)]
    cmd += ["--plant-params", str(plant), "--out", str(out), "--sim", str(SIM)]
    cmd += ["--duration", "0.5", "--ident-duration", "2", "--harmonics", "3"]
    cmd += ["--evaluations", "300", "--variant", variant]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    before, after = doc["before"]["ff_ratio"], doc["after"]["ff_ratio"]
    # The mismatch is real before (the nominal machine's feedforward misses the plant by
    # several percent: the ratio is far from the goal) and identification pays off after.
    assert all(r < GOAL / 2 for r in before), before
    assert all(r >= GOAL for r in after), after
    assert doc["goal_met"] is True
    # Each ratio is its runs' RMS off over RMS on, and the runs after used the file written.
    for side in ("before", "after"):
        d = doc[side]
        ratio = [a / b for a, b in zip(d["rms_off"], d["rms_on"], strict=True)]
        assert d["ff_ratio"] == pytest.approx(ratio, rel=1e-12)
        assert d["checks_passed"] is True
    assert Path(doc["identified"]).is_file()
    assert doc["after"]["drive_params"] == doc["identified"]
    assert doc["before"]["drive_params"] == str(nominal)
    # No bus here: the set's ID is that of the file the drives took (zlib.crc32 of its set).
    assert doc["push"]["set_id"] == set_id(machine_set(Path(doc["identified"])))
