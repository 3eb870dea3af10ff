"""pm3r-ident over vcan: an excitation through the drives and pm3r-plant, fitted from the drives'
Servo_N frames only (OUT/servo.csv: theta_meas and tau_mean), on a plant whose masses, inertias
and friction are up to 20 % off the drives' machine (host/params/ident_true.json).

The tool's own default path end to end, in one go: `pm3r-ident --params default.json --out
identified.json --plant-params ident_true.json --report report.json` (excitation design,
`pm3r-hil run --closed-loop --lockstep` on this bus, fit), with a short excitation to keep the
suite's time: 2 s (3 harmonics of 0.5 Hz) at the suite's control cycle, the drives' 10 kHz
(test_closed_loop.CYCLE_RATE). The goals are the issue's, judged on
the machine file pm3r-ident writes (the fit constrained to physical
values): it predicts the plant's motor torques on coning and random_sines (not the excitation)
to within 0.5 % of their peak, RMS, and at least 5x closer than the drives' nominal machine; and
with it loaded into the drives the following error on coning is within 1.5x of that with the
plant's true machine. The plant's torques are the true machine's (the closed-loop suite's
plant_dynamics row checks the plant against the reference to 1e-6 of the peak torque). The
following error is measured by tests/bench/closed_loop_sim (the same drive application and
plant core as the bus run, without the bus: two more runs over vcan would double the test's
time), at the same 10 kHz cycle.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from conftest import PARAMS, TOP, Hil
from test_closed_loop import CYCLE_RATE

from pm3r_hil.ident import identify

TRUE = TOP / "host" / "params" / "ident_true.json"
PERIOD_S = 2.0  # s, the excitation's period
HARMONICS = 3
EVALUATIONS = 600  # excitation design budget (about 0.3 s on the host)
GOAL = 0.005  # RMS prediction error over peak torque
CLOSER = 5.0  # the nominal machine's error over the identified one's, at least
FE_GOAL = 1.5  # following error with the identified machine over that with the true one
FE_DURATION_S = 1.0  # s of coning per following-error run (RMS from 0.1 s)


def _cl_sim() -> Path:
    env = os.environ.get("PM3R_CL_SIM")
    return Path(env) if env else TOP / "build" / "tests" / "bench" / "closed_loop_sim"


def _following_error(drives: Path) -> list[float]:
    """RMS following error (rad at each motor, from 0.1 s) on coning, drives on `drives`."""
    done = subprocess.run(
        [
            str(_cl_sim()),
            "--params",
            str(drives),
            "--plant-params",
            str(TRUE),
            "--trajectory",
            "coning",
            "--duration",
            f"{FE_DURATION_S:g}",
            "--cycle-rate",
            f"{CYCLE_RATE:g}",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    rms = json.loads(done.stdout)["following_error_settled_rad"]["rms"]
    return [float(v) for v in rms]


def test_identification_on_a_mismatched_plant(
    hil: Hil, tmp_path_factory: pytest.TempPathFactory
) -> None:
    out = tmp_path_factory.mktemp("ident")
    machine, report_path = out / "identified.json", out / "report.json"
    started = time.monotonic()
    status = identify.main(
        [
            "--params",
            str(PARAMS),
            "--out",
            str(machine),
            "--plant-params",
            str(TRUE),
            "--report",
            str(report_path),
            "--work",
            str(out / "work"),
            "--duration",
            f"{PERIOD_S:g}",
            "--harmonics",
            str(HARMONICS),
            "--evaluations",
            str(EVALUATIONS),
            "--cycle-rate",
            f"{CYCLE_RATE:g}",
        ]
    )
    wall = time.monotonic() - started
    # Written, and physical: the fit constrained to physical values carries the data.
    assert status == 0 and machine.is_file(), (
        report_path.read_text(encoding="utf-8") if report_path.is_file() else "no report"
    )
    report = json.loads(report_path.read_text(encoding="utf-8"))
    assert report["physical"] is True
    assert report["torque_signal"] == "Servo_N tau_mean"  # the drives' data, not the plant's
    truth, nominal = hil.ref.load_params(TRUE), hil.ref.load_params(PARAMS)
    identified = hil.ref.load_params(machine)
    errors = {}
    for name in ("coning", "random_sines"):
        states = identify.trajectory_states(hil.ref, name)[::4]
        errors[name] = (
            identify.prediction_error(hil.ref, truth, identified, states),
            identify.prediction_error(hil.ref, truth, nominal, states),
        )
    fe_id = _following_error(machine)
    fe_true = _following_error(TRUE)
    fe_ratio = [a / b for a, b in zip(fe_id, fe_true, strict=True)]
    unconstrained = report["prediction_vs_plant"]
    print(
        f"pm3r-ident over vcan: {wall:.1f} s, condition number {report['condition_number']:.4g}, "
        f"{report['samples']} samples; "
        + "; ".join(
            f"{n} prediction {100 * e[0]:.3f} % of peak (unconstrained "
            f"{100 * unconstrained[n]['unconstrained']:.3f} %, nominal {100 * e[1]:.2f} %)"
            for n, e in errors.items()
        )
        + "; following error identified / true "
        + ", ".join(f"{r:.3f}" for r in fe_ratio)
    )
    for name, (e_file, e_nom) in errors.items():
        assert e_file < GOAL, (name, e_file, e_nom)
        assert e_nom > CLOSER * e_file, (name, e_file, e_nom)
    assert max(fe_ratio) < FE_GOAL, (fe_id, fe_true)
