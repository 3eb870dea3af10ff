"""The fault injector's own logic (pm3r_hil.faults.injector), without CAN: the Injector fed frames
by hand, and the Relay between two python-can virtual buses in this process. The scenarios with
the real drives over vcan are tests/hil/test_faults.py and `make faults`."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import can
import pytest
from status_records import status_record

from pm3r_hil.can.protocol import (
    Command,
    DriveState,
    Fault,
    FaultCode,
    Protocol,
    Status,
)
from pm3r_hil.faults.injector import (
    BABBLE_ID,
    SETPOINT_ID,
    SETPOINT_PHI_X_BIT,
    SETPOINT_SEQ_BIT,
    STATUS_IDS,
    STATUS_SEQ_BIT,
    UNKNOWN_DRIVE_ID,
    Direction,
    FaultPlan,
    Injector,
    Relay,
    babble,
    flip_bits,
    setpoint_seq,
    status_seq,
)
from pm3r_hil.faults.scenarios import Bench, Outcome, format_rows, make_context
from pm3r_hil.model.reference import Setpoint

_names = itertools.count()
ZERO = Setpoint((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return Protocol()


def setpoint(protocol: Protocol, seq: int, phi_x: float = 0.01) -> can.Message:
    sp = Setpoint((phi_x, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return protocol.setpoint_frame(seq, 1000 * seq, sp)


_DBC = Protocol().db


def status(node: int, seq: int) -> can.Message:
    """A Status_N frame encoded from the DBC: seq, the rest zero (q set to tell nodes apart)."""
    msg = _DBC.get_message_by_name(f"Status_{node}")
    values: dict[str, float] = {sig.name: 0 for sig in msg.signals}
    values.update(seq=seq, q=0.001 * node)
    return can.Message(
        arbitration_id=msg.frame_id, is_fd=True, is_extended_id=False, data=msg.encode(values)
    )


def test_the_offsets_are_the_dbcs() -> None:
    setpoint_msg = _DBC.get_message_by_name("Setpoint")
    assert setpoint_msg.frame_id == SETPOINT_ID
    assert setpoint_msg.get_signal_by_name("seq").start == SETPOINT_SEQ_BIT
    assert setpoint_msg.get_signal_by_name("phi_x").start == SETPOINT_PHI_X_BIT
    for node in (1, 2, 3):
        msg = _DBC.get_message_by_name(f"Status_{node}")
        assert msg.frame_id in STATUS_IDS
        assert msg.get_signal_by_name("seq").start == STATUS_SEQ_BIT
    assert all(m.frame_id != UNKNOWN_DRIVE_ID for m in _DBC.messages)
    assert all(m.frame_id > BABBLE_ID for m in _DBC.messages)


def run_down(inj: Injector, frames: list[can.Message]) -> list[int | None]:
    for i, f in enumerate(frames):
        inj.accept(Direction.DOWN, f, float(i))
    return [setpoint_seq(m) for d, m in inj.due(float(len(frames)))]


def test_seq_is_read_where_the_dbc_puts_it(protocol: Protocol) -> None:
    assert setpoint_seq(setpoint(protocol, 0x1234)) == 0x1234
    assert status_seq(status(2, 0xBEEF)) == 0xBEEF
    # Another frame at the setpoint's ID length is not a setpoint; a command is neither.
    cmd = protocol.command_frame(1, Command.PING, 7)
    assert setpoint_seq(cmd) is None and status_seq(cmd) is None


def test_drop_duplicate_and_swap_pick_frames_by_seq(protocol: Protocol) -> None:
    frames = [setpoint(protocol, k) for k in range(6)]
    assert run_down(Injector(FaultPlan(drop=frozenset({2, 3}))), frames) == [0, 1, 4, 5]
    assert run_down(Injector(FaultPlan(duplicate=frozenset({1}))), frames) == [0, 1, 1, 2, 3, 4, 5]
    inj = Injector(FaultPlan(swap=frozenset({1, 4})))
    assert run_down(inj, frames) == [0, 2, 1, 3, 5, 4]
    assert inj.seqs("swapped") == {1, 4}


def test_a_swapped_frame_at_the_end_of_the_stream_is_not_lost(protocol: Protocol) -> None:
    inj = Injector(FaultPlan(swap=frozenset({2})))
    assert run_down(inj, [setpoint(protocol, k) for k in range(3)]) == [0, 1]
    assert [setpoint_seq(m) for _, m in inj.flush_held()] == [2]


def test_other_frames_pass_untouched(protocol: Protocol) -> None:
    inj = Injector(FaultPlan(drop=frozenset({0, 1}), up_drop=frozenset({1})))
    cmd = protocol.command_frame(1, Command.PING, 1)  # token 1 where a seq could be
    inj.accept(Direction.DOWN, cmd, 0.0)
    beat = can.Message(arbitration_id=0x701, is_fd=True, data=bytes(32))
    inj.accept(Direction.UP, beat, 0.0)
    out = inj.due(0.0)
    assert [(d, m.arbitration_id) for d, m in out] == [
        (Direction.DOWN, 0x021),
        (Direction.UP, 0x701),
    ]
    assert bytes(out[0][1].data) == bytes(cmd.data)
    assert inj.events == []


def test_a_flipped_bit_changes_exactly_that_bit(protocol: Protocol) -> None:
    frame = setpoint(protocol, 3, phi_x=0.01)
    inj = Injector(FaultPlan(flip={3: (SETPOINT_PHI_X_BIT,)}))
    inj.accept(Direction.DOWN, frame, 0.0)
    [(_, out)] = inj.due(0.0)
    diff = [a ^ b for a, b in zip(out.data, frame.data, strict=True)]
    assert diff[6] == 1 and sum(1 for d in diff if d) == 1  # bit 48: byte 6, bit 0
    msg = protocol.db.get_message_by_name("Setpoint")
    before = msg.decode(bytes(frame.data), scaling=False)
    after = msg.decode(bytes(out.data), scaling=False)
    assert isinstance(before, dict) and isinstance(after, dict)
    raw_before, raw_after = before["phi_x"], after["phi_x"]
    assert isinstance(raw_before, int) and isinstance(raw_after, int)
    assert abs(raw_after - raw_before) == 1  # one LSB, 2^-31 rad
    assert inj.count("flipped") == 1


def test_flip_bits_refuses_a_bit_outside_the_payload() -> None:
    assert flip_bits(b"\x00\x00", [15]) == bytearray(b"\x00\x80")
    with pytest.raises(ValueError, match="outside a 2-byte payload"):
        flip_bits(b"\x00\x00", [16])


def test_delay_with_jitter_keeps_order_and_bounds(protocol: Protocol) -> None:
    delay, jitter = 0.010, 0.005
    inj = Injector(FaultPlan(delay_s=delay, jitter_s=jitter, seed=5))
    arrivals = [0.001 * k for k in range(50)]
    for k, t in enumerate(arrivals):
        inj.accept(Direction.DOWN, setpoint(protocol, k), t)
    assert inj.due(delay - 1e-9) == []  # nothing before the fixed delay
    released: list[tuple[float, int]] = []
    t = 0.0
    while (nxt := inj.next_release()) is not None:
        t = nxt
        released += [(t, setpoint_seq(m) or 0) for _, m in inj.due(t)]
    assert [s for _, s in released] == list(range(50))  # a queue: never reordered
    last = 0.0
    for (at, k), arrival in zip(released, arrivals, strict=True):
        # Its own draw, or held behind the frame before it: never beyond that.
        assert arrival + delay <= at <= max(arrival + delay + jitter, last) + 1e-12, k
        last = at
    # The jitter is really drawn (not all at the fixed delay).
    assert len({round(at - a, 9) for (at, _), a in zip(released, arrivals, strict=True)}) > 10


def test_status_faults_on_the_way_back() -> None:
    plan = FaultPlan.once(up_drop=1, up_duplicate=2, up_truncate=3, up_unknown=4, up_swap=5)
    inj = Injector(plan)
    for seq in range(1, 6):
        for node in (1, 2, 3):
            inj.accept(Direction.UP, status(node, seq), 0.0)
    out = [(m.arbitration_id, status_seq(m), len(m.data)) for _, m in inj.due(0.0)]
    assert (0x101, 1, 48) not in out and len([o for o in out if o[1] == 1]) == 0
    assert [o for o in out if o[1] == 2] == [
        (0x101, 2, 48),
        (0x101, 2, 48),
        (0x102, 2, 48),
        (0x102, 2, 48),
        (0x103, 2, 48),
        (0x103, 2, 48),
    ]
    assert sum(1 for o in out if o[1] == 3 and o[2] == 8) == 3
    unknown = [o for o in out if o[0] == UNKNOWN_DRIVE_ID]
    assert len(unknown) == 3
    assert [o[0] for o in out if o[1] == 5] == [0x102, 0x101, 0x103]  # node 1 behind node 2


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC, can.BusABC, can.BusABC]]:
    """(bridge, relay host side, relay drive side, drive) on two virtual channels."""
    n = next(_names)
    h, d = f"fi-host-{n}", f"fi-drive-{n}"
    made = [can.Bus(interface="virtual", channel=c) for c in (h, h, d, d)]
    yield made[0], made[1], made[2], made[3]
    for b in made:
        b.shutdown()


def recv_all(bus: can.BusABC, count: int, timeout: float = 2.0) -> list[can.Message]:
    got: list[can.Message] = []
    end = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < end:
        m = bus.recv(timeout=0.05)
        if m is not None:
            got.append(m)
    return got


def test_relay_forwards_both_ways_through_the_plan(
    protocol: Protocol, buses: tuple[can.BusABC, can.BusABC, can.BusABC, can.BusABC]
) -> None:
    bridge, rh, rd, drive = buses
    with Relay(rh, rd, FaultPlan(drop=frozenset({2}))) as relay:
        for k in range(5):
            bridge.send(setpoint(protocol, k))
        got = recv_all(drive, 4)
        drive.send(status(1, 7))
        back = recv_all(bridge, 1)
        assert recv_all(drive, 1, timeout=0.2) == []  # nothing more came
    assert [setpoint_seq(m) for m in got] == [0, 1, 3, 4]
    assert [status_seq(m) for m in back] == [7]
    assert relay.injector.seqs("dropped") == {2}
    assert relay.injector.forwarded == {Direction.DOWN: 4, Direction.UP: 1}


def test_relay_records_what_it_cannot_deliver(
    protocol: Protocol,
    buses: tuple[can.BusABC, can.BusABC, can.BusABC, can.BusABC],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    bridge, rh, rd, _ = buses

    def down(msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Network is down")

    monkeypatch.setattr(rd, "send", down)
    with Relay(rh, rd, FaultPlan()) as relay:
        for k in (4, 5):
            bridge.send(setpoint(protocol, k))
        end = time.monotonic() + 2.0
        while len(relay.stats.undeliverable) < 2 and time.monotonic() < end:
            time.sleep(0.01)
    assert relay.stats.lost_setpoints() == {4, 5}


def test_babble_sends_above_every_pm3r_frame(
    buses: tuple[can.BusABC, can.BusABC, can.BusABC, can.BusABC],
) -> None:
    bridge, listener, _, _ = buses
    assert babble(bridge, 5, fd=False) == 5
    got = recv_all(listener, 5)
    assert len(got) == 5 and all(m.arbitration_id == 0x001 and not m.is_fd for m in got)
    assert all(m.arbitration_id < 0x011 for m in got)  # Fault_1, the highest pm3r priority


def test_the_table_counts_survivors_and_names_failed_checks() -> None:
    good = Outcome("a", "x happens")
    good.check("x", True)
    good.conclude("x happened")
    bad = Outcome("b", "y happens")
    bad.check("y", False)
    bad.check("z", True)
    bad.conclude("y did not")
    text = format_rows([good, bad])
    assert "b: FAILED: y" in text and "z" not in text.split("FAILED: y")[1]
    assert text.endswith("fault scenarios survived: 1 of 2")
    assert good.as_json()["verdict"] == "survived" and bad.as_json()["verdict"] == "FAILED"


def test_a_new_plan_keeps_the_frames_in_flight(protocol: Protocol) -> None:
    inj = Injector(FaultPlan(delay_s=1.0, swap=frozenset({1})))
    for k in range(2):
        inj.accept(Direction.DOWN, setpoint(protocol, k), 0.0)
    inj = inj.with_plan(FaultPlan(drop=frozenset({3})))
    inj.accept(Direction.DOWN, setpoint(protocol, 3), 0.5)
    assert inj.due(0.9) == []  # setpoint 0 is still under the old plan's delay
    assert [setpoint_seq(m) for _, m in inj.due(1.0)] == [0]
    assert [setpoint_seq(m) for _, m in inj.flush_held()] == [1]
    assert inj.seqs("dropped") == {3} and inj.seqs("swapped") == {1}


def _status(node: int, k: int, state: DriveState) -> Status:
    """ENABLED, or FAULT on PEER."""
    fault = FaultCode.PEER if state == DriveState.FAULT else FaultCode.NONE
    return replace(status_record(node, k, state=state), fault=fault)


def _peer_fault(node: int, k: int) -> Fault:
    return Fault(node, FaultCode.PEER, 0, DriveState.ENABLED, k, 1000 * k, 3)


def test_a_stream_after_a_recovery_waits_for_every_drive_again(tmp_path: Path) -> None:
    # drive_restart's second stream (make faults): the three drives stopped on PEER at 13,
    # were cleared and enabled, and stream again from index 40. Their faults and statuses of
    # the first stream must not count as a stop of the second, or the bench awaits no status
    # and sends the stream without lockstep's pacing (the drives then saw each other silent).
    b = Bench(make_context(tmp_path, Path("/bin/true"), "vcan0", "vcan2"), "resume")
    for n, rec in b.record.nodes.items():
        rec.status.update({k: _status(n, k, DriveState.ENABLED) for k in range(13)})
        rec.status[13] = _status(n, 13, DriveState.FAULT)
        rec.faults.append(_peer_fault(n, 13))
    b._note_stops()
    assert b.answering == set()
    b.resume(40)
    b._note_stops()
    assert b.answering == {1, 2, 3}
    # A fault of the new stream stops its drive, and so does a status of it not ENABLED.
    b.record.nodes[2].faults.append(_peer_fault(2, 44))
    b.record.nodes[3].status[44] = _status(3, 44, DriveState.FAULT)
    b.record.nodes[1].status[44] = _status(1, 44, DriveState.ENABLED)
    b._note_stops()
    assert b.answering == {1}
