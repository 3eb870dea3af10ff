"""The check can fail on the real drives: drives built for another machine are caught.

The drives get the default machine with every motor's rotor inertia doubled; the reference
keeps the default. Rotor inertia enters only the torque, through (I_screw + I_rotor) theta_dd
(docs/model.md), and not the kinematics: so q, qd and qdd must still pass and tau must fail on every
drive. The extra torque is I_rotor theta_dd = 3.0e-5 kg m^2 x (2 pi / 0.005 m) x qdd, and on
coning qdd reaches 0.72 m/s^2: up to 2.7e-2 N*m, thousands of times 1e-4 of the peak torque.
"""

from __future__ import annotations

import json
from pathlib import Path

from conftest import PARAMS, Hil

from pm3r_hil.can.protocol import Variant


def test_drives_for_another_machine_fail_on_torque_only(hil: Hil, tmp_path: Path) -> None:
    machine = json.loads(PARAMS.read_text())
    for chain in machine["chains"]:
        chain["motor"]["rotor_inertia"] *= 2.0
    other = tmp_path / "heavier_rotors.json"
    other.write_text(json.dumps(machine))
    run = hil.run(
        hil.config("coning", Variant.F32, 250.0, duration=0.3), tmp_path, drive_params=other
    )
    verdict = {(r.drive, r.check): r.passed for r in run.verdict.rows}
    for node in "123":
        assert verdict[(node, "q")] and verdict[(node, "qd")] and verdict[(node, "qdd")], node
        assert not verdict[(node, "tau")], node
    assert not run.verdict.passed
