"""The compact bus profile through three real drives, in lockstep, at 2.5 kHz.

SET_MODE profile COMPACT: the bridge streams SetpointCompact frames, the drives answer each with
Compact_N (16 bytes) instead of Status_N, and the bridge asks for the full Status_N with
REQUEST_STATUS every FULL_EVERY setpoints. The checker judges the Compact frames' motor angle and
speed (as travel through the chain's lead) and torque against the reference with the same
tolerances as the statuses, and qdd on the full statuses; the run must pass, every setpoint must
have exactly one answer, and the full statuses must be the requested ones.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from conftest import Hil

from pm3r_hil.protocol import Profile, Variant

RATE = 2500.0  # setpoints per second: the rate the profile is for
DURATION = 0.02  # s of coning: 51 setpoints (one VM boot runs the suite: keep it short)
FULL_EVERY = 10


@pytest.mark.parametrize("variant", [Variant.F32, Variant.Q31], ids=["f32", "q31"])
def test_compact_profile_passes_its_checks(hil: Hil, variant: Variant, tmp_path: Path) -> None:
    cfg = replace(
        hil.config("coning", variant, RATE, duration=DURATION),
        profile=Profile.COMPACT,
        full_status_every=FULL_EVERY,
    )
    run = hil.run(cfg, tmp_path)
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
    ids = [f.msg.arbitration_id for f in run.record.capture]
    assert 0x080 not in ids
    assert ids.count(0x082) == sent
    for n in (1, 2, 3):
        assert ids.count(0x130 + n) == sent - len(requested)
        assert ids.count(0x100 + n) == len(requested)
