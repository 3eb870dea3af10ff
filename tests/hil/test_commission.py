"""`pm3r-hil commission --attach` over vcan, short: the whole sequence on three drive processes
this test starts and keeps, which are never restarted. The FF on/off ratio on the mismatched
plant (host/params/mismatch.json) with the drives on the nominal machine, identification from a
closed-loop run of its excitation, the identified machine pushed to those very drives, the ratio
again. Each run has a plant of its own (five in all), which the drives follow.

Expected values: the set IDs are zlib.crc32 of the files' sets (params_bus.set_id), read from
the drives' Heartbeats (a PING's answer) by this test, before and after, on the same processes;
the goal is the issue's (FF off / FF on at least 50 on every axis after identification, whole
run from rest, 1 kHz setpoints, the drives' 10 kHz cycle). Short lengths (0.3 s measuring runs,
a 2 s excitation of 3 harmonics) keep the suite's time; `make bench` runs the full lengths.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can
from conftest import PARAMS, Hil
from test_closed_loop import CYCLE_RATE
from test_params import Drives, _stop

from pm3r_hil.can.protocol import NODES, Command
from pm3r_hil.check.goals import CLOSED_LOOP
from pm3r_hil.params.service import machine_set, set_id

PLANT = PARAMS.with_name("mismatch.json")
GOAL = 1.0 / CLOSED_LOOP.ratio_identified  # 50: FF off / FF on, every axis
RUNS = 5  # before off and on, the excitation, after off and on: a plant each


def _closed_loop_drives(hil: Hil, folder: Path) -> dict[int, subprocess.Popen[bytes]]:
    """Three closed-loop lockstep drives on the nominal machine, as commission would start."""
    procs = {}
    for n in NODES:
        argv = [str(hil.drive), "--channel", hil.channel, "--node", str(n), "--variant", "f32"]
        argv += ["--lockstep", "--params", str(PARAMS), "--param-store", str(folder / f"{n}.bin")]
        argv += ["--closed-loop", "--plant-channel", "vcan1", "--cycle-rate", f"{CYCLE_RATE:g}"]
        argv += ["--plant-timeout-ms", "20000"]
        with (folder / f"drive-{n}.log").open("ab") as log:
            procs[n] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log)
    return procs


def _ids(hil: Hil, procs: dict[int, subprocess.Popen[bytes]]) -> dict[int, int]:
    """Each drive's Heartbeat param_id (a PING's answer), once all three answer."""
    with can.Bus(interface="socketcan", channel=hil.channel, fd=True) as bus:
        d = Drives(hil, bus, procs)
        deadline = time.monotonic() + 10.0
        while True:
            try:
                return {n: d.command(n, Command.PING).param_id for n in NODES}
            except AssertionError:
                if time.monotonic() > deadline:
                    raise


def test_commission_pushes_to_the_drives_it_measures(hil: Hil, tmp_path: Path) -> None:
    procs = _closed_loop_drives(hil, tmp_path)
    out = tmp_path / "commission"
    try:
        before = _ids(hil, procs)
        cmd = [sys.executable, "-m", "pm3r_hil", "commission", "--attach"]
        cmd += ["--params", str(PARAMS), "--plant-params", str(PLANT), "--out", str(out)]
        cmd += ["--duration", "0.3", "--ident-duration", "2", "--harmonics", "3"]
        cmd += ["--evaluations", "300", "--cycle-rate", f"{CYCLE_RATE:g}", "--variant", "f32"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)
        after = _ids(hil, procs)
        # The same processes all along: each Popen is the one process started above, and
        # none has ended (a restarted drive would be a new process, this one's poll() set).
        assert all(p.poll() is None for p in procs.values())
    finally:
        _stop(procs)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    identified = Path(doc["identified"])
    nominal_id, identified_id = set_id(machine_set(PARAMS)), set_id(machine_set(identified))
    # Heartbeat param_id changed on those very drives, to the identified set's ID.
    assert before == dict.fromkeys(NODES, nominal_id)
    assert after == dict.fromkeys(NODES, identified_id) != before
    assert doc["push"]["set_id"] == identified_id
    # The runs before were measured on the nominal set, those after on the pushed one.
    assert doc["before"]["set_ids"] == {str(n): nominal_id for n in NODES}
    assert doc["after"]["set_ids"] == {str(n): identified_id for n in NODES}
    assert doc["drives"]["started"] == "attached"
    b, a = doc["before"]["ff_ratio"], doc["after"]["ff_ratio"]
    assert all(r < GOAL / 2 for r in b), b
    assert all(r >= GOAL for r in a), a
    assert doc["before"]["checks_passed"] is True and doc["after"]["checks_passed"] is True
    # Each run's plant was a new one: every drive followed RUNS - 1 plants started again.
    for n in NODES:
        log = (tmp_path / f"drive-{n}.log").read_text(encoding="utf-8")
        assert f"{RUNS - 1} plant restarts" in log, log[-1500:]
