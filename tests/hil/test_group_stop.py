"""Group stop (firmware/include/pm3r/pm3r_peer.h) with the real drives: one of the three is
killed (SIGKILL) mid-stream and the other two must stop, fault PEER naming it.

Lockstep: the stream's time decides. The killed drive answered setpoint 9 and never 10; with
the default 3 periods the others answer 10, 11 and 12 and setpoint 13 in FAULT, its Fault
frame's time 13 ms: 3 setpoint periods of stream time after the first setpoint it missed.

Real time: the drive clock decides, up to the newest setpoint; the reaction is measured both
on the drive clock (from the killed drive's last status to the others' Fault frames) and on
the host's clock (from the kill to the Fault frames' arrival), and written to
$PM3R_HIL_RESULTS when make test-hil sets it. In the VM a drive process is not scheduled for
tens of ms at times, which its peers cannot tell from a dead drive: there the run allows
PEER_PERIODS (100 ms) of silence, not the 3 periods (30 ms) a native run can hold.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import can
from conftest import SKIP_REALTIME_IN_GUEST, Hil, Session

from pm3r_hil.can.protocol import DriveState, Fault, FaultCode, Status, Variant
from pm3r_hil.run.planning import make_plan
from pm3r_hil.run.records import DriveLaunch, NodeRecord
from pm3r_hil.run.runner import DriveProcesses, execute, store_frame

LIVE = (1, 2)
KILLED = 3
PEER_PERIODS = 10


def _kill(s: Session) -> float:
    """SIGKILL to the drive of node KILLED (its own pid); returns when, on the link's clock."""
    proc = s.drives.procs[KILLED]
    at = s.link.now()
    proc.kill()
    proc.wait(timeout=5.0)
    return at


def _note(line: dict[str, object]) -> None:
    path = os.environ.get("PM3R_HIL_RESULTS")
    if path:
        with Path(path).open("a", encoding="utf-8") as f:
            f.write(json.dumps(line) + "\n")


def test_a_killed_drive_stops_the_other_two_in_lockstep(hil: Hil, tmp_path: Path) -> None:
    rate = 1000.0
    frames, _ = hil.coning_frames(30, rate)
    with hil.session(tmp_path) as s:
        for k in range(10):
            assert len(s.step(frames[k], k)) == 3
        _kill(s)
        stopped_at = None
        for k in range(10, 30):
            s.send(frames[k], k)
            nodes = [s.record.nodes[n] for n in LIVE]

            def answered(k: int = k, nodes: list[NodeRecord] = nodes) -> bool:
                return all(k in n.status for n in nodes)

            s.collect(5.0, answered)
            assert all(k in n.status for n in nodes), f"no status for setpoint {k}"
            if all(n.status[k].state == DriveState.FAULT for n in nodes):
                stopped_at = k
                break
        s.collect(1.0, lambda: all(s.record.nodes[n].faults for n in LIVE))
    assert stopped_at == 13, "3 periods after setpoint 10, the first the killed drive missed"
    for node in LIVE:
        rec = s.record.nodes[node]
        assert [f.fault for f in rec.faults] == [FaultCode.PEER], node
        assert rec.faults[0].detail == KILLED, node
        assert rec.faults[0].time_us == 13_000, node
        assert [rec.status[k].state for k in range(10, 13)] == [DriveState.ENABLED] * 3, node
        assert rec.status[13].fault == FaultCode.PEER, node
        assert rec.status[13].tau_cmd == 0.0, node
    _note({"group_stop": "lockstep", "periods_after_first_missed": stopped_at - 10})


def test_a_killed_drive_stops_the_other_two_in_real_time(hil: Hil, tmp_path: Path) -> None:
    rate = 100.0  # setpoints per second, 3 ahead of the drives' clock
    period_us = round(1e6 / rate)
    cycle_us = 1000
    frames, _ = hil.coning_frames(100, rate)
    args = (
        "--watchdog-ms",
        "500",
        "--cycle-rate",
        str(1_000_000 // cycle_us),
        "--peer-timeout-periods",
        str(PEER_PERIODS),
    )
    kill_k = 30
    faults: dict[int, tuple[Fault, float]] = {}
    with hil.session(tmp_path, timing="realtime", drive_args=args) as s:
        start = time.monotonic()
        killed_at = None
        for k, frame in enumerate(frames):
            due = start + max(0.0, (k - 3) / rate)
            deadline = s.link.now() + max(0.0, due - time.monotonic())
            while (got := s.link.receive(deadline)) is not None:
                store_frame(s.record, s.link, got)
                if isinstance(got, Fault) and got.node not in faults:
                    faults[got.node] = (got, s.link.now())
            if k == kill_k:
                killed_at = _kill(s)
            elif killed_at is None:
                assert not faults, f"a fault while all three ran: {faults}"
            if all(n in faults for n in LIVE):
                break
            s.send(frame, k)
        deadline = s.link.now() + 5.0
        while not all(n in faults for n in LIVE) and (got := s.link.receive(deadline)):
            store_frame(s.record, s.link, got)
            if isinstance(got, Fault) and got.node not in faults:
                faults[got.node] = (got, s.link.now())
    assert killed_at is not None
    last3 = max(
        (st for st in s.record.nodes[KILLED].status.values() if isinstance(st, Status)),
        key=lambda st: st.time_us,
    )
    drive_clock_us = {}
    host_s = {}
    for node in LIVE:
        assert node in faults, f"drive {node} did not stop"
        fault, seen_at = faults[node]
        assert fault.fault == FaultCode.PEER, node
        assert fault.detail == KILLED, node
        drive_clock_us[node] = fault.time_us - last3.time_us
        host_s[node] = seen_at - killed_at
    # The first to stop decided on its own, by the rule: at the first cycle more than N periods
    # past the killed drive's last status, or later if the stream itself ran late (silence is
    # judged up to the newest setpoint only). The other may stop sooner on its own clock (on
    # the first one's Fault frame, its clock behind by the latency it took setpoint 0 with).
    first = min(LIVE, key=lambda n: faults[n][1])
    assert drive_clock_us[first] > PEER_PERIODS * period_us, drive_clock_us
    _note(
        {
            "group_stop": "realtime",
            "rate_hz": rate,
            "periods": PEER_PERIODS,
            "drive_clock_us_after_last_status": drive_clock_us,
            "host_s_after_kill": {n: round(v, 4) for n, v in host_s.items()},
        }
    )
    print(
        f"group stop, real time at {rate:g} Hz: drive clock {drive_clock_us} us after the "
        f"killed drive's last status; host clock {host_s} s after the kill"
    )


@SKIP_REALTIME_IN_GUEST
def test_a_killed_drive_stops_the_other_two_at_1khz_in_real_time(hil: Hil, tmp_path: Path) -> None:
    """`pm3r-hil run --realtime --rate 1000`'s stream (canplayer, recorded by candump) with
    drive 3 killed half a second in: drives 1 and 2 fault PEER naming it, on their own clocks
    past the group stop's periods after its last status (the bridge sets them to cover the
    host's allowed lateness J, pm3r_hil.run.realtime: (J + T) / T periods, 21 in the guest, 4
    natively), and within 3 T + J plus the stream's measured lateness and a control cycle."""
    cfg = hil.config("coning", Variant.F32, 1000.0, 2.0, timing="realtime")
    plan, _ = make_plan(hil.ref, hil.params, hil.protocol, cfg)
    drives = DriveProcesses(DriveLaunch(hil.drive, ()), cfg, tmp_path)
    timers: list[threading.Timer] = []

    def playing() -> None:
        timers.append(threading.Timer(0.5, drives.procs[KILLED].kill))
        timers[0].start()

    try:
        with can.Bus(interface="socketcan", channel=cfg.channel, fd=True) as bus:
            record = execute(plan, hil.protocol, bus, drives, progress=False, playing=playing)
    finally:
        for t in timers:
            t.cancel()
        drives.stop()
    rt = record.realtime
    assert rt is not None and timers
    early = {n: r.faults for n, r in record.nodes.items() if n != KILLED and r.faults}
    assert record.nodes[KILLED].status, f"drive {KILLED} answered nothing before the kill: {early}"
    last3 = max(st.time_us for st in record.nodes[KILLED].status.values())
    reaction_us = {}
    for node in LIVE:
        faults = [f for f in record.nodes[node].faults if f.fault != FaultCode.NONE]
        assert faults, f"drive {node} did not stop"
        first = faults[0]
        assert first.fault == FaultCode.PEER, (node, first)
        assert first.detail == KILLED, (node, first)
        reaction_us[node] = (first.time_us - last3) & 0xFFFFFFFF
    # The first to stop decided on its own clock, by the rule; the other may have stopped on
    # its Fault frame, sooner. Silence is judged up to the newest setpoint only, so a stream
    # that ran late (its departures' worst, measured) moves the stop by as much.
    late_us = max(0.0, max(record.departure_late_s, default=0.0)) * 1e6
    bound_us = 3 * rt.period_us + rt.jitter_ms * 1000.0 + late_us + rt.cycle_us
    assert min(reaction_us.values()) > rt.peer_periods * rt.period_us, reaction_us
    assert max(reaction_us.values()) <= bound_us, (reaction_us, bound_us)
    _note(
        {
            "group_stop": "realtime_1khz",
            "rate_hz": 1000.0,
            "periods": rt.peer_periods,
            "drive_clock_us_after_last_status": reaction_us,
            "departure_late_max_us": round(late_us),
        }
    )
    print(f"group stop, real time at 1 kHz: {reaction_us} us after the killed drive's last status")
