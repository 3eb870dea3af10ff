"""pm3r-plant over a real SocketCAN bus, with this test standing in for the three drives.

Lockstep: the plant answers a query with cycle 0's encoders without advancing, advances exactly
when the three torques of its cycle are in, and its log agrees with the frames it sent (each
row's motor angles quantise to the counts of that cycle's PlantEncoder) and with the torques
sent (after its limit). Refused frames are counted by reason; a drive missing from a cycle ends
the run with exit 3, naming it; SIGTERM ends it with the log complete and the summary printed;
real time advances on its own clock with nobody sending, counting the missing torques; a
frozen encoder's count stops changing at its time.

The plant bus is PM3R_PLANT_CHANNEL (default vcan1), created here where it does not exist and
this runs as root (inside `pm3r-hil vm`). PM3R_PLANT_CLI overrides build/host/pm3r-plant.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import can
import cantools
import pytest

from pm3r_hil.testbed.guest import provision_native

TOP = Path(__file__).resolve().parents[2]
PLANT = Path(os.environ.get("PM3R_PLANT_CLI", str(TOP / "build" / "host" / "pm3r-plant")))
PARAMS = TOP / "host" / "params" / "default.json"
DBC = TOP / "firmware" / "protocol" / "pm3r_plant.dbc"
CHANNEL = os.environ.get("PM3R_PLANT_CHANNEL", "vcan1")
CPR = 1 << 20
ENCODER = 0x210


@pytest.fixture(scope="module")
def bus() -> Iterator[can.BusABC]:
    verdict = provision_native(CHANNEL)
    assert verdict.usable, f"no plant bus: {verdict.reason}"
    with can.Bus(interface="socketcan", channel=CHANNEL, fd=True) as b:
        yield b


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    d = cantools.database.load_file(str(DBC))
    assert isinstance(d, cantools.database.can.Database)
    return d


@dataclass
class Plant:
    proc: subprocess.Popen[str]
    log: Path

    def finish(self, timeout: float = 30.0) -> tuple[int, dict[str, object], str]:
        out, err = self.proc.communicate(timeout=timeout)
        lines = [line for line in out.splitlines() if line.startswith("{")]
        assert len(lines) == 1, (out, err)
        summary: dict[str, object] = json.loads(lines[0])
        return self.proc.returncode, summary, err

    def rows(self) -> list[dict[str, float]]:
        with self.log.open() as f:
            return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def start(tmp_path: Path, *args: str) -> Plant:
    log = tmp_path / "plant.csv"
    proc = subprocess.Popen(
        [str(PLANT), "--params", str(PARAMS), "--channel", CHANNEL, "--log", str(log), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return Plant(proc, log)


def started(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path, *args: str
) -> tuple[Plant, dict[str, int]]:
    """A lockstep plant at 1 kHz (and args) started on a drained bus, and its first encoder
    frame."""
    drain(bus)
    plant = start(tmp_path, "--cycle-us", "1000", *args)
    return plant, encoder(bus, db)


def drain(bus: can.BusABC) -> None:
    while bus.recv(timeout=0.0) is not None:
        pass


def encoder(
    bus: can.BusABC, db: cantools.database.can.Database, timeout: float = 5.0
) -> dict[str, int]:
    """The next PlantEncoder on the bus, decoded."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        if m is not None and m.arbitration_id == ENCODER:
            assert m.is_fd and len(m.data) == 20
            values = db.decode_message(ENCODER, bytes(m.data), decode_choices=False)
            assert isinstance(values, dict)
            return {k: int(v) for k, v in values.items() if isinstance(v, int | float)}
    raise AssertionError("no PlantEncoder from the plant")


def send(bus: can.BusABC, db: cantools.database.can.Database, name: str, **values: float) -> None:
    msg = db.get_message_by_name(name)
    # Not strict: a test sends values outside the DBC's ranges on purpose.
    data = msg.encode({s.name: values.get(s.name, 0) for s in msg.signals}, strict=False)
    bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_fd=True, is_extended_id=False))


@dataclass(frozen=True)
class Who:
    """Which drives send their torque, and which of them say hold or not active."""

    nodes: tuple[int, ...] = (1, 2, 3)
    hold: tuple[int, ...] = ()
    inactive: tuple[int, ...] = ()


def torques(
    bus: can.BusABC,
    db: cantools.database.can.Database,
    cycle: int,
    tau: list[float],
    who: Who = Who(),
) -> None:
    nodes, hold, inactive = who.nodes, who.hold, who.inactive
    for n in nodes:
        send(
            bus,
            db,
            f"PlantTorque_{n}",
            cycle=cycle,
            tau=tau[n - 1],
            active=int(n not in inactive),
            hold=int(n in hold),
        )


def test_lockstep_advances_on_three_torques_and_logs_what_it_sent(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    plant, first = started(bus, db, tmp_path, "--duration", "0.03", "--torque-limit", "0.5")
    assert first["cycle"] == 0 and first["time_us"] == 0
    send(bus, db, "PlantQuery", node=2)
    again = encoder(bus, db)
    assert again == first  # answered without advancing
    frames = [first]
    sent = []
    for k in range(30):
        # Two of three in: nothing moves (no frame within 50 ms).
        tau = [0.02 * math.sin(k), 2.0 if k % 2 else -0.1, -0.03]
        off = (1,) if k == 5 else ()
        torques(bus, db, k, tau, Who(nodes=(1, 3), inactive=off))
        assert bus.recv(timeout=0.05) is None
        torques(bus, db, k, tau, Who(nodes=(2,)))
        sent.append(tau)
        frames.append(encoder(bus, db))
        assert frames[-1]["cycle"] == k + 1
        assert frames[-1]["time_us"] == 1000 * (k + 1)
    code, summary, err = plant.finish()
    assert code == 0, err
    assert summary["cycles"] == 30
    assert summary["stop"] == "duration"
    assert summary["queries"] == 1
    assert summary["limited"] == {"1": 0, "2": 15, "3": 0}  # 2.0 N*m clamped to 0.5
    rows = plant.rows()
    assert len(rows) == 30
    for k, row in enumerate(rows):
        assert row["t"] == pytest.approx(k * 1e-3, abs=1e-12)
        for i in (1, 2, 3):
            # The row's angles are those of cycle k's encoder frame, quantised to nearest.
            assert round(row[f"theta_{i}"] * CPR / (2 * math.pi)) == frames[k][f"count_{i}"]
            want = 0.0 if (k, i) == (5, 1) else max(-0.5, min(0.5, sent[k][i - 1]))
            assert row[f"tau_{i}"] == pytest.approx(want, abs=2**-24)


def test_refused_frames_are_counted_by_reason(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    plant, _ = started(bus, db, tmp_path, "--duration", "0.002")
    good = db.get_message_by_name("PlantTorque_1")
    data = good.encode({"cycle": 0, "tau": 0.0, "active": 1, "hold": 0})
    bus.send(
        can.Message(arbitration_id=0x201, data=data[:8], is_fd=True, is_extended_id=False)
    )  # length
    bus.send(can.Message(arbitration_id=0x205, data=data, is_fd=True, is_extended_id=False))  # id
    bus.send(can.Message(arbitration_id=0x201, data=data, is_fd=True, is_extended_id=True))  # id
    send(bus, db, "PlantQuery", node=0)  # value
    torques(bus, db, 5, [0, 0, 0], Who(nodes=(1,)))  # cycle (not the plant's)
    torques(bus, db, 0, [0, 0, 0], Who(nodes=(1,)))
    torques(bus, db, 0, [0, 0, 0], Who(nodes=(1,)))  # duplicate
    torques(bus, db, 0, [0, 0, 0], Who(nodes=(2, 3)))
    assert encoder(bus, db)["cycle"] == 1
    torques(bus, db, 0, [0, 0, 0], Who(nodes=(1,)))  # cycle: stale now
    torques(bus, db, 1, [0, 0, 0])
    code, summary, err = plant.finish()
    assert code == 0, err
    assert summary["cycles"] == 2
    assert summary["refused"] == {"id": 2, "length": 1, "value": 1, "cycle": 2, "duplicate": 1}


def test_missing_drive_is_named_and_exit_3(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    plant, _ = started(bus, db, tmp_path, "--lockstep-timeout", "0.5")
    torques(bus, db, 0, [0, 0, 0])
    encoder(bus, db)
    began = time.monotonic()
    torques(bus, db, 1, [0, 0, 0], Who(nodes=(1, 3)))
    code, summary, err = plant.finish(timeout=10)
    assert code == 3
    assert time.monotonic() - began < 3.0
    assert "lockstep cycle 1" in err and "no torque from node 2 within 0.5 s" in err
    assert summary["missing"] == {"1": 0, "2": 1, "3": 0}
    assert summary["cycles"] == 1
    assert len(plant.rows()) == 1


def test_sigterm_flushes_the_log_and_prints_the_summary(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    drain(bus)
    plant = start(tmp_path, "--cycle-us", "100")
    encoder(bus, db)
    for k in range(25):
        torques(bus, db, k, [0.0, 0.0, 0.0], Who(hold=(3,) if k >= 15 else ()))
        assert encoder(bus, db)["cycle"] == k + 1
    plant.proc.send_signal(signal.SIGTERM)
    code, summary, err = plant.finish()
    assert code == 0, err
    assert summary["stop"] == "signal"
    assert summary["cycles"] == 25
    assert summary["hold"] == {"1": 0, "2": 0, "3": 10}
    assert len(plant.rows()) == 25


def test_realtime_runs_on_its_clock_and_counts_the_missing(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    drain(bus)
    began = time.monotonic()
    plant = start(tmp_path, "--realtime", "--cycle-us", "2000", "--duration", "0.2")
    code, summary, err = plant.finish()
    took = time.monotonic() - began
    assert code == 0, err
    assert summary["cycles"] == 100
    assert summary["missing"] == {"1": 100, "2": 100, "3": 100}
    assert took > 0.2  # it kept the clock (plus start-up)
    seen = 0
    while (m := bus.recv(timeout=0.0)) is not None:
        seen += m.arbitration_id == ENCODER
    assert seen == 101  # cycle 0 and one per period


def test_realtime_brake_holds_until_every_torque_is_active(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    # --brake, moving at the start (dphi0): with no torque, then with drive 3's inactive, the
    # machine stays where it started, its time at 0, yet every period's encoder frame has a
    # new cycle number; once all three torques are active it runs (the counts move).
    drain(bus)
    plant = start(tmp_path, "--realtime", "--brake", "--cycle-us", "2000", "--dphi0", "0.3,0,0")
    held = [encoder(bus, db) for _ in range(10)]
    assert all(b["cycle"] > a["cycle"] for a, b in pairwise(held))
    assert {(f["count_1"], f["count_2"], f["count_3"], f["time_us"]) for f in held} == {
        (held[0]["count_1"], held[0]["count_2"], held[0]["count_3"], 0)
    }
    for _ in range(5):
        torques(bus, db, encoder(bus, db)["cycle"], [0.0, 0.0, 0.0], Who(inactive=(3,)))
    still = encoder(bus, db)
    assert (still["count_1"], still["time_us"]) == (held[0]["count_1"], 0)
    moving = []
    for _ in range(10):
        torques(bus, db, encoder(bus, db)["cycle"], [0.0, 0.0, 0.0])
        moving.append(encoder(bus, db))
    assert moving[-1]["time_us"] > 0
    assert moving[-1]["count_1"] != held[0]["count_1"]
    plant.proc.terminate()
    code, summary, err = plant.finish()
    assert code == 0, err
    braked = summary["braked"]
    assert isinstance(braked, int) and braked >= 15
    assert summary["cycles"] == summary["log_rows"]


def test_frozen_encoder_stops_its_count(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    drain(bus)
    plant = start(
        tmp_path,
        "--cycle-us",
        "1000",
        "--duration",
        "0.02",
        "--dphi0",
        "0.3,-0.2,0.4",
        "--fault",
        "frozen-encoder:3@0.01",
    )
    frames = [encoder(bus, db)]
    for k in range(20):
        torques(bus, db, k, [0.0, 0.0, 0.0])
        frames.append(encoder(bus, db))
    code, summary, err = plant.finish()
    assert code == 0, err
    assert summary["frozen"] == [0, 0, 1]
    assert frames[5]["count_3"] != frames[9]["count_3"]
    assert {f["count_3"] for f in frames[10:]} == {frames[10]["count_3"]}
    assert frames[20]["count_1"] != frames[10]["count_1"]
    rows = plant.rows()
    assert round(rows[10]["theta_3"] * CPR / (2 * math.pi)) == frames[10]["count_3"]
    assert round(rows[19]["theta_3"] * CPR / (2 * math.pi)) != frames[19]["count_3"]


def test_the_log_stops_at_its_bound_and_says_so(
    bus: can.BusABC, db: cantools.database.can.Database, tmp_path: Path
) -> None:
    # Real time needs no drive: 3000 cycles of 50 us, a row each of 22 values at %.17g (about
    # 400 bytes): well past 1 MB, so the log must stop there, whole rows only, and say so, while
    # the run goes on to its duration.
    drain(bus)
    plant = start(
        tmp_path, "--realtime", "--cycle-us", "50", "--duration", "0.15", "--log-max-mb", "1"
    )
    code, summary, err = plant.finish(timeout=120.0)
    assert code == 0, err
    assert summary["cycles"] == 3000
    assert summary["log_full"] is True
    size = plant.log.stat().st_size
    longest = 22 * 25  # 22 values of at most 24 characters and a separator each
    assert 1_000_000 - longest < size <= 1_000_000
    rows = plant.rows()
    assert len(rows) == summary["log_rows"] and 0 < len(rows) < 3000
    assert all(len(r) == 22 for r in rows)  # csv.DictReader: every row complete
    assert "reached --log-max-mb 1 MB" in err and "the run goes on" in err
    drain(bus)
