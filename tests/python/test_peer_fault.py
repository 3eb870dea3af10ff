"""The bridge's side of group stop: a drive's PEER fault (firmware/protocol/pm3r.dbc, fault 5,
detail the peer's node) decodes to FaultCode.PEER and is reported naming that drive."""

from __future__ import annotations

import can

from pm3r_hil.can.protocol import Fault, FaultCode, Protocol
from pm3r_hil.run.records import fault_summary, stream_time_s


def _fault_frame(node: int, fault: int, detail: int, seq: int, time_us: int) -> can.Message:
    msg = Protocol().fault[node]
    data = msg.encode(
        {
            "fault": fault,
            "core_status": 0,
            "state_before": 2,
            "seq": seq,
            "time_us": time_us,
            "detail": detail,
            "param_id": 0,
            "peer_param_id": 0,
        }
    )
    return can.Message(arbitration_id=msg.frame_id, data=data, is_fd=True, is_extended_id=False)


def test_a_peer_fault_decodes_and_names_the_peer() -> None:
    decoded = Protocol().decode(_fault_frame(1, 5, 3, 13, 13_000))
    assert isinstance(decoded, Fault)
    assert decoded.node == 1
    assert decoded.fault == FaultCode.PEER
    assert decoded.detail == 3
    assert fault_summary(decoded) == "PEER (drive 3) at seq 13, t = 0.013000 s"


def test_the_dbc_value_table_has_peer() -> None:
    p = Protocol()
    for msg in (p.fault[2], p.status[3], p.heartbeat[1]):
        signal = msg.get_signal_by_name("fault")
        assert signal.choices is not None
        assert str(signal.choices[5]) == "PEER"
        assert str(signal.choices[6]) == "PARAMS"  # ENABLE with another set
        assert str(signal.choices[7]) == "POWER_STAGE"  # the last: the power stage's fault
        assert signal.maximum == 7


def test_a_fault_in_the_lead_is_before_setpoint_0_not_at_2_pow_32() -> None:
    # A real-time drive's clock starts the lead (4 ms) short of setpoint 0's time 0: modulo
    # 2^32 us, 4294963296. On the stream's base that is -4 ms.
    decoded = Protocol().decode(_fault_frame(2, 5, 1, 2, 2**32 - 4000))
    assert isinstance(decoded, Fault)
    assert fault_summary(decoded) == "PEER (drive 1) at seq 2, t = -0.004000 s"
    # Around a later setpoint 0 the same rule: nearest to it modulo 2^32.
    assert stream_time_s(2**32 - 4000, 1_000_000) == -0.004
    assert stream_time_s(1_500_000, 1_000_000) == 1.5
    assert stream_time_s(3_000_000_000, 0) == (3_000_000_000 - 2**32) / 1e6
