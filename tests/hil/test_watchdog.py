"""The drives' watchdog (pm3r_drive.h): a WATCHDOG fault when the setpoint stream stops.

Real time: the drive's clock runs on; watchdog_us past the newest setpoint it faults, and
says how long it waited (Fault.detail, us). Lockstep has no clock of its own, so there the
stream "stops" as a hole in the time stamps: a setpoint more than watchdog_us after the
previous one faults instead of being used.
"""

from __future__ import annotations

import time
from pathlib import Path

from conftest import Hil

from pm3r_hil.can.protocol import DriveState, FaultCode
from pm3r_hil.model.reference import Setpoint

WATCHDOG_MS = 500  # long enough that the VM's slow, loaded Python never starves the stream
# Group stop's silence allowed as long as the watchdog (50 periods of the 100 Hz stream): the
# VM stalls a drive process for tens of ms, which its peers would take for a dead drive.
PEER_PERIODS = 50


def test_watchdog_trips_when_the_realtime_stream_stops(hil: Hil, tmp_path: Path) -> None:
    rate = 100.0  # setpoints per second, 3 sent ahead of the drives' clock
    frames, _ = hil.coning_frames(40, rate)
    args = (
        "--watchdog-ms",
        str(WATCHDOG_MS),
        "--cycle-rate",
        "1000",
        "--peer-timeout-periods",
        str(PEER_PERIODS),
    )
    with hil.session(tmp_path, timing="realtime", drive_args=args) as s:
        start = time.monotonic()
        for k, frame in enumerate(frames):
            # Setpoint k is due once the drives' clock (started by setpoint 0) nears its time.
            due = start + max(0.0, (k - 3) / rate)
            s.collect(max(0.0, due - time.monotonic()))
            s.send(frame, k)
        assert s.faults() == {1: [], 2: [], 3: []}, "a fault while the stream still ran"
        s.collect(5.0, lambda: all(n.faults for n in s.record.nodes.values()))
        beats = s.ping()
    for node, faults in s.faults().items():
        assert [f.fault for f in faults] == [FaultCode.WATCHDOG], node
        # It waited at least the watchdog past the newest setpoint (3 periods ahead of it).
        assert faults[0].detail >= WATCHDOG_MS * 1000, node
        assert faults[0].seq == len(frames) - 1, node
        assert beats[node].state == DriveState.FAULT
        assert beats[node].fault == FaultCode.WATCHDOG


def test_watchdog_trips_on_a_hole_in_the_lockstep_stream(hil: Hil, tmp_path: Path) -> None:
    frames, _ = hil.coning_frames(10, 1000.0)
    hole_us = 20_000  # four times the drives' default 5 ms watchdog
    with hil.session(tmp_path) as s:
        for k in range(9):
            assert len(s.step(frames[k], k)) == 3
        late = hil.protocol.setpoint_frame(9, 8_000 + hole_us, _coning_sample(hil, 0.028))
        s.send(late, 9)
        s.collect(5.0, lambda: all(n.faults for n in s.record.nodes.values()))
        beats = s.ping()
    for node, faults in s.faults().items():
        assert [f.fault for f in faults] == [FaultCode.WATCHDOG], node
        assert faults[0].detail == hole_us, node  # the too-long step, us
        assert faults[0].seq == 8, node  # the newest accepted setpoint
        assert beats[node].state == DriveState.FAULT
        assert beats[node].counters["setpoints"] == 9


def _coning_sample(hil: Hil, t: float) -> Setpoint:
    with hil.ref.trajectory("coning") as traj:
        return traj.sample(t)
