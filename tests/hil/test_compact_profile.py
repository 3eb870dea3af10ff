"""The compact bus profile through three real drives, in lockstep, at 2.5 kHz (its design rate:
the load analysis' and the interpolation step h = 0.4 ms), on two machines.

SET_MODE profile COMPACT: the bridge streams SetpointCompact frames (24 bytes), the drives answer
each with Compact_N (12 bytes) instead of Status_N, and the bridge asks for the full Status_N
with REQUEST_STATUS every FULL_EVERY setpoints. The checker judges the Compact frames' motor
angle and speed (as travel through the chain's lead) and torque against the reference at the
setpoints as the drives decoded them, with the statuses' tolerances plus half an LSB of each
Compact field, and qdd on the full statuses; the run must pass, every setpoint must have exactly
one answer, and the full statuses must be the requested ones.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from conftest import Hil

from pm3r_hil.can.protocol import Profile, Variant

RATE = 2500.0  # setpoints per second: the rate the profile is for
DURATION = 0.02  # s of coning: 51 setpoints (one VM boot runs the suite: keep it short)
FULL_EVERY = 10
MACHINES = Path(__file__).resolve().parents[2] / "host" / "params"


@pytest.mark.parametrize(
    ("variant", "machine"),
    [(Variant.F32, "default.json"), (Variant.Q31, "asymmetric.json")],
    ids=["f32-default", "q31-asymmetric"],
)
def test_compact_profile_passes_its_checks(
    hil: Hil, variant: Variant, machine: str, tmp_path: Path
) -> None:
    cfg = replace(
        hil.config("coning", variant, RATE, duration=DURATION),
        params=MACHINES / machine,
        profile=Profile.COMPACT,
        full_status_every=FULL_EVERY,
    )
    run = hil.run(cfg, tmp_path, drive_params=MACHINES / machine)
    assert run.verdict.passed, "\n" + run.table
    sent = run.record.sent
    assert sent == run.expected.samples
    requested = list(range(0, sent, FULL_EVERY))
    for node in run.record.nodes.values():
        assert sorted(node.status) == requested
        assert set(node.compact).isdisjoint(node.status)
        assert len(node.compact) + len(node.status) == sent
    # Every value row was judged on values (q, qd, tau on every setpoint; qdd on the full ones).
    judged = {(r.drive, r.check) for r in run.verdict.rows if r.worst is not None}
    assert judged == {(str(n), q) for n in (1, 2, 3) for q in ("q", "qd", "qdd", "tau")}
    assert all(run.verdict.series[(n, "q")].t.size == sent for n in (1, 2, 3))
    assert all(run.verdict.series[(n, "qdd")].t.size == len(requested) for n in (1, 2, 3))
    # On the bus: compact setpoints only, and per drive only the requested full statuses.
    frames = [f.msg for f in run.record.capture]
    ids = [m.arbitration_id for m in frames]
    assert 0x080 not in ids
    assert ids.count(0x082) == sent
    assert {len(m.data) for m in frames if m.arbitration_id == 0x082} == {24}
    assert {len(m.data) for m in frames if m.arbitration_id in (0x131, 0x132, 0x133)} == {12}
    for n in (1, 2, 3):
        assert ids.count(0x130 + n) == sent - len(requested)
        assert ids.count(0x100 + n) == len(requested)
