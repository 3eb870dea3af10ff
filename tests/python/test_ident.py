"""pm3r-ident's fit path (pm3r_hil.ident.identify) on logs made from the reference, without the
loop.

A synthetic servo log (tests/conftest.py's write_servo_log) is what ideal drives would log on a
machine: each motor's encoder angle (the reference's theta, quantised to the default 2^20 counts
a turn) and the mean torque over each setpoint period (the true machine's Y p at the period's
middle). Expected values come from
the reference (the true machine's torques) and from invariants (a zero-phase filter does not
shift a sine; a constant passes unchanged), never from the code under test.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from programs import TOP, module, needs_ref_cli, run, run_ok, tool

from pm3r_hil.ident import identify, physfit
from pm3r_hil.model.params_layout import ParamsStruct
from pm3r_hil.model.reference import Reference, ReferenceModelError, Trajectory

NOMINAL = TOP / "host" / "params" / "default.json"
TRUE = TOP / "host" / "params" / "ident_true.json"
RATE = 1000.0  # Hz, setpoints (write_servo_log's)
# tests/conftest.py's write_servo_log: (reference, true machine, trajectory, folder, n=None).
ServoLogWriter = Callable[..., None]


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference()


@pytest.fixture(scope="module")
def excitation_log(
    ref: Reference, tmp_path_factory: pytest.TempPathFactory, write_servo_log: ServoLogWriter
) -> Path:
    nominal, truth = ref.load_params(NOMINAL), ref.load_params(TRUE)
    traj, _ = ref.excitation(nominal, period=5.0, evaluations=600)
    folder = tmp_path_factory.mktemp("excitation")
    with traj:
        write_servo_log(ref, truth, traj, folder)
    return folder


def test_filtfilt_is_zero_phase_and_keeps_constants() -> None:
    t = np.arange(0.0, 2.0, 1.0 / RATE)
    x = np.column_stack([np.sin(2.0 * math.pi * 2.0 * t), np.full_like(t, 3.5)])
    y = identify.filtfilt(x, 50.0, RATE)
    # 2 Hz through a 50 Hz corner twice: magnitude 1 - O((2/50)^4), no lag at all.
    assert np.max(np.abs(y[:, 0] - x[:, 0])) < 1e-4
    assert np.max(np.abs(y[:, 1] - 3.5)) < 1e-12
    # ... while 200 Hz is cut by (50/200)^4 or more.
    hf = np.sin(2.0 * math.pi * 200.0 * t)[:, None]
    assert np.max(np.abs(identify.filtfilt(hf, 50.0, RATE)[200:-200])) < (50.0 / 200.0) ** 4


def test_fit_predicts_another_trajectory(
    ref: Reference, excitation_log: Path, tmp_path: Path
) -> None:
    out = tmp_path / "identified.json"
    result = identify.fit_log(ref, NOMINAL, excitation_log, out)
    assert result.machine is not None and out.is_file()
    identified, truth = ref.load_params(out), ref.load_params(TRUE)
    nominal = ref.load_params(NOMINAL)
    for name in ("coning", "random_sines"):
        states = identify.trajectory_states(ref, name)[::4]
        e_id = identify.prediction_error(ref, truth, identified, states)
        e_nom = identify.prediction_error(ref, truth, nominal, states)
        assert e_id < 0.005, (name, e_id)
        assert e_nom > 5.0 * e_id, (name, e_nom, e_id)
    report = result.report
    base = report["base_parameters"]
    assert isinstance(base, list) and base
    for b in base:
        assert {"name", "estimate", "std_dev", "nominal"} <= set(b)
    assert float(str(report["condition_number"])) < float(str(report["condition_max"]))


def test_too_short_log_is_refused(
    ref: Reference, tmp_path: Path, write_servo_log: ServoLogWriter
) -> None:
    truth = ref.load_params(TRUE)
    with ref.trajectory("coning") as traj:
        write_servo_log(ref, truth, traj, tmp_path, n=150)
    out = tmp_path / "identified.json"
    with pytest.raises(identify.IdentError, match="too short"):
        identify.fit_log(ref, NOMINAL, tmp_path, out)
    assert not out.exists()


def test_poor_excitation_is_refused(
    ref: Reference, tmp_path: Path, write_servo_log: ServoLogWriter
) -> None:
    # A yaw sweep moves all three motors alike: the strut and platform tilt terms are not
    # excited, so the condition number is far above the bound.
    truth = ref.load_params(TRUE)
    with ref.trajectory("yaw_sweep") as traj:
        write_servo_log(ref, truth, traj, tmp_path)
    out = tmp_path / "identified.json"
    with pytest.raises(identify.IdentError, match="refused"):
        identify.fit_log(ref, NOMINAL, tmp_path, out)
    assert not out.exists()


@needs_ref_cli
def test_a_run_that_cannot_be_made_says_why(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # pm3r-ident runs pm3r-hil run --quiet: its error still reaches the refusal.
    monkeypatch.setenv("PM3R_PLANT", str(tmp_path / "no-plant"))
    with pytest.raises(
        identify.IdentError, match=r"\(exit 3\): .*no-plant: no plant program there"
    ):
        identify.run_excitation(
            NOMINAL,
            NOMINAL,
            tmp_path / "work",
            duration=0.5,
            harmonics=3,
            sim=None,
            evaluations=10,
            cycle_rate=2000.0,
        )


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
    fit = module("pm3r_hil.ident.identify", "fit", "--params", NOMINAL, "--log", log)
    done = run([*fit, "--out", out, "--report", report])
    assert done.returncode == identify.EXIT_REFUSED, done.stderr
    assert not out.exists()
    assert "NOT PHYSICAL" in done.stdout
    assert '"physical": false' in report.read_text(encoding="utf-8")


def test_ident_true_machine_is_current() -> None:
    # host/params/ident_true.json is what tools/gen_mismatch.py --spread 0.2,0.2 makes of
    # default.json (no hand edits), so the 20 % the docs state is the file's.
    run_ok(tool("gen_mismatch.py", "--spread", "0.2,0.2", "--check", TRUE))


ASYMMETRIC = TOP / "host" / "params" / "asymmetric.json"


@pytest.mark.parametrize("machine", [NOMINAL, ASYMMETRIC])
def test_physical_coordinates(ref: Reference, machine: Path, tmp_path: Path) -> None:
    # The coordinates of a machine give back its p (the reference's id_vector), their Jacobian
    # by hand is the central difference's, and any coordinates give a machine the reference
    # takes as physical (its own checks when it writes and reloads the file).
    nominal = ref.load_params(machine)
    layout = physfit.layout_of(nominal)
    th0 = physfit.theta_of(nominal, layout)
    p0 = ref.id_vector(nominal)
    assert np.max(np.abs(physfit.p_of(th0, layout) - p0) / np.maximum(np.abs(p0), 1e-3)) < 1e-12
    rng = np.random.default_rng(7)
    for _ in range(3):
        th = th0 + rng.normal(0.0, 1.0, th0.shape)
        jac = physfit.dp_dtheta(th, layout)
        for j in range(len(th)):
            d = np.zeros_like(th)
            d[j] = 1e-6
            fd = (physfit.p_of(th + d, layout) - physfit.p_of(th - d, layout)) / 2e-6
            assert np.allclose(jac[:, j], fd, rtol=1e-6, atol=1e-9 * np.max(np.abs(jac))), j
        m = physfit.machine_of(nominal, th, layout)
        assert np.allclose(ref.id_vector(m), physfit.p_of(th, layout), rtol=1e-12, atol=0.0)
        ref.id_write_machine(machine, m, tmp_path / "m.json")  # checks it loads
        assert np.allclose(ref.id_vector(ref.load_params(tmp_path / "m.json")), ref.id_vector(m))


def _rows(ref: Reference, truth: ParamsStruct, traj: Trajectory, rate: float) -> identify.Samples:
    """Noise-free fit rows: the trajectory's states and the true machine's torques (Y p)."""
    p = ref.id_vector(truth)
    t = np.arange(0.0, traj.duration, 1.0 / rate)
    rows = []
    for tk in t:
        sp = traj.sample(float(tk))
        tau = ref.id_regressor(truth, sp.phi, sp.dphi, sp.ddphi) @ p
        rows.append([*sp.phi, *sp.dphi, *sp.ddphi, *tau])
    return identify.Samples(t, np.array(rows, dtype=np.float64))


def test_constrained_fit_where_the_mapping_is_not_physical(ref: Reference) -> None:
    # A true machine whose third strut carries its mass far out (centre at 0.8 l) and whose
    # first carries it near C_1 (0.2 l): the base parameter chain1.strut_first_moment -
    # chain3.strut_first_moment is then below -chain3's nominal first moment, so the mapping
    # that keeps chain 3 nominal puts chain 1's centre before the strut (refused). The
    # constrained fit finds a physical machine with the same torques.
    nominal = ref.load_params(NOMINAL)
    truth = ref.load_params(NOMINAL)
    truth.chain[0].strut_com = 0.2 * truth.chain[0].strut_length
    truth.chain[2].strut_com = 0.8 * truth.chain[2].strut_length
    truth.chain[2].strut_mass *= 1.2
    traj, _ = ref.excitation(nominal, period=5.0, evaluations=300)
    with traj:
        samples = _rows(ref, truth, traj, 100.0)
    fit = ref.id_fit(nominal, samples.rows)
    with pytest.raises(ReferenceModelError, match="not physical"):
        ref.id_physical(nominal, fit)
    result = identify.identify(ref, NOMINAL, samples)
    assert result.machine is not None, result.report.get("not_physical")
    states = identify.trajectory_states(ref, "coning")[::4]
    # Noise-free: the physical machine carries the base parameters to round-off of the LM's
    # stop (1e-2 of the floor's variance), far below the 0.5 % goal.
    assert identify.prediction_error(ref, truth, result.machine, states) < 1e-5
    assert 0.0 < result.machine.chain[0].strut_com < result.machine.chain[0].strut_length


@pytest.mark.parametrize("machine", [NOMINAL, ASYMMETRIC])
def test_fit_on_both_machines_with_noise(ref: Reference, machine: Path, tmp_path: Path) -> None:
    # The drives' machine (nominal) and a plant 20 % off it (tools/gen_mismatch.py); torque
    # noise of 0.5 mN*m (1 % of the excitation's torque RMS) on every sample. The machine
    # written predicts coning and random_sines within the goals.
    true_path = tmp_path / "true.json"
    run_ok(tool("gen_mismatch.py", "--spread", "0.2,0.2", "--base", machine, "--out", true_path))
    nominal, truth = ref.load_params(machine), ref.load_params(true_path)
    traj, _ = ref.excitation(nominal, period=5.0, evaluations=300)
    with traj:
        samples = _rows(ref, truth, traj, 150.0)
    noisy = samples.rows.copy()
    noisy[:, 9:12] += np.random.default_rng(3).normal(0.0, 5e-4, (len(noisy), 3))
    result = identify.identify(ref, machine, identify.Samples(samples.t, noisy))
    assert result.machine is not None, result.report.get("not_physical")
    for name in ("coning", "random_sines"):
        states = identify.trajectory_states(ref, name)[::4]
        e_id = identify.prediction_error(ref, truth, result.machine, states)
        e_nom = identify.prediction_error(ref, truth, nominal, states)
        print(f"{machine.name} {name}: {100 * e_id:.3f} % (nominal {100 * e_nom:.2f} %)")
        assert e_id < 0.005, (name, e_id)
        assert e_nom > 5.0 * e_id, (name, e_nom, e_id)
