"""Status_N records as the host side decodes them, built by hand for the tests that feed a
run's bookkeeping (checker, bench, closed loop) without a drive."""

from __future__ import annotations

from collections.abc import Sequence

from pm3r_hil.can.protocol import DriveState, FaultCode, OutputMode, Status


def status_record(
    node: int,
    seq: int,
    time_us: int | None = None,
    *,
    state: DriveState = DriveState.ENABLED,
    values: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
) -> Status:
    """Drive node's status for setpoint seq: at time_us (default 1000 seq: a 1 kHz stream), in
    state, feedforward, no flag, no fault, values (q m, qd m/s, qdd m/s^2, tau N*m), everything
    else 0 (dataclasses.replace sets a flag or a fault)."""
    q, qd, qdd, tau = values
    return Status(
        node=node, seq=seq, time_us=1000 * seq if time_us is None else time_us, state=state,
        output_mode=OutputMode.FEEDFORWARD, flag_saturated=False, flag_seq_gap=False,
        flag_underrun=False, fault=FaultCode.NONE, q=q, qd=qd, qdd=qdd, tau=tau, power=0.0,
        theta_cmd=0.0, omega_cmd=0.0, tau_cmd=0.0, compute_ns=0,
    )  # fmt: skip
