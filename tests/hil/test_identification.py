"""pm3r-ident over vcan: an excitation through the drives and pm3r-plant, fitted from the drives'
Servo_N frames only (OUT/servo.csv: theta_meas and tau_mean), on a plant whose masses, inertias
and friction are up to 20 % off the drives' machine (host/params/ident_true.json).

Short to keep the suite's time: a 2 s excitation (3 harmonics of 0.5 Hz) at the suite's 2 kHz
control cycle (the VM's TCG carries about 1,700 frames a second; docs/closed_loop.md). The goal
is the issue's: the identified machine predicts the plant's motor torques on coning (not the
excitation) to within 0.5 % of their peak, RMS, and at least 5x closer than the drives' nominal
machine. The identified model is the fitted base parameters; at this short excitation and the
2 kHz cycle the machine file's mapping is reported not physical (a strut's centre off the strut)
and no file is written, which the test checks instead. The plant's torques are the true
machine's (the closed-loop suite's plant_dynamics row checks the plant against the reference
to 1e-6 of the peak torque).
"""

from __future__ import annotations

import time
from dataclasses import replace

import pytest
from conftest import PARAMS, TOP, Hil
from test_closed_loop import CYCLE_RATE, RATE, _plant_program

from pm3r_hil import ident
from pm3r_hil.bus import PLANT_CHANNEL
from pm3r_hil.exchange import write_servo_csv
from pm3r_hil.protocol import Variant
from pm3r_hil.runner import ClosedLoop

TRUE = TOP / "host" / "params" / "ident_true.json"
PERIOD_S = 2.0  # s, the excitation's period
HARMONICS = 3
GOAL = 0.005  # RMS prediction error over peak torque


def test_identification_on_a_mismatched_plant(
    hil: Hil, tmp_path_factory: pytest.TempPathFactory
) -> None:
    out = tmp_path_factory.mktemp("ident")
    nominal = hil.ref.load_params(PARAMS)
    traj, _ = hil.ref.excitation(nominal, period=PERIOD_S, harmonics=HARMONICS, evaluations=600)
    csv = out / "excitation.csv"
    with traj:
        rows = [
            "t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,"
            "dddphi_x,dddphi_y,dddphi_z"
        ]
        n = int(PERIOD_S * RATE)
        for k in range(n + 1):
            sp = traj.sample(PERIOD_S * k / n)
            vals = [PERIOD_S * k / n, *sp.phi, *sp.dphi, *sp.ddphi, *sp.dddphi]
            rows.append(",".join(f"{v:.17g}" for v in vals))
    csv.write_text("\n".join(rows) + "\n", encoding="utf-8")
    cl = ClosedLoop(
        plant=_plant_program(),
        plant_params=TRUE,
        ff="on",
        channel=PLANT_CHANNEL,
        cycle_us=round(1e6 / CYCLE_RATE),
        log=out / "plant.csv",
    )
    cfg = replace(hil.config(str(csv), Variant.F32, RATE, PERIOD_S), closed_loop=cl)
    started = time.monotonic()
    run = hil.run(cfg, out)
    assert write_servo_csv(out / "servo.csv", run.record), run.table
    result = ident.fit_log(hil.ref, PARAMS, out, out / "identified.json")
    wall = time.monotonic() - started
    truth = hil.ref.load_params(TRUE)
    states = ident.trajectory_states(hil.ref, "coning")[::4]
    # The identified model: the fitted base parameters (all the torque depends on).
    e_id = ident.base_prediction_error(hil.ref, truth, nominal, result.fit, states)
    e_nom = ident.prediction_error(hil.ref, truth, nominal, states)
    print(
        f"identification over vcan: {wall:.1f} s, coning prediction {100 * e_id:.3f} % of "
        f"peak (nominal {100 * e_nom:.2f} %), machine file "
        f"{'written' if result.machine is not None else 'not written'}: "
        f"{result.report.get('not_physical', 'physical')}"
    )
    assert e_id < GOAL, (e_id, e_nom)
    assert e_nom > 5.0 * e_id, (e_id, e_nom)
    if result.machine is not None:
        # The file carries them: it predicts as well.
        identified = hil.ref.load_params(out / "identified.json")
        assert ident.prediction_error(hil.ref, truth, identified, states) < GOAL
    else:
        # Not physical: said so with the reason, and no file.
        assert not (out / "identified.json").exists()
        assert result.report["physical"] is False and result.report["not_physical"]
