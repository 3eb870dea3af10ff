"""The real-time stream's record (pm3r_hil.run.runner.player_log, take_record): what the player is
given, and how a candump record becomes the exchange and its timing figures, on hand-made
frames with hand-derived times (no bus: the HIL suite plays and records on vcan)."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from programs import DEFAULT_MACHINE

from pm3r_hil.can.candump import candump_line, parse_candump_line
from pm3r_hil.can.protocol import Command, HostFrame, Profile, Protocol
from pm3r_hil.check.report import realtime_figures
from pm3r_hil.run import records, runner
from pm3r_hil.run.realtime import realtime_timing

PROTO = Protocol()
PERIOD_US = 1000
COUNT = 4


class _NoBus:
    """The player's and the take's side of a link send nothing themselves."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise AssertionError("nothing is sent by the bridge in real time")


def _frame(name: str, node: int | None, values: dict[str, int]) -> can.Message:
    msg = PROTO.db.get_message_by_name(f"{name}_{node}" if node is not None else name)
    signals = {s.name: 0 for s in msg.signals}
    signals.update(values)
    data = msg.encode(signals, strict=False)
    return can.Message(arbitration_id=msg.frame_id, data=data, is_fd=True, is_extended_id=False)


def _record() -> tuple[records.RunRecord, runner.Link]:
    cfg = records.RunConfig(
        trajectory="coning", params=DEFAULT_MACHINE, timing="realtime", nodes=(1, 2)
    )
    us = tuple(PERIOD_US * k for k in range(COUNT))
    frames = tuple(_frame("Setpoint", None, {"seq": k, "time_us": us[k]}) for k in range(COUNT))
    plan = records.Plan(config=cfg, time_us=us, frames=frames, guard_index=None, guard_status=0)
    nodes = {n: records.NodeRecord(n) for n in cfg.nodes}
    record = records.RunRecord(plan=plan, nodes=nodes)
    record.realtime = realtime_timing(1000.0, 1000, 20.0)  # lead 24 ms, watchdog 22 ms
    return record, runner.Link(_NoBus(), PROTO, nodes)  # type: ignore[arg-type]


def test_the_player_sends_enable_setpoint_0_at_once_and_disable_after_the_end() -> None:
    record, link = _record()
    log = runner.player_log(record, link)
    kinds = [(round(f.timestamp * 1e6), f.msg.arbitration_id) for f in log]
    # ENABLE to drives 1 and 2 and setpoint 0 at 0; setpoints 1..3 a period apart; DISABLE to
    # both at the last setpoint's 3 ms + lead 24 ms + min(T + 2 cycles, W / 2) = 3 ms: 30 ms.
    assert kinds == [
        (0, 0x021), (0, 0x022), (0, 0x080), (1000, 0x080), (2000, 0x080), (3000, 0x080),
        (30000, 0x021), (30000, 0x022),
    ]  # fmt: skip
    assert set(record.enable_tokens) == {1, 2}
    enable = PROTO.decode(log[0].msg)
    assert isinstance(enable, HostFrame)
    assert enable.signals["command"] == int(Command.ENABLE)


def test_compact_the_player_requests_full_statuses_with_every_nth_setpoint() -> None:
    record, link = _record()
    cfg = records.RunConfig(
        trajectory="coning",
        params=DEFAULT_MACHINE,
        timing="realtime",
        nodes=(1, 2),
        profile=Profile.COMPACT,
        full_status_every=2,
    )
    record.plan = records.Plan(
        config=cfg,
        time_us=record.plan.time_us,
        frames=record.plan.frames,
        guard_index=None,
        guard_status=0,
    )
    log = runner.player_log(record, link)
    kinds = [(round(f.timestamp * 1e6), f.msg.arbitration_id) for f in log]
    # Every 2nd setpoint (0 and 2) has a REQUEST_STATUS to each drive just before it.
    assert kinds == [
        (0, 0x021), (0, 0x022), (0, 0x021), (0, 0x022), (0, 0x080), (1000, 0x080),
        (2000, 0x021), (2000, 0x022), (2000, 0x080), (3000, 0x080),
        (30000, 0x021), (30000, 0x022),
    ]  # fmt: skip
    commands = [PROTO.decode(log[i].msg) for i in (2, 3, 6, 7)]
    assert all(isinstance(c, HostFrame) for c in commands)
    assert [c.signals["command"] for c in commands if isinstance(c, HostFrame)] == [
        int(Command.REQUEST_STATUS)
    ] * 4
    assert record.full_requests == 2


def test_the_record_is_the_exchange_and_gives_the_lateness() -> None:
    record, link = _record()
    runner.player_log(record, link)  # the ENABLE tokens
    lead = 0.024
    # Departures at 10.000, 10.001, 10.0045 (2.5 ms late), 10.0046 s (1.6 ms); each drive's
    # status k at its time on the drive clock (departure of 0 + t_k + lead) plus 0.2 ms,
    # drive 2's status 3 missing.
    rec: list[tuple[float, can.Message]] = []
    for k, t in enumerate((10.000, 10.001, 10.0045, 10.0046)):
        rec.append((t, record.plan.frames[k]))
    for k in range(COUNT):
        for node in (1, 2):
            if node == 2 and k == 3:
                continue
            st = _frame("Status", node, {"seq": k, "time_us": PERIOD_US * k, "state": 2})
            rec.append((10.0 + k * 1e-3 + lead + 0.0002, st))
    rec.sort(key=lambda x: x[0])
    runner.take_record(record, link, rec)
    assert record.sent == COUNT
    assert sorted(record.nodes[1].status) == [0, 1, 2, 3]
    assert sorted(record.nodes[2].status) == [0, 1, 2]
    assert record.timeout_at == 3
    assert record.departure_late_s == pytest.approx([0.0, 0.0, 0.0025, 0.0016], abs=1e-9)
    assert record.status_late_s[1] == pytest.approx([0.0002] * 4, abs=1e-9)
    fig = realtime_figures(record)
    assert fig is not None
    # Late means more than lead - T = 23 ms: none; one setpoint not answered by both.
    assert (fig["late"], fig["missed"], fig["record_drops"]) == (0, 1, 0)
    # report.py's percentiles of [0, 0, 1.6, 2.5] ms: p50 the third (round(0.5 * 3) = 2).
    assert fig["departure_late"] == {
        "p50": pytest.approx(0.0016), "p99": pytest.approx(0.0025),
        "max": pytest.approx(0.0025), "count": 4,
    }  # fmt: skip


def test_a_candump_line_reads_back(tmp_path: Path) -> None:
    msg = _frame("Setpoint", None, {"seq": 7, "time_us": 7000})
    msg.bitrate_switch = True
    back = parse_candump_line(candump_line(12.345678, "vcan0", msg))
    assert back is not None
    assert (back.timestamp, back.arbitration_id, bytes(back.data)) == (
        12.345678,
        0x080,
        bytes(msg.data),
    )
    assert back.is_fd and back.bitrate_switch
    assert parse_candump_line("DROPCOUNT: dropped 3 CAN frames on 'vcan0'") is None
    del tmp_path


def test_a_record_that_lost_setpoints_is_refused() -> None:
    record, link = _record()
    runner.player_log(record, link)
    # Setpoint 0 missing from the record (the recorder bound late): the first recorded one is
    # setpoint 1, which must not be taken as setpoint 0.
    rec = [(10.001, record.plan.frames[1]), (10.002, record.plan.frames[2])]
    with pytest.raises(records.RunError, match="setpoint 0 is not the plan's"):
        runner.take_record(record, link, rec)
