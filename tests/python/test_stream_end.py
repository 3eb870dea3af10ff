"""The stream's end in closed loop (pm3r_hil.check.checker): a closed-loop status at t carries the
drive's values at t + T/2; past the last setpoint the drive extrapolates that setpoint's Taylor
series to its jerk (up to T/2 past it; further, an underrun, it holds the knot), and the checker
expects the same.

No reference model here: a stand-in "model" whose q, qd, qdd, tau are the setpoint's phi_x,
dphi_x, ddphi_x, dddphi_x of the node's axis, so that what the checker asks the model for can
be read back. The trajectory is a cubic per axis, for which the Taylor series to the jerk is
exact: the values expected at the end are the cubic's own at t + T/2, by hand."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pytest
from status_records import status_record

from pm3r_hil.check.checker import QUANTITIES, check, past_newest_knot
from pm3r_hil.model.reference import BODIES, CAUSES, Expected, Setpoint
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run.records import ClosedLoop, NodeRecord, Plan, RunConfig, RunRecord, Timing

CYCLE_US = 100
HALF_S = 50e-6
COUNT = 11  # setpoints 0 .. 10 ms at 1 kHz
# phi_i(t) = C0 + C1 t + C2 t^2 + C3 t^3 per axis (rad, s)
C = np.array([[0.01, 0.2, -3.0, 40.0], [-0.02, -0.1, 2.0, -25.0], [0.0, 0.3, 1.0, 10.0]])


def cubic(t: float | FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """phi and its three derivatives at t, (n, 3)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))[:, None]
    c0, c1, c2, c3 = (C[:, n][None, :] for n in range(4))
    return (
        c0 + t * (c1 + t * (c2 + t * c3)),
        c1 + t * (2 * c2 + 3 * c3 * t),
        2 * c2 + 6 * c3 * t,
        np.broadcast_to(6 * c3, (t.shape[0], 3)).copy(),
    )


def model(t: Sequence[float], phi: FloatArray, dphi: FloatArray, dd: FloatArray, ddd: FloatArray
          ) -> Expected:  # fmt: skip
    """The stand-in model at given setpoints: q, qd, qdd, tau are phi, dphi, ddphi, dddphi."""
    n = len(t)
    return Expected(
        t=np.asarray(t, dtype=np.float64), phi=phi, dphi=dphi, ddphi=dd, dddphi=ddd,
        q=phi, qd=dphi, qdd=dd, tau=ddd, guard=np.zeros(n, dtype=np.int32),
        tau_cause=np.zeros((n, CAUSES, 3)), tau_body=np.zeros((n, BODIES, 3)),
    )  # fmt: skip


def model_at_times(times: Sequence[float]) -> Expected:
    return model(times, *cubic(np.asarray(times)))


def _run(
    last_values: Mapping[int, Sequence[float]] | None = None,
    last_late_us: int = 0,
    timing: Timing = "lockstep",
) -> tuple[RunRecord, Expected]:
    """Statuses at the setpoint times carrying the cubic at t + T/2, except the last one's
    values where last_values gives them (per node); the last status last_late_us late."""
    us = tuple(1000 * k for k in range(COUNT))
    closed = ClosedLoop(plant=Path("/no/plant"), plant_params=Path("/no/p.json"), cycle_us=CYCLE_US)
    cfg = RunConfig(
        trajectory="cubic", params=Path("/no/p.json"), closed_loop=closed, timing=timing
    )
    plan = Plan(config=cfg, time_us=us, frames=(), guard_index=None, guard_status=0)
    nodes = {}
    for node in (1, 2, 3):
        rec = NodeRecord(node)
        for k, t_us in enumerate(us):
            sent = t_us + (last_late_us if k == COUNT - 1 else 0)
            at = cubic((sent + 50) / 1e6)
            values = [float(a[0, node - 1]) for a in at]
            if k == COUNT - 1 and last_values is not None:
                values = list(last_values[node])
            rec.status[k] = status_record(node, k, sent, values=values)
        nodes[node] = rec
    expected = model_at_times([u / 1e6 for u in us])
    return RunRecord(plan=plan, nodes=nodes, sent=COUNT), expected


def _rows(record: RunRecord, expected: Expected) -> dict[tuple[str, str], tuple[bool, float]]:
    verdict = check(record, expected, model_at_times, None, model)
    return {
        (r.drive, r.check): (r.passed, r.at_t or 0.0) for r in verdict.rows if r.check in QUANTITIES
    }


def test_taylor_series_is_the_cubic_past_its_knot() -> None:
    t0, dt = 0.01, 50e-6
    knot = Setpoint(*(a[0] for a in cubic(t0)))
    got = past_newest_knot(knot, dt)
    want = cubic(t0 + dt)
    for g, w in zip((got.phi, got.dphi, got.ddphi, got.dddphi), want, strict=True):
        np.testing.assert_allclose(g, w[0], rtol=1e-12, atol=1e-15)


def test_every_status_passes_when_the_last_carries_the_extrapolation() -> None:
    rows = _rows(*_run())
    assert len(rows) == 12
    assert all(ok for ok, _ in rows.values()), rows


def test_the_last_status_held_at_the_knot_fails_where_the_trajectory_moves() -> None:
    # What a trajectory file's reference gives past its last row: the knot held. q moves by
    # dphi T/2 = 5e-6 rad or more over the half cycle, far beyond the 1e-7 tolerance.
    t_last = (COUNT - 1) / 1000
    held = {n: [float(a[0, n - 1]) for a in cubic(t_last)] for n in (1, 2, 3)}
    rows = _rows(*_run(held))
    for node in "123":
        ok, at = rows[(node, "q")]
        assert not ok
        assert at == pytest.approx(t_last + HALF_S)


def test_a_status_more_than_half_a_cycle_past_the_last_setpoint_expects_the_knot_held() -> None:
    # Real time: the last status comes 30 us late, so t + T/2 is 80 us past the knot, beyond
    # what the drive extrapolates (an underrun): the knot's own values, at t + T/2.
    t_last = (COUNT - 1) / 1000
    held = {n: [float(a[0, n - 1]) for a in cubic(t_last)] for n in (1, 2, 3)}
    assert all(ok for ok, _ in _rows(*_run(held, 30, "realtime")).values())
    # ... and the extrapolated values over those 80 us are then wrong.
    moved = {n: [float(a[0, n - 1]) for a in cubic(t_last + 80e-6)] for n in (1, 2, 3)}
    rows = _rows(*_run(moved, 30, "realtime"))
    assert not all(rows[(node, "q")][0] for node in "123")


def test_a_closed_loop_status_past_the_end_needs_the_setpoint_evaluator() -> None:
    record, expected = _run()
    with pytest.raises(ValueError, match="setpoints_at"):
        check(record, expected, model_at_times, None, None)
