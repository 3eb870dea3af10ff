"""Real time end to end: `pm3r-hil run --realtime --rate 1000`'s own steps (plan, the lead and
watchdog from the rate, SET_MODE, the stream by canplayer on its schedule recorded by candump,
check) through the three real drives, every check of the table passing, natively and in the
guest alike; and the same with the loop closed through pm3r-plant in real time. In the guest
(User-mode Linux, one CPU for everything) the bridge gives the drives a 1 kHz control cycle and
allows the host 20 ms of lateness (pm3r_hil.realtime; the figures that chose them are in
docs/protocol.md); natively 10 kHz and 3 ms.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import PARAMS, TOP, Hil, Run

from pm3r_hil.bus import PLANT_CHANNEL, in_vm
from pm3r_hil.protocol import Variant
from pm3r_hil.realtime import default_timing, in_uml_guest
from pm3r_hil.runner import ClosedLoop

RATE_HZ = 1000.0
DURATION_S = 2.0


def test_realtime_1khz_passes(hil: Hil, tmp_path: Path) -> None:
    cfg = hil.config("coning", Variant.F32, RATE_HZ, DURATION_S, timing="realtime")
    run = hil.run(cfg, tmp_path)
    rt = run.record.realtime
    assert rt is not None
    assert rt == default_timing(RATE_HZ, vm=in_vm() or in_uml_guest())
    assert run.verdict.passed, f"{rt.describe()}\n{run.table}"
    # Every setpoint streamed, each answered once by every drive, at its time.
    assert run.record.sent == run.plan.count == round(DURATION_S * RATE_HZ) + 1
    for node in run.record.nodes.values():
        assert sorted(node.status) == list(range(run.plan.count)), node.node
    # The schedule, from the record's kernel time stamps: no setpoint left later than the
    # lead allows (a period short of it), and the recorder lost nothing.
    late = run.record.departure_late_s
    assert len(late) == run.plan.count
    assert max(late) < (rt.lead_us - rt.period_us) / 1e6, max(late)
    assert run.record.record_drops == 0


# The real-time closed loop: pm3r-plant in real time on its bus (vcan1), the drives' loops on
# its encoders at the cycle the bridge gives real time where it runs (1 kHz in the guest, 10 kHz
# natively), 1 kHz setpoints. The goal is the lockstep suite's (tests/hil/test_closed_loop.py):
# RMS following error with the feedforward at most 1/20 of without, on every axis, from
# CL_SETTLE_S on (the loops start from rest, the plant at the trajectory's speed).
CL_DURATION_S = 1.0
CL_SETTLE_S = 0.1
CL_GOAL = 1.0 / 20.0


def _closed_realtime(hil: Hil, out: Path, ff: str) -> Run:
    plant = Path(os.environ.get("PM3R_PLANT") or TOP / "build" / "host" / "pm3r-plant")
    if not os.access(plant, os.X_OK):
        pytest.fail(f"{plant}: no plant program (make plant; make test-hil sets PM3R_PLANT)")
    rt = default_timing(RATE_HZ, vm=in_vm() or in_uml_guest())
    cl = ClosedLoop(
        plant=plant,
        plant_params=PARAMS,
        ff="on" if ff == "on" else "off",
        channel=PLANT_CHANNEL,
        cycle_us=rt.cycle_us,
        log=out / "plant.csv",
        settle_s=CL_SETTLE_S,
    )
    cfg = replace(
        hil.config("coning", Variant.F32, RATE_HZ, CL_DURATION_S, timing="realtime"),
        closed_loop=cl,
    )
    return hil.run(cfg, out)


def _rms(run: Run) -> list[float]:
    assert run.closed is not None and run.closed.result is not None, run.table
    settled = run.closed.result.since(CL_SETTLE_S)
    return [settled.following[n].rms for n in (1, 2, 3)]


def test_realtime_closed_loop_meets_the_ratio(hil: Hil, tmp_path: Path) -> None:
    off = _closed_realtime(hil, tmp_path / "off", "off")
    on = _closed_realtime(hil, tmp_path / "on", "on")
    for run in (off, on):
        rt = run.record.realtime
        assert rt is not None
        assert run.verdict.passed, f"{rt.describe()}\n{run.table}"
        assert run.record.sent == run.plan.count == round(CL_DURATION_S * RATE_HZ) + 1
        assert run.record.record_drops == 0
    ratios = [b / a for a, b in zip(_rms(off), _rms(on), strict=True)]
    print(f"real-time closed loop at 1 kHz setpoints: RMS on/off {ratios}, off {_rms(off)} rad")
    assert all(r <= CL_GOAL for r in ratios), f"on/off {ratios}\n{off.table}\n{on.table}"
    # The feedforward is what moved: without it the error is large enough to matter.
    assert min(_rms(off)) > 10.0 * max(_rms(on))
