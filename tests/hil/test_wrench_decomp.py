"""The external wrench and the torque decomposition through three real drives, in lockstep.

The wrench (20 N down at 5 cm from O' along u, 0.5 N*m about z) goes out in one Wrench frame
after ENABLE, before setpoint 0 (firmware/protocol/README.md), and the reference gets the same
wrench. On coning it moves the motor torques by up to 9.5e-3 N*m (reference, 250 Hz, natural
length), about 1,400 times the f32 tau tolerance (1e-4 of the 0.065 N*m peak) and 140 times
the q31 one: a drive that ignored the frame would fail tau (tests/python has that case on the
test double). With --decomp the drives stream Decomp_N after every status; every part, by
cause and by body, is checked against the reference's with the tau tolerance, and the ext part
is the wrench's (at least 1.3e-3 N*m on every motor at every sample, so never trivially zero).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import Hil

from pm3r_hil.can.protocol import Variant, Wrench
from pm3r_hil.check.checker import DECOMP_PARTS, QUANTITIES

RATE = 250.0  # setpoints per second, as test_trajectories.py
WRENCH = Wrench(force=(0.0, 0.0, -20.0), point=(0.05, 0.0, 0.0), moment=(0.0, 0.0, 0.5))


@pytest.mark.parametrize("variant", [Variant.F32, Variant.Q31], ids=["f32", "q31"])
def test_a_wrench_reaches_the_drives_torque(hil: Hil, variant: Variant, tmp_path: Path) -> None:
    run = hil.run(replace(hil.config("coning", variant, RATE), wrench=WRENCH), tmp_path)
    assert run.verdict.passed, "\n" + run.table
    assert run.record.sent == run.expected.samples
    # The pass means something only if the wrench's torque is far above the tolerance.
    with hil.ref.trajectory("coning") as traj:
        bare = hil.ref.expected(hil.params, traj, run.expected.t)
    tau_rows = [r for r in run.verdict.rows if r.check == "tau"]
    assert len(tau_rows) == 3
    tolerance = max(r.tolerance or 0.0 for r in tau_rows)
    assert float(np.max(np.abs(run.expected.tau - bare.tau))) > 100.0 * tolerance


def test_the_decomposition_with_a_wrench(hil: Hil, tmp_path: Path) -> None:
    run = hil.run(
        replace(hil.config("coning", Variant.F32, RATE), wrench=WRENCH, decomp=True), tmp_path
    )
    assert run.verdict.passed, "\n" + run.table
    judged = {(r.drive, r.check) for r in run.verdict.rows if r.worst is not None}
    parts = {f"tau_{name}" for name, _, _ in DECOMP_PARTS}
    assert judged == {(str(n), q) for n in (1, 2, 3) for q in (*QUANTITIES, *parts)}
    for node in run.record.nodes.values():
        assert len(node.decomp) == run.record.sent
    tolerance = max(r.tolerance or 0.0 for r in run.verdict.rows if r.check == "tau")
    assert float(np.min(np.abs(run.expected.tau_cause[:, 3, :]))) > 100.0 * tolerance
