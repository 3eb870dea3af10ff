"""Bad frames are rejected and counted, and change nothing (pm3r_drive.h, "Frame checks").

In the middle of a lockstep stream each drive gets: a Setpoint 48 bytes long, a Setpoint as a
classic 8-byte CAN frame (both "bad length"), a Setpoint with phi_x = 0.6 rad, beyond both the
DBC's range and the machine's phi_max of 0.5 rad ("bad range"), and a frame with an ID the DBC
does not have ("unknown id"). None may be answered; the counters must say exactly that; the
state stays ENABLED; and the next valid setpoint is answered as if nothing had come between,
within the float tolerances of the reference, with no sequence gap flagged.
"""

from __future__ import annotations

from pathlib import Path

import can
from conftest import Hil, setpoint_of

from pm3r_hil.can.protocol import DriveState, Variant
from pm3r_hil.check.checker import TOLERANCES


def test_bad_length_and_out_of_range_setpoints_are_rejected(hil: Hil, tmp_path: Path) -> None:
    frames, exp = hil.coning_frames(6, 1000.0)
    values = hil.protocol.setpoint_values(3, 3000, setpoint_of(exp, 3))
    out_of_range = dict(values, phi_x=0.6)
    bad = [
        hil.protocol.raw_setpoint(values, length=48),
        can.Message(arbitration_id=0x080, is_fd=False, is_extended_id=False, data=bytes(8)),
        hil.protocol.raw_setpoint(out_of_range),
        can.Message(arbitration_id=0x7FF, is_fd=True, is_extended_id=False, data=bytes(64)),
    ]
    with hil.session(tmp_path) as s:
        for k in range(3):
            assert len(s.step(frames[k], k)) == 3
        before = s.ping()
        for frame in bad:
            s.send(frame, 3)
        after = s.ping()  # the drives handle frames in order: the PING comes after all four
        answered = {n: n_rec.status.get(3) for n, n_rec in s.record.nodes.items()}
        assert answered == {1: None, 2: None, 3: None}, "a rejected setpoint was answered"
        statuses = s.step(frames[3], 3)
        final = s.ping()
    tol = TOLERANCES[Variant.F32]
    for node in (1, 2, 3):
        delta = {
            k: after[node].counters[k] - before[node].counters[k] for k in before[node].counters
        }
        assert delta == {
            "setpoints": 0,
            "bad_length": 2,
            "bad_range": 1,
            "refused": 0,
            "unknown_id": 1,
            "seq_gap": 0,
            "underrun": 0,
            "tx_error": 0,
        }, node
        assert after[node].state == DriveState.ENABLED
        st = statuses[node]
        assert st.state == DriveState.ENABLED and not st.flag_seq_gap
        assert abs(st.q - exp.q[3, node - 1]) <= tol.q_m
        assert final[node].counters["setpoints"] == 4
