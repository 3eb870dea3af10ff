"""pm3r-ident's fit path (pm3r_hil.ident) on logs made from the reference, without the loop.

A synthetic servo log is what ideal drives would log on a machine: each motor's encoder angle
(the reference's theta, quantised to the default 2^20 counts a turn) and the mean torque over
each setpoint period (the true machine's Y p at the period's middle). Expected values come from
the reference (the true machine's torques) and from invariants (a zero-phase filter does not
shift a sine; a constant passes unchanged), never from the code under test.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pm3r_hil import ident
from pm3r_hil.exchange import SERVO_CSV_HEADER
from pm3r_hil.params_layout import ParamsStruct
from pm3r_hil.reference import Reference, Trajectory

TOP = Path(__file__).resolve().parents[2]
NOMINAL = TOP / "host" / "params" / "default.json"
TRUE = TOP / "host" / "params" / "ident_true.json"
CPR = 2**20  # counts per motor turn (the plant's default)
RATE = 1000.0  # Hz, setpoints


def _write_log(
    ref: Reference, truth: ParamsStruct, traj: Trajectory, path: Path, n: int | None = None
) -> None:
    p = ref.id_vector(truth)
    count = int(traj.duration * RATE) if n is None else n
    lines = [SERVO_CSV_HEADER]
    for k in range(count + 1):
        t = k / RATE
        theta = ref.evaluate(truth, traj.sample(t)).theta
        theta = np.round(theta * CPR / (2.0 * math.pi)) * 2.0 * math.pi / CPR
        mid = traj.sample(max(t - 0.5 / RATE, 0.0))
        tau = ref.id_regressor(truth, mid.phi, mid.dphi, mid.ddphi) @ p
        cells = [f"{t:.6f}", *(f"{v:.10g}" for v in theta), *(f"{v:.10g}" for v in tau)]
        cells += [f"{v:.10g}" for v in tau]
        lines.append(",".join(cells))
    path.mkdir(parents=True, exist_ok=True)
    (path / "servo.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference()


@pytest.fixture(scope="module")
def excitation_log(ref: Reference, tmp_path_factory: pytest.TempPathFactory) -> Path:
    nominal, truth = ref.load_params(NOMINAL), ref.load_params(TRUE)
    traj, _ = ref.excitation(nominal, period=5.0, evaluations=600)
    folder = tmp_path_factory.mktemp("excitation")
    with traj:
        _write_log(ref, truth, traj, folder)
    return folder


def test_filtfilt_is_zero_phase_and_keeps_constants() -> None:
    t = np.arange(0.0, 2.0, 1.0 / RATE)
    x = np.column_stack([np.sin(2.0 * math.pi * 2.0 * t), np.full_like(t, 3.5)])
    y = ident.filtfilt(x, 50.0, RATE)
    # 2 Hz through a 50 Hz corner twice: magnitude 1 - O((2/50)^4), no lag at all.
    assert np.max(np.abs(y[:, 0] - x[:, 0])) < 1e-4
    assert np.max(np.abs(y[:, 1] - 3.5)) < 1e-12
    # ... while 200 Hz is cut by (50/200)^4 or more.
    hf = np.sin(2.0 * math.pi * 200.0 * t)[:, None]
    assert np.max(np.abs(ident.filtfilt(hf, 50.0, RATE)[200:-200])) < (50.0 / 200.0) ** 4


def test_fit_predicts_another_trajectory(
    ref: Reference, excitation_log: Path, tmp_path: Path
) -> None:
    out = tmp_path / "identified.json"
    result = ident.fit_log(ref, NOMINAL, excitation_log, out)
    assert result.machine is not None and out.is_file()
    identified, truth = ref.load_params(out), ref.load_params(TRUE)
    nominal = ref.load_params(NOMINAL)
    for name in ("coning", "random_sines"):
        states = ident.trajectory_states(ref, name)[::4]
        e_id = ident.prediction_error(ref, truth, identified, states)
        e_nom = ident.prediction_error(ref, truth, nominal, states)
        assert e_id < 0.005, (name, e_id)
        assert e_nom > 5.0 * e_id, (name, e_nom, e_id)
    report = result.report
    base = report["base_parameters"]
    assert isinstance(base, list) and base
    for b in base:
        assert {"name", "estimate", "std_dev", "nominal"} <= set(b)
    assert float(str(report["condition_number"])) < float(str(report["condition_max"]))


def test_too_short_log_is_refused(ref: Reference, tmp_path: Path) -> None:
    truth = ref.load_params(TRUE)
    with ref.trajectory("coning") as traj:
        _write_log(ref, truth, traj, tmp_path, n=150)
    out = tmp_path / "identified.json"
    with pytest.raises(ident.IdentError, match="too short"):
        ident.fit_log(ref, NOMINAL, tmp_path, out)
    assert not out.exists()


def test_poor_excitation_is_refused(ref: Reference, tmp_path: Path) -> None:
    # A yaw sweep moves all three motors alike: the strut and platform tilt terms are not
    # excited, so the condition number is far above the bound.
    truth = ref.load_params(TRUE)
    with ref.trajectory("yaw_sweep") as traj:
        _write_log(ref, truth, traj, tmp_path)
    out = tmp_path / "identified.json"
    with pytest.raises(ident.IdentError, match="refused"):
        ident.fit_log(ref, NOMINAL, tmp_path, out)
    assert not out.exists()


def test_cli_not_physical_writes_no_machine(excitation_log: Path, tmp_path: Path) -> None:
    # The same log with every torque negated: the masses and inertias it implies are negative.
    lines = (excitation_log / "servo.csv").read_text(encoding="utf-8").splitlines()
    flipped = [lines[0]]
    for line in lines[1:]:
        c = line.split(",")
        flipped.append(",".join(c[:4] + [f"{-float(v):.10g}" for v in c[4:]]))
    log = tmp_path / "run"
    log.mkdir()
    (log / "servo.csv").write_text("\n".join(flipped) + "\n", encoding="utf-8")
    out, report = tmp_path / "identified.json", tmp_path / "report.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pm3r_hil.ident",
            "fit",
            "--params",
            str(NOMINAL),
            "--log",
            str(log),
            "--out",
            str(out),
            "--report",
            str(report),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == ident.EXIT_REFUSED, done.stderr
    assert not out.exists()
    assert "NOT PHYSICAL" in done.stdout
    assert '"physical": false' in report.read_text(encoding="utf-8")


def test_ident_true_machine_is_current() -> None:
    # host/params/ident_true.json is what tools/gen_mismatch.py --spread 0.2,0.2 makes of
    # default.json (no hand edits), so the 20 % the docs state is the file's.
    done = subprocess.run(
        [
            sys.executable,
            str(TOP / "tools" / "gen_mismatch.py"),
            "--spread",
            "0.2,0.2",
            "--check",
            str(TRUE),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
