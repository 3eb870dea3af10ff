"""Judges a run: each drive's values against the reference, and everything else that must hold.

Tolerances (the firmware's, against the reference at the setpoint's time; "peak" is the
largest |value| of that quantity over the streamed samples and the three motors, from the
reference): each variant's row of the one table, pm3r_hil/data/goals.toml (pm3r_hil.check.goals):
q to q_abs_m, qd and qdd to kin_rel of their peak, tau to tau_rel of its peak.

The protocol's quantisation is meant to stay well below these (firmware/protocol/pm3r.dbc says
by how much per signal), so it is not allowed for separately.

With --decomp (RunConfig.decomp), each drive's Decomp_N after every status is checked too: every
part, by cause (acc, vel, grav, ext) and by body (platform, strut, slider, screw, rotor), against
the reference's tau_cause / tau_body at that setpoint's time, with the tau tolerance above (the
parts are torques of the same motor and the same wire format as tau); and one decomposition per
setpoint the drive answered in ENABLED, at its time, none saturated.

Besides the values, a run passes only if every drive answered every setpoint (no timeout, no
lost or duplicated status, each at its setpoint's time), raised no fault (or, where the
reference's guard refuses a sample, raised exactly that CORE fault at exactly that setpoint),
counted no bad, refused or missing frame, set no saturation, gap or underrun flag, and ran to
the end; and nothing outside the DBC appeared on the bus.

Compact profile (RunConfig.profile COMPACT, lockstep, open loop): the Compact_N frames stand for
the statuses, and the reference is evaluated at the setpoints as the drives decoded them from the
SetpointCompact frames (the plan's `expected`, pm3r_hil.run.planning): that frame's resolutions are
command resolutions, and a drive's job is to compute right from what it received. A Compact
frame's q and qd are theta_cmd (unwrapped against the drive's previous answer: the frame carries
it modulo 16 rad) and omega_cmd times the chain's lead / 2 pi, tau as it is, all at the
setpoint's time; each is judged with the tolerance above plus half an LSB of the Compact field it
comes from (theta_cmd 2^-20 rad, omega_cmd 2^-7 rad/s, tau 2^-19 N*m, the first two through the
lead): a stated rule for fields coarser than the Status's, not a tuned allowance. qdd is checked
on the full statuses the bridge requests (REQUEST_STATUS every full_status_every setpoints),
which must come, one per request, and whose time_us must agree with the setpoint's in its low 16
bits (the drive unwraps the compact time against its own clock). Every other rule holds as for
the statuses.

Closed loop (RunConfig.closed_loop) adds: per drive, one Servo_N per status, with the status's
seq and time and the feedforward flags SET_FF asked for ("servo"); the plant ran to the end,
exited 0 and refused or missed no frame ("plant"); and the plant's log against the reference's
inverse dynamics ("plant_dynamics", pm3r_hil.check.closed_loop: applied plus friction torque equals
the model's torque at the logged state, to 1e-6 of the motor's peak torque). The values above
are those of the drives' core at the commanded state, which the closed loop does not change,
except in time: the core runs at the middle of each control cycle (t + T/2, T the cycle, T/2 in
whole microseconds as the drive takes it), where the torque held over the cycle serves best, so
a closed-loop status at t is checked against the reference at t + T/2. Past its newest knot a
drive does not know the trajectory: it computes that knot's own Taylor series to its jerk
(`past_newest_knot`; further than T/2 past it, an underrun, it holds the knot). In lockstep the
newest knot at a status is always its own setpoint, so every closed-loop status is checked
against the reference at that setpoint so extrapolated to t + T/2 (`setpoints_at`); in real
time, at the trajectory's t + T/2 inside the stream and at the last setpoint's extrapolation
past it. (The trajectory itself is no stand-in there: a trajectory file holds its last row
beyond its end, and next to a sharp start the Taylor series and the file's interpolation
part by more than the tolerance at a 2 kHz cycle.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from pm3r_hil.can.protocol import (
    COMPACT_THETA_BITS,
    COMPACT_THETA_LSB,
    Compact,
    DriveState,
    FaultCode,
    OutputMode,
    Profile,
    Status,
    Variant,
    unwrap_theta,
)
from pm3r_hil.check.closed_loop import DynamicsCheck
from pm3r_hil.check.goals import TOLERANCES as GOAL_TOLERANCES
from pm3r_hil.model.reference import BODY_NAMES, CAUSE_NAMES, Expected, Setpoint
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run.records import Plan, RunRecord, fault_summary

QUANTITIES: Final = ("q", "qd", "qdd", "tau")
UNITS: Final = {"q": "m", "qd": "m/s", "qdd": "m/s^2", "tau": "N*m"}
# The Decomp_N parts and where each is in the reference: (tau_cause or tau_body, row).
DECOMP_PARTS: Final = (
    *((name, "tau_cause", row) for row, name in enumerate(CAUSE_NAMES)),
    # The body split's "ext" is the cause split's (the frame carries it once).
    *((name, "tau_body", row) for row, name in enumerate(BODY_NAMES) if name != "ext"),
)
# Counters that must not move during a clean run (the heartbeat's cnt_*).
QUIET_COUNTERS: Final = (
    "bad_length",
    "bad_range",
    "refused",
    "unknown_id",
    "seq_gap",
    "underrun",
    "tx_error",
)


@dataclass(frozen=True)
class Tolerance:
    q_m: float  # absolute, m
    qd_rel: float  # of the peak |qd|
    qdd_rel: float  # of the peak |qdd|
    tau_rel: float  # of the peak |tau|

    def limit(self, quantity: str, peak: float) -> float:
        if quantity == "q":
            return self.q_m
        rel = {"qd": self.qd_rel, "qdd": self.qdd_rel, "tau": self.tau_rel}[quantity]
        return rel * peak


# From the one table of tolerances (pm3r_hil/data/goals.toml): qd and qdd take its kin_rel.
TOLERANCES: Final = {
    v: Tolerance(q_m=t.q_abs_m, qd_rel=t.kin_rel, qdd_rel=t.kin_rel, tau_rel=t.tau_rel)
    for v, t in ((v, GOAL_TOLERANCES[v.name.lower()]) for v in Variant)
}


@dataclass(frozen=True)
class Row:
    """One line of the table."""

    drive: str  # "1".."3", or "all"
    check: str  # a quantity, or statuses / faults / counters / process / bus
    passed: bool
    worst: float | None = None  # quantities: worst |measured - expected|
    at_t: float | None = None  # s, where the worst is
    tolerance: float | None = None
    unit: str = ""
    detail: str = ""


@dataclass(frozen=True)
class Series:
    """One drive's quantity over the run: what the plots draw."""

    t: FloatArray  # s
    measured: FloatArray
    expected: FloatArray
    tolerance: float


@dataclass(frozen=True)
class Verdict:
    rows: tuple[Row, ...]
    series: dict[tuple[int, str], Series]  # (node, quantity)
    peaks: dict[str, float]

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)


ReferenceAt = Callable[[Sequence[float]], Expected]
# The reference at given setpoints: times (s) and phi, dphi, ddphi, dddphi as (n, 3) arrays.
SetpointsAt = Callable[[Sequence[float], FloatArray, FloatArray, FloatArray, FloatArray], Expected]


def past_newest_knot(knot: Setpoint, dt_s: float) -> Setpoint:
    """What a drive computes dt_s past its newest knot (pm3r_drive_knot_extrapolate_f32 and its q31
    twin, docs/servo.md): the knot's Taylor series with its jerk held, phi to dt^3, dphi to
    dt^2, ddphi to dt, dddphi the knot's. Exact for a cubic phi(t)."""
    phi, v, a, j = (
        np.asarray(x, dtype=np.float64) for x in (knot.phi, knot.dphi, knot.ddphi, knot.dddphi)
    )
    return Setpoint(
        phi + dt_s * (v + dt_s * (a / 2.0 + dt_s * j / 6.0)),
        v + dt_s * (a + dt_s * j / 2.0),
        a + dt_s * j,
        j.copy(),
    )


def _wrapped_diff(a_us: int, b_us: int) -> int:
    """a - b for a status's 32-bit time_us against a setpoint's time: the nearest difference
    modulo 2^32 (signed)."""
    return (a_us - b_us + 0x80000000) % 0x100000000 - 0x80000000


def _closed_loop_expected(
    plan: Plan,
    status: Mapping[int, Status],
    ks: Sequence[int],
    expected: Expected,
    models: tuple[ReferenceAt, SetpointsAt | None],
) -> tuple[FloatArray, dict[str, FloatArray]]:
    """The times (s) and the reference each closed-loop status of ks must carry, (n, 3) per
    quantity, at its t + T/2 (T/2 in whole us, the drive's cycle_period_us / 2), by the drive's
    rule past its newest knot (past_newest_knot up to T/2 past it, the knot held beyond).
    Lockstep: the newest knot is the status's own setpoint (the next is not sent before the
    statuses came), so every status is judged so. Real time: the drive has the setpoints of
    its lead, and t + T/2 lies inside the stream, where its interpolation is the trajectory
    (the reference at t + T/2); only past the last setpoint does the rule apply."""
    cl = plan.config.closed_loop
    assert cl is not None
    reference_at, setpoints_at = models
    half_us = cl.cycle_us // 2
    mids = np.array(
        [plan.time_us[k] + _wrapped_diff(status[k].time_us, plan.time_us[k]) + half_us for k in ks],
        dtype=np.int64,
    )
    lockstep = plan.config.timing == "lockstep"
    last = len(plan.time_us) - 1
    knots = np.array([k if lockstep else last for k in ks], dtype=np.intp)
    knot_us = np.array([plan.time_us[i] for i in knots], dtype=np.int64)
    past = np.flatnonzero(mids > knot_us)
    inside = np.flatnonzero(mids <= knot_us)
    out = {name: np.empty((mids.size, 3)) for name in QUANTITIES}
    if inside.size:
        at = reference_at([float(mids[i]) / 1e6 for i in inside])
        for name in QUANTITIES:
            out[name][inside] = getattr(at, name)
    if past.size:
        if setpoints_at is None:
            raise ValueError("check: a closed-loop status past its newest knot needs setpoints_at")
        sps = []
        for i in past:
            k, dt_us = int(knots[i]), int(mids[i] - knot_us[i])
            knot = Setpoint(
                expected.phi[k], expected.dphi[k], expected.ddphi[k], expected.dddphi[k]
            )
            sps.append(past_newest_knot(knot, dt_us / 1e6 if dt_us <= half_us else 0.0))
        cols = [
            np.array([getattr(sp, f) for sp in sps]) for f in ("phi", "dphi", "ddphi", "dddphi")
        ]
        at = setpoints_at([float(mids[i]) / 1e6 for i in past], *cols)
        for name in QUANTITIES:
            out[name][past] = getattr(at, name)
    return mids.astype(np.float64) / 1e6, out


def _valid_indices(record: RunRecord) -> list[int]:
    """Setpoints whose values count: all sent, except the one the guard refuses."""
    guard = record.plan.guard_index
    return [k for k in range(record.sent) if k != guard]


def answers(record: RunRecord, node: int) -> dict[int, Status]:
    """Drive node's answer to each setpoint: its Status, or a Compact frame as the Status it
    stands for (theta_cmd unwrapped against the answer before; q and qd from the motor commands
    through the lead; qdd and power NaN, not carried; time the setpoint's)."""
    rec = record.nodes[node]
    if not rec.compact:
        return rec.status
    plan = record.plan
    per_rad = plan.leads[node - 1] / (2.0 * math.pi)  # m/rad
    out: dict[int, Status] = {}
    theta = 0.0  # rad, the previous answer's motor angle
    for k in sorted({*rec.compact, *rec.status}):
        full = rec.status.get(k)
        if full is not None:
            out[k] = full
            theta = full.theta_cmd
            continue
        c = rec.compact[k]
        theta = unwrap_theta(c.theta_cmd, theta)
        out[k] = _from_compact(c, k, plan.time_us[k], theta, per_rad)
    return out


THETA_WRAP: Final = 2**COMPACT_THETA_BITS * COMPACT_THETA_LSB  # rad (16): pm3r_hil.can.protocol


def _from_compact(c: Compact, k: int, time_us: int, theta: float, per_rad: float) -> Status:
    return Status(
        node=c.node,
        seq=k & 0xFFFF,
        time_us=time_us & 0xFFFFFFFF,
        state=c.state,
        output_mode=OutputMode.FEEDFORWARD,
        flag_saturated=c.flag_saturated,
        flag_seq_gap=c.flag_seq_gap,
        flag_underrun=c.flag_underrun,
        fault=c.fault,
        q=theta * per_rad,
        qd=c.omega_cmd * per_rad,
        qdd=math.nan,
        tau=c.tau,
        power=math.nan,
        theta_cmd=theta,
        omega_cmd=c.omega_cmd,
        tau_cmd=c.tau,
        compute_ns=0,
    )


def compact_allowance(lsb: Mapping[str, float], lead: float) -> dict[str, float]:
    """Half an LSB of the Compact_N field each checked quantity comes from, in its unit: q from
    theta_cmd and qd from omega_cmd through lead / 2 pi (m/rad), tau as it is. lsb: the
    fields' LSBs (theta_cmd, omega_cmd, tau), from the DBC."""
    per_rad = lead / (2.0 * math.pi)
    return {
        "q": 0.5 * lsb["theta_cmd"] * per_rad,
        "qd": 0.5 * lsb["omega_cmd"] * per_rad,
        "qdd": 0.0,
        "tau": 0.5 * lsb["tau"],
    }


def peaks(expected: Expected, indices: Sequence[int]) -> dict[str, float]:
    rows = np.asarray(indices, dtype=np.intp)
    out = {}
    for name in QUANTITIES:
        values: FloatArray = getattr(expected, name)
        out[name] = float(np.max(np.abs(values[rows]))) if rows.size else 0.0
    return out


def check(
    record: RunRecord,
    expected: Expected,
    reference_at: ReferenceAt | None = None,
    plant_dynamics: DynamicsCheck | None = None,
    setpoints_at: SetpointsAt | None = None,
) -> Verdict:
    """All rows of the table. expected is the reference at the plan's setpoint times (the
    compact profile: at the setpoints as decoded); reference_at evaluates it at other times, for
    statuses whose time is not their setpoint's (real time); without it such a status fails.
    plant_dynamics: a closed-loop run's plant log against the reference (its row fails if a
    closed-loop run has none). setpoints_at: the reference at given setpoints, for closed-loop
    statuses past the stream's last setpoint (ValueError if one is and it is not given)."""
    plan = record.plan
    tol = TOLERANCES[plan.config.variant]
    valid = _valid_indices(record)
    peak = peaks(expected, valid)
    rows: list[Row] = []
    series: dict[tuple[int, str], Series] = {}
    for node in record.nodes:
        axis = node - 1
        status = answers(record, node)
        ks = [k for k in valid if k in status and status[k].state == DriveState.ENABLED]
        t_set = np.array([plan.time_us[k] / 1e6 for k in ks])
        t_got = np.array([status[k].time_us / 1e6 for k in ks])
        compact = plan.config.profile == Profile.COMPACT
        if compact:
            # The drive unwraps SetpointCompact's 16-bit time against its own clock.
            t_got = np.array(
                [
                    (plan.time_us[k] + ((status[k].time_us - plan.time_us[k]) & 0xFFFF)) / 1e6
                    for k in ks
                ]
            )
        off_time = np.flatnonzero(np.abs(t_got - t_set) > 0.5e-6)
        expected_rows = {name: getattr(expected, name)[ks, axis] for name in QUANTITIES}
        t_eval = t_set
        cl = plan.config.closed_loop
        if cl is not None and reference_at is not None:
            # Closed loop: the core runs at the middle of each control cycle (the torque is
            # held over the cycle), so a status at t carries the values at t + T/2; past the
            # last setpoint, those of the drive's extrapolation.
            t_eval, cols = _closed_loop_expected(
                plan, status, ks, expected, (reference_at, setpoints_at)
            )
            expected_rows = {name: cols[name][:, axis] for name in QUANTITIES}
        elif off_time.size and reference_at is not None:
            # Real time: the drive's values are at its own cycle's time.
            at = reference_at(list(t_got))
            expected_rows = {name: getattr(at, name)[:, axis] for name in QUANTITIES}
            t_eval = t_got
        for name in QUANTITIES:
            measured = np.array([getattr(status[k], name) for k in ks], dtype=np.float64)
            want = np.asarray(expected_rows[name], dtype=np.float64)
            limit = tol.limit(name, peak[name])
            if compact:
                if plan.compact_lsb is None:
                    raise ValueError("check: a compact plan without the Compact frame's LSBs")
                limit += compact_allowance(plan.compact_lsb, plan.leads[axis])[name]
            # Compact profile: qdd only where a full status came (a Compact frame has none).
            have = ~np.isnan(measured)
            series[(node, name)] = Series(t_eval[have], measured[have], want[have], limit)
            rows.append(_error_row(node, name, series[(node, name)], UNITS[name]))
        rows.append(_status_row(record, node, off_time.size if reference_at is None else 0))
        if plan.config.decomp:
            rows += _decomp_rows(record, expected, node, tol.limit("tau", peak["tau"]))
        if plan.config.closed_loop is not None:
            rows.append(_servo_row(record, node))
        rows.append(_fault_row(record, node))
        rows.append(_counter_row(record, node))
    rows.append(_process_row(record))
    rows.append(_bus_row(record))
    if plan.config.closed_loop is not None:
        rows.append(_plant_row(record))
        rows.append(plant_dynamics_row(plant_dynamics))
    return Verdict(rows=tuple(rows), series=series, peaks=peak)


def _error_row(node: int, check_name: str, s: Series, unit: str) -> Row:
    """The worst |measured - expected| of one quantity and where it is; fails with no values."""
    if not s.measured.size:
        return Row(str(node), check_name, False, unit=unit, detail="no values")
    err = np.abs(s.measured - s.expected)
    worst = int(np.argmax(err))
    return Row(
        drive=str(node),
        check=check_name,
        passed=bool(err[worst] <= s.tolerance),
        worst=float(err[worst]),
        at_t=float(s.t[worst]),
        tolerance=s.tolerance,
        unit=unit,
    )


def expected_decomps(record: RunRecord) -> list[int]:
    """Setpoint indices that must each get one Decomp_N per drive: those whose status must be
    in ENABLED (every one sent but the guard's, which the drive answers in FAULT, and a drive
    sends no Decomp outside ENABLED)."""
    return _valid_indices(record) if record.plan.config.decomp else []


def _decomp_rows(record: RunRecord, expected: Expected, node: int, limit: float) -> list[Row]:
    """One row per part (against the reference at the setpoint's time, which is the status's:
    the Decomp carries the status's values) and one for the frames themselves."""
    rec = record.nodes[node]
    plan = record.plan
    axis = node - 1
    want = expected_decomps(record)
    ks = [k for k in want if k in rec.decomp]
    t = np.array([plan.time_us[k] / 1e6 for k in ks])
    rows: list[Row] = []
    for name, table, row in DECOMP_PARTS:
        measured = np.array([rec.decomp[k].parts[name] for k in ks], dtype=np.float64)
        reference: FloatArray = getattr(expected, table)[ks, row, axis]
        rows.append(_error_row(node, f"tau_{name}", Series(t, measured, reference, limit), "N*m"))
    missing = [k for k in want if k not in rec.decomp]
    off_time = [k for k in ks if rec.decomp[k].time_us != plan.time_us[k] & 0xFFFFFFFF]
    saturated = sum(rec.decomp[k].flag_saturated for k in ks)
    problems = []
    if missing:
        shown = ", ".join(str(k) for k in missing[:5]) + (" ..." if len(missing) > 5 else "")
        problems.append(f"{len(missing)} missing (setpoint {shown})")
    if off_time:
        problems.append(f"{len(off_time)} not at their setpoint's time")
    if saturated:
        problems.append(f"{saturated} flagged saturated")
    detail = f"{len(ks)}/{len(want)} received" + ("; " + "; ".join(problems) if problems else "")
    rows.append(Row(str(node), "decomps", not problems, detail=detail))
    return rows


def _servo_row(record: RunRecord, node: int) -> Row:
    """One Servo_N per status received, same time, the feedforward flags of the run's SET_FF
    (in ENABLED: the safe state turns the feedforward off)."""
    rec = record.nodes[node]
    cl = record.plan.config.closed_loop
    want_ff = cl is not None and cl.ff == "on"
    missing = [k for k in rec.status if k not in rec.servo]
    extra = [k for k in rec.servo if k not in rec.status]
    off_time = [
        k for k in rec.servo if k in rec.status and rec.servo[k].time_us != rec.status[k].time_us
    ]
    wrong_ff = [
        k
        for k, s in rec.servo.items()
        if k in rec.status
        and rec.status[k].state == DriveState.ENABLED
        and (s.ff_torque, s.ff_friction) != (want_ff, want_ff)
    ]
    limited = sum(s.torque_limited for s in rec.servo.values())
    problems = []
    for what, ks in (
        ("missing (a status without)", missing),
        ("without a status", extra),
        ("not at their status's time", off_time),
        (f"not with the feedforward {'on' if want_ff else 'off'}", wrong_ff),
    ):
        if ks:
            problems.append(f"{len(ks)} {what} (setpoint {min(ks)} first)")
    detail = f"{len(rec.servo)}/{len(rec.status)} received"
    if limited:
        detail += f"; {limited} torque-limited"
    return Row(
        str(node), "servo", not problems, detail=detail + "".join(f"; {p}" for p in problems)
    )


def _plant_row(record: RunRecord) -> Row:
    """The plant ran until stopped, exited 0 and counted no refused or missing frame."""
    plant = record.plant
    if plant is None:
        return Row("all", "plant", False, detail="no plant was started")
    problems = []
    if plant.exited_early:
        problems.append("it ended before the run")
    if plant.exit_status != 0:
        problems.append(f"exit status {plant.exit_status}")
    summary = plant.summary or {}
    if not summary:
        problems.append("no summary line")
    for key in ("refused", "missing"):
        counts = summary.get(key, {})
        if isinstance(counts, dict):
            moved = {str(k): v for k, v in counts.items() if v}
            if moved:
                problems.append(f"{key} {moved}")
    cycles = summary.get("cycles")
    detail = f"{cycles} cycles" if cycles is not None else "cycles unknown"
    if problems and plant.stderr.strip():
        problems.append(plant.stderr.strip().splitlines()[-1])
    return Row("all", "plant", not problems, detail=detail + "".join(f"; {p}" for p in problems))


def plant_dynamics_row(dc: DynamicsCheck | None) -> Row:
    """The worst |tau + tau_friction - tau_model| of the plant's log over its tolerance."""
    if dc is None or dc.residual.size == 0:
        return Row("all", "plant_dynamics", False, unit="N*m", detail="no plant log rows to check")
    ratio = np.abs(dc.residual) / dc.limit
    row, motor = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return Row(
        drive=str(int(motor) + 1),
        check="plant_dynamics",
        passed=bool(ratio[row, motor] <= 1.0),
        worst=float(abs(dc.residual[row, motor])),
        at_t=float(dc.t[row]),
        tolerance=float(dc.limit[motor]),
        unit="N*m",
        detail=f"{dc.residual.shape[0]} rows, {dc.skipped} left out",
    )


def _status_row(record: RunRecord, node: int, off_time: int) -> Row:
    rec = record.nodes[node]
    plan = record.plan
    status = answers(record, node)
    missing = [k for k in range(record.sent) if k not in status]
    flags = {
        "saturated": sum(s.flag_saturated for s in status.values()),
        "seq_gap": sum(s.flag_seq_gap for s in status.values()),
        "underrun": sum(s.flag_underrun for s in status.values()),
    }
    problems = list(rec.problems)
    cfg = plan.config
    if cfg.profile == Profile.COMPACT and cfg.timing == "realtime":
        # Real time: each request goes out with a setpoint the drive's clock is the lead
        # behind, so it makes an earlier setpoint's answer full: one full status per request.
        if len(rec.status) != record.full_requests:
            problems.append(
                f"{len(rec.status)} full statuses for {record.full_requests} REQUEST_STATUS"
            )
    elif cfg.profile == Profile.COMPACT:
        every = cfg.full_status_every
        asked = [k for k in range(record.sent) if every > 0 and k % every == 0]
        if sorted(rec.status) != asked:
            problems.append(
                f"full statuses for setpoints {sorted(rec.status)[:5]}, requested {asked[:5]}"
            )
    if missing:
        shown = ", ".join(str(k) for k in missing[:5]) + (" ..." if len(missing) > 5 else "")
        problems.append(f"{len(missing)} missing (setpoint {shown})")
    if record.timeout_at is not None and record.timeout_at in missing:
        problems.append(
            f"timeout: no status for setpoint {record.timeout_at} "
            f"(t = {plan.time_us[record.timeout_at] / 1e6:.6f} s) within "
            f"{plan.config.step_timeout_s:g} s"
        )
    problems += [f"{n} flagged {name}" for name, n in flags.items() if n]
    if off_time:
        problems.append(f"{off_time} not at their setpoint's time")
    full = f" ({len(rec.status)} full)" if cfg.profile == Profile.COMPACT else ""
    detail = f"{len(status)}/{record.sent} received{full}" + (
        "; " + "; ".join(problems) if problems else ""
    )
    return Row(str(node), "statuses", not problems, detail=detail)


def _fault_row(record: RunRecord, node: int) -> Row:
    rec = record.nodes[node]
    status = answers(record, node)
    plan = record.plan
    gi = plan.guard_index
    if gi is None:
        if not rec.faults and all(s.state != DriveState.FAULT for s in status.values()):
            return Row(str(node), "faults", True, detail="none")
        last = record.sent - 1
        if (
            plan.config.timing == "realtime"
            and len(rec.faults) == 1
            and rec.faults[0].fault == FaultCode.WATCHDOG
            and rec.faults[0].seq == last & 0xFFFF
            and all(k in status for k in range(record.sent))
            and all(s.state != DriveState.FAULT for s in status.values())
        ):
            # Real time: a stopped stream is a watchdog fault by design (firmware/protocol/
            # README.md); after every status of the run came, it is the stream's end.
            return Row(
                str(node),
                "faults",
                True,
                detail="only the end of the stream: "
                + fault_summary(rec.faults[0], plan.time_us[0]),
            )
        text = "; ".join(fault_summary(f, plan.time_us[0]) for f in rec.faults) or "status in FAULT"
        return Row(str(node), "faults", False, detail=text)
    want = f"CORE (pm3r_status {plan.guard_status}) at seq {gi & 0xFFFF}"
    got = [f for f in rec.faults if f.fault != FaultCode.NONE]
    ok = (
        len(got) == 1
        and got[0].fault == FaultCode.CORE
        and got[0].core_status == plan.guard_status
        and got[0].seq == gi & 0xFFFF
        and gi in status
        and status[gi].state == DriveState.FAULT
    )
    seen = "; ".join(fault_summary(f, plan.time_us[0]) for f in got) or "no fault"
    return Row(
        str(node),
        "faults",
        ok,
        detail=f"guard expected {want} (t = {plan.time_us[gi] / 1e6:.6f} s): {seen}",
    )


def _counter_row(record: RunRecord, node: int) -> Row:
    rec = record.nodes[node]
    if rec.baseline is None or rec.final is None:
        return Row(str(node), "counters", False, detail="no heartbeat to read them from")
    delta = {k: rec.final.counters[k] - rec.baseline.counters[k] for k in rec.final.counters}
    moved = {k: delta[k] for k in QUIET_COUNTERS if delta.get(k, 0)}
    accepted = delta.get("setpoints", 0)
    excused = _stream_end_counts(record, node, moved)
    problems = [f"{k} +{v}" for k, v in moved.items() if k not in excused]
    if accepted != record.sent:
        problems.append(f"{accepted} setpoints accepted of {record.sent} sent")
    detail = f"setpoints +{accepted}" + ("; " + ", ".join(problems) if problems else ", others 0")
    return Row(str(node), "counters", not problems, detail=detail)


def _stream_end_counts(record: RunRecord, node: int, moved: dict[str, int]) -> set[str]:
    """Real time, counts that the stream's end makes by design: the cycles after the last
    setpoint's time hold it (underruns, until DISABLE comes; an underrun before a status would
    be flagged in it, so with every status there and none flagged, each came after the last),
    and a DISABLE that finds the drive past its watchdog already is refused (one)."""
    rec = record.nodes[node]
    if record.plan.config.timing != "realtime" or any(
        k not in rec.status for k in range(record.sent)
    ):
        return set()
    out: set[str] = set()
    if not any(s.flag_underrun for s in rec.status.values()):
        out.add("underrun")
    end_fault = (
        len(rec.faults) == 1
        and rec.faults[0].fault == FaultCode.WATCHDOG
        and rec.faults[0].seq == (record.sent - 1) & 0xFFFF
    )
    if end_fault and moved.get("refused", 0) == 1:
        out.add("refused")
    return out


def _process_row(record: RunRecord) -> Row:
    if not record.exited_early:
        return Row("all", "process", True, detail="drives ran to the end")
    text = ", ".join(f"drive {n} exited with {c}" for n, c in sorted(record.exited_early.items()))
    return Row("all", "process", False, detail=text)


def _bus_row(record: RunRecord) -> Row:
    if not record.bad_frames:
        return Row("all", "bus", True, detail=f"{len(record.capture)} frames, all of the DBC")
    more = f" (+{len(record.bad_frames) - 3} more)" if len(record.bad_frames) > 3 else ""
    return Row("all", "bus", False, detail="; ".join(record.bad_frames[:3]) + more)


def format_table(verdict: Verdict) -> str:
    """The table `pm3r-hil run` prints: one row per drive and check."""
    header = f"{'drive':<6}{'check':<14}{'worst error':>14}{'at t [s]':>11}{'tolerance':>14}  "
    header += f"{'unit':<7}result"
    lines = [header, "-" * len(header)]
    for r in verdict.rows:
        result = "PASS" if r.passed else "FAIL"
        if r.worst is not None and r.tolerance is not None and r.at_t is not None:
            lines.append(
                f"{r.drive:<6}{r.check:<14}{r.worst:>14.3e}{r.at_t:>11.4f}{r.tolerance:>14.3e}  "
                f"{r.unit:<7}{result}"
            )
        else:
            lines.append(
                f"{r.drive:<6}{r.check:<14}{'':>14}{'':>11}{'':>14}  {'':<7}{result}  {r.detail}"
            )
    failed = sum(not r.passed for r in verdict.rows)
    lines.append(
        f"{'PASS' if verdict.passed else 'FAIL'}: {len(verdict.rows) - failed} of "
        f"{len(verdict.rows)} checks passed"
    )
    return "\n".join(lines)
