"""The bridge's side of group stop: a drive's PEER fault (firmware/protocol/pm3r.dbc, fault 5,
detail the peer's node) decodes to FaultCode.PEER and is reported naming that drive."""

from __future__ import annotations

import can

from pm3r_hil.protocol import Fault, FaultCode, Protocol
from pm3r_hil.runner import fault_summary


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
        assert str(signal.choices[6]) == "PARAMS"  # the last: ENABLE with another set
        assert signal.maximum == 6
