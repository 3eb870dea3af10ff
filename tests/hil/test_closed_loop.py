"""Closed loop over vcan: the drives' servo loops on pm3r-plant's encoders (its own bus, vcan1).

Short runs (0.3 s of coning from rest at 1 kHz setpoints) to keep the suite's time, at the
drives' own 10 kHz control cycle in lockstep (CYCLE_RATE), in the guest as on native vcan: four
plant-bus frames a cycle, which the User-mode Linux guest carries in about a millisecond
(docs/testbed.md). The goals are the issue's: RMS following error with the feedforward at
most 1/20 of without on every axis, with a mismatched plant (tools/gen_mismatch.py: masses and
inertias up to 10 % off, friction 30 %) at most 1/4; measured over the whole run, which starts
from rest at home (coning faded in over FROM_REST_S: docs/closed_loop.md).

Faults: a jammed chain and a frozen encoder each make the drive of that axis fault
(FOLLOWING_ERROR) within FAULT_WITHIN_S of the fault's time; the stream then goes on for HOLD_S
so that the drive's hold (its position loop on the measured angle, feedforward off) runs on the
plant, whose log shows it: the faulted motor's torque stays far from the peak (no pushing on
against the jam, no chasing of a frozen count), a jammed motor stays at rest. The other two
drives follow on (each drive knows its own axis only), so with a frozen encoder the faulted
chain is carried along by the mechanism: its loop, blind, neither stops nor fights it.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import PARAMS, TOP, Hil, Run

from pm3r_hil.can.protocol import DriveState, FaultCode, Variant
from pm3r_hil.check.closed_loop import read_plant_log
from pm3r_hil.check.goals import CLOSED_LOOP
from pm3r_hil.run.records import ClosedLoop, from_rest
from pm3r_hil.testbed.guest import PLANT_CHANNEL

MISMATCH = TOP / "host" / "params" / "mismatch.json"
ASYMMETRIC = TOP / "host" / "params" / "asymmetric.json"
CYCLE_RATE = 10000.0  # Hz: the drives' default control cycle (see above)
SIM_AGREEMENT = 0.01  # relative: the bus run against tests/bench/closed_loop_sim (issue 17)
RATE = 1000.0  # setpoints per second
DURATION_S = 0.3
GOAL = CLOSED_LOOP.ratio  # pm3r_hil/data/goals.toml
GOAL_MISMATCH = CLOSED_LOOP.ratio_mismatch
FAULT_AT_S = 0.15  # s of plant time
FAULT_WITHIN_S = 0.05  # the drive must fault this soon after (stated in docs/closed_loop.md)
HOLD_S = 0.1


def _plant_program() -> Path:
    env = os.environ.get("PM3R_PLANT")
    return Path(env) if env else TOP / "build" / "host" / "pm3r-plant"


# A run's settings, the optional ones by name only.
def closed_run(  # noqa: PLR0913
    hil: Hil,
    out: Path,
    ff: str,
    variant: Variant = Variant.F32,
    *,
    plant_params: Path = PARAMS,
    plant_args: tuple[str, ...] = (),
    hold_s: float = 0.0,
    trajectory: str = from_rest("coning"),
    params: Path = PARAMS,
) -> Run:
    plant = _plant_program()
    if not os.access(plant, os.X_OK):
        pytest.fail(f"{plant}: no plant program (make plant; make test-hil sets PM3R_PLANT)")
    cl = ClosedLoop(
        plant=plant,
        plant_params=plant_params,
        ff="on" if ff == "on" else "off",
        channel=PLANT_CHANNEL,
        cycle_us=round(1e6 / CYCLE_RATE),
        log=out / "plant.csv",
        plant_args=plant_args,
        hold_s=hold_s,
    )
    base_cfg = hil.config(trajectory, variant, RATE, DURATION_S)
    cfg = replace(base_cfg, params=params, closed_loop=cl)
    return hil.run(cfg, out)


def rms(run: Run) -> list[float]:
    """RMS following error per axis over the whole run (from rest)."""
    assert run.closed is not None and run.closed.result is not None, run.table
    return [run.closed.result.following[n].rms for n in (1, 2, 3)]


def _ratios(off: Run, on: Run) -> list[float]:
    return [b / a for a, b in zip(rms(off), rms(on), strict=True)]


_cache: dict[tuple[str, str], Run] = {}


def coning(hil: Hil, base: Path, variant: Variant, ff: str) -> Run:
    """The clean closed-loop coning run of a variant and FF setting, once per session."""
    key = (variant.name, ff)
    if key not in _cache:
        _cache[key] = closed_run(hil, base / f"{variant.name}-{ff}", ff, variant)
    return _cache[key]


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("closed")


@pytest.mark.parametrize("variant", [Variant.F32, Variant.Q31])
def test_closed_loop_coning_meets_the_ratio(hil: Hil, base: Path, variant: Variant) -> None:
    off, on = coning(hil, base, variant, "off"), coning(hil, base, variant, "on")
    # Every check of the run passes in closed loop too: the core's values at the commanded
    # state, one Servo_N per status, the plant clean, its log against the model.
    assert off.verdict.passed, off.table
    assert on.verdict.passed, on.table
    ratios = _ratios(off, on)
    assert all(r <= GOAL for r in ratios), f"on/off {ratios}\n{off.table}\n{on.table}"
    # The feedforward is what moved: without it the error is large enough to matter.
    assert min(rms(off)) > 10.0 * max(rms(on))


def _cl_sim() -> Path:
    env = os.environ.get("PM3R_CL_SIM")
    return Path(env) if env else TOP / "build" / "tests" / "bench" / "closed_loop_sim"


@pytest.mark.parametrize("ff", ["off", "on"])
def test_the_bus_run_and_closed_loop_sim_agree(hil: Hil, base: Path, ff: str) -> None:
    # make bench's cross-check, short: tests/bench/closed_loop_sim runs the same drive library
    # and plant core without the bus, so its RMS following error over the whole run must agree
    # with the bus run's to SIM_AGREEMENT on every axis (in lockstep they are the same loop).
    bus = rms(coning(hil, base, Variant.F32, ff))
    done = subprocess.run(
        [
            str(_cl_sim()),
            *("--params", str(PARAMS), "--trajectory", from_rest("coning"), "--ff", ff),
            *("--rate", f"{RATE:g}", "--duration", f"{DURATION_S:g}"),
            *("--cycle-rate", f"{CYCLE_RATE:g}"),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    sim = [float(v) for v in json.loads(done.stdout)["following_error_rad"]["rms"]]
    deviation = [abs(b - s) / s for b, s in zip(bus, sim, strict=True)]
    assert max(deviation) <= SIM_AGREEMENT, f"bus {bus}, closed_loop_sim {sim}"


def test_the_plant_log_obeys_the_inverse_dynamics(hil: Hil, base: Path) -> None:
    run = coning(hil, base, Variant.F32, "on")
    rows = [r for r in run.verdict.rows if r.check == "plant_dynamics"]
    assert len(rows) == 1 and rows[0].passed, run.table
    assert rows[0].worst is not None and rows[0].tolerance is not None
    # Every cycle of the run was checked: one log row per control cycle.
    log = read_plant_log(run.plan.config.closed_loop.log)  # type: ignore[union-attr, arg-type]
    cycles = DURATION_S * CYCLE_RATE
    assert log.rows >= cycles, log.rows
    assert f"{log.rows} rows" in rows[0].detail


def test_a_mismatched_plant_meets_its_ratio(hil: Hil, tmp_path: Path) -> None:
    off = closed_run(hil, tmp_path / "off", "off", plant_params=MISMATCH)
    on = closed_run(hil, tmp_path / "on", "on", plant_params=MISMATCH)
    assert off.verdict.passed, off.table
    assert on.verdict.passed, on.table
    ratios = _ratios(off, on)
    assert all(r <= GOAL_MISMATCH for r in ratios), f"on/off {ratios}\n{on.table}"
    # The mismatch is real: the error with FF is larger than with the exact plant.
    exact = rms(coning(hil, tmp_path.parent, Variant.F32, "on"))
    assert sum(rms(on)) > sum(exact), (rms(on), exact)


def _fault_of(run: Run, node: int) -> tuple[FaultCode, float]:
    faults = [f for f in run.record.nodes[node].faults if f.fault != FaultCode.NONE]
    assert faults, f"drive {node} did not fault\n{run.table}"
    return faults[0].fault, faults[0].time_us / 1e6


@pytest.mark.parametrize("fault", ["jam", "frozen-encoder"])
def test_a_fault_of_one_axis_faults_its_drive_and_the_hold_runs_on_the_plant(
    hil: Hil, tmp_path: Path, fault: str
) -> None:
    node = 2
    run = closed_run(
        hil, tmp_path, "on", plant_args=("--fault", f"{fault}:{node}@{FAULT_AT_S}"), hold_s=HOLD_S
    )
    code, t_fault = _fault_of(run, node)
    assert code == FaultCode.FOLLOWING_ERROR, run.table
    assert FAULT_AT_S <= t_fault <= FAULT_AT_S + FAULT_WITHIN_S, (t_fault, run.table)
    # The stream went on for the hold, and the plant ran it.
    assert run.record.hold_sent >= HOLD_S * RATE - 1, run.record.hold_sent
    assert run.closed is not None and run.closed.hold is not None, run.table
    hold = run.closed.hold
    assert hold.t_end >= t_fault + 0.9 * HOLD_S, hold
    log = read_plant_log(run.plan.config.closed_loop.log)  # type: ignore[union-attr, arg-type]
    cycle_s = 1.0 / CYCLE_RATE
    after = log.t >= t_fault + 2.0 * cycle_s
    axis = node - 1
    peak = hil.params.chain[axis].torque_peak
    # The hold: the faulted drive keeps the angle it measured at the fault with its position
    # loop, feedforward off. It does not push on against the jam, nor chase a count that no
    # longer moves: after the fault's own cycle its torque stays far from the peak.
    assert np.max(np.abs(log.tau[after, axis])) < 0.25 * peak, hold
    rec = run.record.nodes[node]
    held = [
        s
        for k, s in rec.servo.items()
        if k in rec.status and rec.status[k].state == DriveState.FAULT
    ]
    if fault == "jam":
        # The slider is held: motor 2 stays where it was, at rest (to the plant's round-off).
        assert hold.drift[axis] < 1e-9 and hold.omega_end[axis] < 1e-9, hold
    else:
        # The drive sees the frozen count: every angle it reports from the fault on is one.
        assert len({s.theta_meas for s in held}) == 1, [s.theta_meas for s in held][:5]
    # The drive says so: its Servo_N frames after the fault carry the hold flag, FF off.
    assert held and all(s.hold and not s.ff_torque for s in held), run.table


def faded_sines_file(path: Path, duration_s: float, rate_hz: float = RATE) -> Path:
    """A trajectory file of three sines per axis times the septic fade-in s(t / 0.1 s) =
    35 x^4 - 84 x^5 + 70 x^6 - 20 x^7 (from rest: phi and its first three derivatives 0 at
    t = 0), its derivatives by the product rule, one row per setpoint."""
    amp = ((0.02, 0.015, 0.01), (0.018, 0.012, 0.01), (0.04, 0.03, 0.02))  # rad
    freq = ((0.7, 1.3, 2.1), (0.9, 1.7, 2.5), (0.5, 1.1, 1.9))  # Hz
    phase = ((0.3, 1.1, 2.0), (0.7, 2.3, 0.4), (1.5, 0.2, 2.9))  # rad
    fade = 0.1  # s
    head = ["t"] + [f"{d}phi_{a}" for d in ("", "d", "dd", "ddd") for a in "xyz"]
    lines = [",".join(head)]
    for k in range(round(duration_s * rate_hz) + 1):
        t = k / rate_hz
        x = min(t / fade, 1.0)
        s = (
            x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3),
            x**3 * (140 - 420 * x + 420 * x**2 - 140 * x**3) / fade,
            x**2 * (420 - 1680 * x + 2100 * x**2 - 840 * x**3) / fade**2,
            x * (840 - 5040 * x + 8400 * x**2 - 4200 * x**3) / fade**3,
        )
        cols: list[list[float]] = [[], [], [], []]
        for axis in range(3):
            g = [0.0, 0.0, 0.0, 0.0]
            for a, f, p in zip(amp[axis], freq[axis], phase[axis], strict=True):
                w = 2.0 * math.pi * f
                sn, cs = math.sin(w * t + p), math.cos(w * t + p)
                g = [g[0] + a * sn, g[1] + a * w * cs, g[2] - a * w**2 * sn, g[3] - a * w**3 * cs]
            cols[0].append(s[0] * g[0])
            cols[1].append(s[1] * g[0] + s[0] * g[1])
            cols[2].append(s[2] * g[0] + 2 * s[1] * g[1] + s[0] * g[2])
            cols[3].append(s[3] * g[0] + 3 * s[2] * g[1] + 3 * s[1] * g[2] + s[0] * g[3])
        lines.append(",".join([f"{t:.6f}"] + [f"{v:.17g}" for c in cols for v in c]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("variant", "params"),
    [(Variant.F32, PARAMS), (Variant.Q31, ASYMMETRIC)],
    ids=["f32-default", "q31-asymmetric"],
)
def test_a_trajectory_file_passes_every_check_to_its_last_setpoint(
    hil: Hil, tmp_path: Path, variant: Variant, params: Path
) -> None:
    # The stream's end: the last status is the drive's extrapolation half a cycle past the
    # last knot (docs/servo.md), which the checker expects; a file's reference holds its last
    # row there, so before the checker knew the rule, q, qd, qdd and tau failed at that status.
    traj = faded_sines_file(tmp_path / "faded.csv", DURATION_S)
    run = closed_run(
        hil, tmp_path / "run", "off", variant, trajectory=str(traj), params=params,
        plant_params=params,
    )  # fmt: skip
    assert run.verdict.passed, run.table
    last = (len(run.plan.time_us) - 1) * 1e-3 + 0.5 / CYCLE_RATE
    q_rows = [r for r in run.verdict.rows if r.check == "q"]
    assert len(q_rows) == 3
    # The last status is among those judged: its time is in every series.
    for node in (1, 2, 3):
        assert run.verdict.series[(node, "q")].t[-1] == pytest.approx(last, abs=1e-9)


@pytest.mark.parametrize("variant", [Variant.F32, Variant.Q31])
def test_arming_on_a_moving_plant_is_bumpless(hil: Hil, tmp_path: Path, variant: Variant) -> None:
    # Coning as it is: the plant starts at its first sample and speed (the motors at up to
    # 145 rad/s), the drives arm on it with their speed estimate and integral seeded
    # (docs/servo.md). The whole run's RMS following error is within 2x of that from 0.1 s on
    # (before the seeding it was 85x on the bench's 10 kHz runs).
    run = closed_run(hil, tmp_path, "on", variant, trajectory="coning")
    assert run.verdict.passed, run.table
    assert run.closed is not None and run.closed.result is not None
    settled = [run.closed.result.since(0.1).following[n].rms for n in (1, 2, 3)]
    whole = rms(run)
    assert all(w <= 2.0 * s for w, s in zip(whole, settled, strict=True)), (whole, settled)
