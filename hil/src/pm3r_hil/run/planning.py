"""What `pm3r-hil run` streams and what it expects back, from the reference model.

The setpoints are the reference trajectory sampled at t_k = time_us_k / 1e6, time_us_k =
round(k * 1e6 / rate) (so the time on the wire and the time the reference is evaluated at are
the same number), k = 0 .. floor(duration * rate), as `pm3r-ref simulate` samples. Expected
values come from the reference at those times (pm3r_hil.model.reference: no copy of the model here),
with the run's constant external wrench, if any, as the drives get it in the Wrench frame. In
the compact profile they come from the reference at the setpoints as the drives decode them
from the SetpointCompact frames (pm3r_hil.can.protocol.CompactDecoder): that frame's resolutions are
command resolutions (docs/protocol.md, "Profiles").
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import can
import numpy as np

from pm3r_hil.bounds import STREAM_S_MAX, check_setpoints
from pm3r_hil.can.protocol import Profile, Protocol, ProtocolError, SetpointLike, Wrench
from pm3r_hil.model.params_layout import ParamsStruct
from pm3r_hil.model.reference import Expected, Reference, Setpoint, Trajectory
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run.records import Plan, RunConfig, RunError


def sample_times_us(rate_hz: float, duration_s: float) -> list[int]:
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise RunError(f"--rate must be a positive number of setpoints per second, got {rate_hz}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise RunError(f"--duration must be a positive number of seconds, got {duration_s}")
    # The same count as pm3r-ref simulate: floor(duration * rate) + 1, with its allowance.
    try:
        n = check_setpoints(rate_hz, duration_s)
    except ValueError as exc:
        raise RunError(str(exc)) from None
    if (n - 1) / rate_hz > STREAM_S_MAX:
        raise RunError(
            f"{duration_s:g} s is longer than the {STREAM_S_MAX:g} s the frames' 32-bit "
            "time stamps in us reach"
        )
    if n < 2:
        raise RunError(f"{duration_s} s at {rate_hz} Hz is a single setpoint; need at least 2")
    us = [round(k * 1e6 / rate_hz) for k in range(n)]
    if len(set(us)) != n:
        raise RunError(f"--rate {rate_hz} Hz is finer than the protocol's 1 us time stamps")
    return us


def check_wrench(wrench: Wrench, params: ParamsStruct) -> None:
    """RunError unless every component is within the machine's limits (the drives count a
    Wrench beyond them as bad_range and keep the old one: firmware/protocol/README.md)."""
    lim = params.limits
    for name, vec, limit, unit in (
        ("force", wrench.force, lim.force_max, "N"),
        ("point", wrench.point, lim.point_max, "m"),
        ("moment", wrench.moment, lim.moment_max, "N*m"),
    ):
        for axis, v in zip("xyz", vec, strict=True):
            if not (math.isfinite(v) and abs(v) <= limit):
                raise RunError(
                    f"--{name}: {name}_{axis} = {v:g} {unit} is beyond the machine's limit "
                    f"of {limit:g} {unit}"
                )


def expected_at(
    ref: Reference,
    params: ParamsStruct,
    traj: Trajectory,
    times: Sequence[float],
    wrench: Wrench | None,
) -> Expected:
    """The reference at the times (s), with the run's wrench."""
    return ref.expected(params, traj, times, wrench=wrench)


class SetpointsEvaluator:
    """The reference at given setpoints with the run's wrench (the checker's setpoints_at: the
    closed loop's statuses past the last setpoint, at the drive's extrapolation of it)."""

    def __init__(self, ref: Reference, params: ParamsStruct, wrench: Wrench | None) -> None:
        self._ref, self._params, self._wrench = ref, params, wrench

    def __call__(
        self,
        times: Sequence[float],
        phi: FloatArray,
        dphi: FloatArray,
        ddphi: FloatArray,
        dddphi: FloatArray,
    ) -> Expected:
        return self._ref.expected_at_setpoints(
            self._params,
            times,
            phi=phi,
            dphi=dphi,
            ddphi=ddphi,
            dddphi=dddphi,
            wrench=self._wrench,
        )


def make_plan(
    ref: Reference, params: ParamsStruct, protocol: Protocol, cfg: RunConfig
) -> tuple[Plan, Expected]:
    """Samples the trajectory, evaluates the reference (all samples) and encodes every
    setpoint up to the first the guard refuses."""
    wrench_frame = None
    if cfg.wrench is not None:
        check_wrench(cfg.wrench, params)
        try:
            wrench_frame = protocol.wrench_frame(
                cfg.wrench.force, cfg.wrench.point, cfg.wrench.moment
            )
        except ProtocolError as exc:
            raise RunError(f"the wrench does not fit the protocol: {exc}") from exc
    with ref.trajectory(cfg.trajectory) as traj:
        duration = cfg.duration_s if cfg.duration_s is not None else traj.duration
        us = sample_times_us(cfg.rate_hz, duration)
        if cfg.profile == Profile.COMPACT:
            compact = _compact_frames(protocol, params, cfg, traj, us)
            dec = compact[1]
            expected = ref.expected_at_setpoints(
                params,
                [u / 1e6 for u in us],
                phi=dec["phi"],
                dphi=dec["dphi"],
                ddphi=dec["ddphi"],
                dddphi=dec["dddphi"],
                wrench=cfg.wrench,
            )
        else:
            expected = expected_at(ref, params, traj, [u / 1e6 for u in us], cfg.wrench)
    refused = np.flatnonzero(expected.guard != 0)
    guard_index = int(refused[0]) if refused.size else None
    count = guard_index + 1 if guard_index is not None else len(us)
    frames = []
    for k in range(count):
        if cfg.profile == Profile.COMPACT:
            frames.append(compact[0][k])
            continue
        sp = Setpoint(expected.phi[k], expected.dphi[k], expected.ddphi[k], expected.dddphi[k])
        try:
            frames.append(protocol.setpoint_frame(k, us[k], sp))
        except ProtocolError as exc:
            raise _unfit(cfg, us[k], exc) from exc
    plan = Plan(
        config=cfg,
        time_us=tuple(us[:count]),
        frames=tuple(frames),
        guard_index=guard_index,
        guard_status=int(expected.guard[guard_index]) if guard_index is not None else 0,
        wrench_frame=wrench_frame,
        phi0=_vec3(expected.phi[0]),
        dphi0=_vec3(expected.dphi[0]),
        leads=(params.chain[0].lead, params.chain[1].lead, params.chain[2].lead),
        compact_lsb=protocol.compact_lsb() if cfg.profile == Profile.COMPACT else None,
    )
    return plan, expected


def _unfit(cfg: RunConfig, time_us: int, exc: ProtocolError) -> RunError:
    return RunError(
        f"{cfg.trajectory}: the setpoint at t = {time_us / 1e6:.6f} s does not fit the "
        f"protocol: {exc.args[0] if exc.args else exc}"
    )


def compact_stream(
    protocol: Protocol, dddphi_max: float, us: Sequence[int], setpoints: Sequence[SetpointLike]
) -> tuple[list[can.Message], dict[str, FloatArray]]:
    """The SetpointCompact frames of the setpoints at the times us (setpoint k with seq k), and
    the setpoints each drive decodes from them (phi, dphi, ddphi, dddphi: (n, 3) each), on a
    machine whose dddphi limit is dddphi_max. ProtocolError (its args[1] the index) for a
    setpoint that does not fit the frame."""
    decoder = protocol.compact_decoder(dddphi_max)
    frames = []
    rows: dict[str, list[tuple[float, float, float]]] = {
        k: [] for k in ("phi", "dphi", "ddphi", "dddphi")
    }
    for k, (t, sp) in enumerate(zip(us, setpoints, strict=True)):
        try:
            frame = protocol.setpoint_compact_frame(k, t, sp)
        except ProtocolError as exc:
            raise ProtocolError(str(exc), k) from exc
        got = decoder.take(bytes(frame.data))
        if got is None:
            raise ProtocolError(
                f"setpoint {k}: its time is not 1..32767 us after the one before", k
            )
        frames.append(frame)
        for key, vec in rows.items():
            vec.append(getattr(got, key))
    return frames, {k: np.array(v, dtype=np.float64).reshape(-1, 3) for k, v in rows.items()}


def _compact_frames(
    protocol: Protocol, params: ParamsStruct, cfg: RunConfig, traj: Trajectory, us: Sequence[int]
) -> tuple[list[can.Message], dict[str, FloatArray]]:
    """The compact profile's stream of the trajectory (compact_stream): its resolutions are
    the commands', so the drives are checked against the reference at the setpoints as decoded
    (docs/protocol.md, "Profiles")."""
    try:
        return compact_stream(
            protocol, params.limits.dddphi_max, us, [traj.sample(t / 1e6) for t in us]
        )
    except ProtocolError as exc:
        k = int(exc.args[1]) if len(exc.args) > 1 else 0
        raise _unfit(cfg, us[k], exc) from exc


def _vec3(row: Sequence[float]) -> tuple[float, float, float]:
    return (float(row[0]), float(row[1]), float(row[2]))
