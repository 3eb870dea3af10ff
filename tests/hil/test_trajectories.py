"""Every built-in trajectory through three real drives, both core variants, in lockstep:
every drive within the firmware tolerances of pm3r_hil.check.checker (f32: q 1e-7 m, qd and qdd
1e-5 of the peak, tau 1e-4 of the peak; q31: 5e-7 m, 1e-4, 1e-3), against the reference at
the setpoint's time, and every other check of the run (no lost frame, fault, timeout, counter).

RATE is modest so that the suite fits the VM's speed: 250 setpoints per second over each
trajectory's natural length (a 4 ms step, inside the drives' 5 ms watchdog on time steps).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import Hil

from pm3r_hil.can.protocol import Variant
from pm3r_hil.check.checker import QUANTITIES

RATE = 250.0  # setpoints per second


@pytest.mark.parametrize("variant", [Variant.F32, Variant.Q31], ids=["f32", "q31"])
def test_trajectory_through_three_drives(
    hil: Hil, trajectory: str, variant: Variant, tmp_path: Path
) -> None:
    run = hil.run(hil.config(trajectory, variant, RATE), tmp_path)
    _note(trajectory, variant, run.record.sent, run.record.wall_s, run.verdict.rows)
    assert run.verdict.passed, "\n" + run.table
    # Each drive's four quantities were judged on values, not on an empty set.
    judged = {(r.drive, r.check) for r in run.verdict.rows if r.worst is not None}
    assert judged == {(str(n), q) for n in (1, 2, 3) for q in QUANTITIES}
    if trajectory == "singularity_approach":
        # The point of that trajectory: the guard refuses before the singularity, and the
        # drives refused exactly that setpoint (the faults rows passed).
        assert run.plan.guard_index is not None
        assert run.record.stopped_by_fault_at == run.plan.guard_index
    else:
        assert run.plan.guard_index is None
        assert run.record.sent == run.expected.samples


def _note(trajectory: str, variant: Variant, sent: int, wall_s: float, rows: object) -> None:
    """One JSON line per run into $PM3R_HIL_RESULTS (make test-hil): what the suite measured."""
    path = os.environ.get("PM3R_HIL_RESULTS")
    if not path:
        return
    worst = {
        f"{r.drive}.{r.check}": r.worst / r.tolerance
        for r in rows  # type: ignore[attr-defined]
        if r.worst is not None and r.tolerance
    }
    line = {
        "trajectory": trajectory,
        "variant": variant.name.lower(),
        "setpoints": sent,
        "stream_s": round(wall_s, 2),
        "worst_over_tolerance": {k: round(v, 4) for k, v in worst.items()},
    }
    with Path(path).open("a", encoding="utf-8") as f:
        f.write(json.dumps(line) + "\n")
