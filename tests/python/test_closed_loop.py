"""The closed-loop figures (pm3r_hil.check.closed_loop), its checker rows, plots and the comparison
table, on synthetic data: no CAN, no drive, no plant.

Expected values are hand-derived (rotation angles of elementary rotations, RMS of a sine over
whole periods, the friction law of the machine file) or come from the reference model (the
plant-log check's torques)."""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np
import pytest
from status_records import status_record

from pm3r_hil.can.protocol import DriveState, Protocol, Servo
from pm3r_hil.check.checker import _plant_row, _servo_row, plant_dynamics_row
from pm3r_hil.check.closed_loop import (
    PLANT_DYNAMICS_REL,
    PLANT_LOG_HEADER,
    ClosedLoopResult,
    ErrorSeries,
    PlantLog,
    PlantLogError,
    check_plant_dynamics,
    closed_loop_result,
    hold_after,
    jam_time,
    model_torques,
    orientation_error,
    plant_log_from_array,
    platform_error,
    ratios,
    read_plant_log,
    rotations,
)
from pm3r_hil.check.plots import GainPoint, write_following_error_plot, write_gain_sweep_plot
from pm3r_hil.cli.compare import format_comparison
from pm3r_hil.cli.run import Prepared, analyse_closed_loop, closed_loop_config
from pm3r_hil.model.params_layout import ParamsStruct
from pm3r_hil.model.reference import Expected, Reference, Setpoint, default_library_path
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run import records
from pm3r_hil.run.records import (
    ClosedLoop,
    NodeRecord,
    Plan,
    PlantRecord,
    RunConfig,
    RunRecord,
)

LIB = default_library_path()
needs_reference = pytest.mark.skipif(
    not LIB.is_file(), reason=f"{LIB} not built and PM3R_REF_LIB not set (run via make)"
)

CYCLE_US = 100
RATE = 1000.0
# Following error of axis n: A_n sin(2 pi t / T), over whole periods.
AMPLITUDE = (1e-3, 2e-4, 5e-5)  # rad
PERIOD = 0.1  # s


# --- Orientation ------------------------------------------------------------------------------


def test_rotation_of_a_yaw_is_rz() -> None:
    r = rotations(np.array([[0.0, 0.0, math.pi / 2.0]]))[0]
    # Rz(90 deg) turns x into y and y into -x.
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)


def test_rotation_order_is_z_then_y_then_x() -> None:
    # R = Rz(z) Ry(y) Rx(x): Rx(90) then Ry(90) takes z -> -y -> -y (Ry keeps y).
    r = rotations(np.array([[math.pi / 2.0, math.pi / 2.0, 0.0]]))[0]
    np.testing.assert_allclose(r @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("delta", [1e-9, 1e-6, 0.3, -0.7])
def test_orientation_error_of_one_elementary_rotation_is_its_angle(axis: int, delta: float) -> None:
    phi = np.zeros((1, 3))
    moved = phi.copy()
    moved[0, axis] = delta
    # Small angles too: the atan2 form keeps 1e-9 rad to full relative accuracy.
    assert orientation_error(phi, moved)[0] == pytest.approx(abs(delta), rel=1e-9)


def test_orientation_error_of_two_rotations_by_hand() -> None:
    a, b = 0.2, -0.1
    # R_cmd = I, R_true = Ry(b) Rx(a): trace = cos b + cos a + cos a cos b.
    trace = math.cos(b) + math.cos(a) + math.cos(a) * math.cos(b)
    want = math.acos((trace - 1.0) / 2.0)
    got = orientation_error(np.zeros((1, 3)), np.array([[a, b, 0.0]]))[0]
    assert got == pytest.approx(want, rel=1e-12)


def test_orientation_error_is_zero_for_equal_and_symmetric() -> None:
    rng = np.random.default_rng(8)
    p, q = rng.uniform(-0.5, 0.5, (50, 3)), rng.uniform(-0.5, 0.5, (50, 3))
    np.testing.assert_allclose(orientation_error(p, p), 0.0, atol=1e-15)
    np.testing.assert_allclose(orientation_error(p, q), orientation_error(q, p), rtol=1e-12)
    # A rotation angle lies in [0, pi].
    assert np.all(orientation_error(p, q) >= 0.0)
    assert np.all(orientation_error(p, q) <= math.pi)


# --- The plant's log ------------------------------------------------------------------------


def _log_array(rows: int, cycle_s: float = CYCLE_US / 1e6) -> FloatArray:
    data = np.zeros((rows, len(PLANT_LOG_HEADER)))
    data[:, 0] = np.arange(rows) * cycle_s
    return data


def _write_log(path: Path, data: FloatArray, header: list[str] | None = None) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header or PLANT_LOG_HEADER)
        for row in data:
            w.writerow([repr(float(v)) for v in row])
    return path


def test_plant_log_header_is_the_contracts() -> None:
    assert ",".join(PLANT_LOG_HEADER) == (
        "t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,theta_1,theta_2,"
        "theta_3,omega_1,omega_2,omega_3,tau_1,tau_2,tau_3,tau_friction_1,tau_friction_2,"
        "tau_friction_3"
    )


def test_plant_log_round_trip(tmp_path: Path) -> None:
    data = _log_array(5)
    data[:, 1:] = np.arange(5 * 21).reshape(5, 21) * 0.125
    log = read_plant_log(_write_log(tmp_path / "p.csv", data))
    assert log.rows == 5
    np.testing.assert_array_equal(log.phi, data[:, 1:4])
    np.testing.assert_array_equal(log.ddphi, data[:, 7:10])
    np.testing.assert_array_equal(log.omega, data[:, 13:16])
    np.testing.assert_array_equal(log.tau_friction, data[:, 19:22])


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        ("header", "header"),
        ("nan", "not finite"),
        ("short", "numbers"),
        ("time", "increasing"),
    ],
)
def test_bad_plant_logs_are_refused_by_name(tmp_path: Path, mutate: str, message: str) -> None:
    data = _log_array(4)
    header = None
    path = tmp_path / "p.csv"
    if mutate == "header":
        header = [*PLANT_LOG_HEADER[:-1], "tau_fric_3"]
    elif mutate == "nan":
        data[2, 5] = math.nan
    elif mutate == "time":
        data[3, 0] = data[1, 0]
    _write_log(path, data, header)
    if mutate == "short":
        with path.open("a", encoding="utf-8") as f:
            f.write("1,2,3\n")
    with pytest.raises(PlantLogError, match=message):
        read_plant_log(path)


def test_missing_plant_log_is_a_plant_log_error(tmp_path: Path) -> None:
    with pytest.raises(PlantLogError, match=r"nope\.csv"):
        read_plant_log(tmp_path / "nope.csv")


# --- A synthetic closed-loop run ------------------------------------------------------------


def _closed(ff: str = "on", **kw: object) -> ClosedLoop:
    return ClosedLoop(
        plant=Path("/no/plant"),
        plant_params=Path("/no/params.json"),
        ff=ff,  # type: ignore[arg-type]
        cycle_us=CYCLE_US,
        **kw,  # type: ignore[arg-type]
    )


def _servo(node: int, k: int, t_us: int, err: float, ff: bool = True) -> Servo:
    return Servo(
        node=node, seq=k, time_us=t_us, ff_torque=ff, ff_friction=ff, torque_limited=False,
        hold=False, theta_meas=0.0, following_error=err, omega_meas=0.0, tau_motor=0.0,
        tau_ff=0.0, tau_mean=0.0,
    )  # fmt: skip


def _record(count: int, closed: ClosedLoop, fault_at: int | None = None) -> RunRecord:
    """count setpoints at RATE; each axis' following error a sine of AMPLITUDE[n-1]; statuses in
    FAULT from fault_at on."""
    us = tuple(round(k * 1e6 / RATE) for k in range(count))
    cfg = RunConfig(trajectory="coning", params=Path("/no/params.json"), closed_loop=closed)
    plan = Plan(config=cfg, time_us=us, frames=(), guard_index=None, guard_status=0)
    nodes = {}
    for node in (1, 2, 3):
        rec = NodeRecord(node)
        for k, t_us in enumerate(us):
            state = (
                DriveState.FAULT if fault_at is not None and k >= fault_at else DriveState.ENABLED
            )
            rec.status[k] = status_record(node, k, t_us, state=state)
            err = AMPLITUDE[node - 1] * math.sin(2.0 * math.pi * (t_us / 1e6) / PERIOD)
            rec.servo[k] = _servo(node, k, t_us, err, ff=closed.ff == "on")
        nodes[node] = rec
    return RunRecord(plan=plan, nodes=nodes, sent=count)


def test_following_error_rms_and_max_of_sines() -> None:
    # 1 s at 1 kHz, whole periods of 0.1 s: RMS of A sin is A / sqrt(2), max A (the sine's
    # peak falls on a sample: 25 ms is a whole number of ms). The last sample (t = 1 s)
    # repeats t = 0's zero, which moves the RMS by a factor sqrt(1000/1001).
    result = closed_loop_result(_record(1001, _closed()), np.zeros((1001, 3)), None)
    for node, series in result.following.items():
        a = AMPLITUDE[node - 1]
        assert series.rms == pytest.approx(a / math.sqrt(2.0) * math.sqrt(1000 / 1001), rel=1e-9)
        assert series.max == pytest.approx(a, rel=1e-12)
    doc = result.document()
    assert doc["ff"] == "on"
    assert set(doc) == {"ff", "following_error_rad", "platform_error_rad"}
    assert doc["platform_error_rad"] == {"rms": None, "max": None}


def test_following_error_leaves_out_setpoints_after_a_fault() -> None:
    # Faulted at 500: only setpoints 0..499 count (half a second, five whole periods).
    result = closed_loop_result(_record(1001, _closed(), fault_at=500), np.zeros((1001, 3)), None)
    for node, series in result.following.items():
        assert series.t.size == 500
        assert series.rms == pytest.approx(AMPLITUDE[node - 1] / math.sqrt(2.0), rel=1e-9)


def test_platform_error_uses_the_log_row_of_each_setpoint_time() -> None:
    # A log at 10 kHz for 0.1 s; the true yaw leads the commanded one by 1e-4 * row.
    rows = 1001
    data = _log_array(rows)
    data[:, 3] = 0.1 + 1e-4 * np.arange(rows)
    log = plant_log_from_array("synthetic", data)
    t = np.array([k / RATE for k in range(101)])
    phi_cmd = np.zeros((101, 3))
    phi_cmd[:, 2] = 0.1
    p = platform_error(log, t, phi_cmd, CYCLE_US / 1e6)
    # Setpoint k sits on row 10 k: the error there is 1e-3 k rad (pure yaw).
    np.testing.assert_allclose(p.value, 1e-3 * np.arange(101), rtol=1e-9, atol=1e-15)
    assert p.max == pytest.approx(0.1, rel=1e-9)


def test_platform_error_skips_times_the_log_does_not_reach() -> None:
    log = plant_log_from_array("synthetic", _log_array(11))  # 0 .. 1 ms
    t = np.array([0.0, 0.0005, 0.001, 0.002, 0.003])
    p = platform_error(log, t, np.zeros((5, 3)), CYCLE_US / 1e6)
    np.testing.assert_array_equal(p.t, [0.0, 0.0005, 0.001])


def test_ratios_per_axis() -> None:
    off = {"following_error_rad": {"rms": [1e-3, 2e-3, 4e-3], "max": [0, 0, 0]}}
    on = {"following_error_rad": {"rms": [1e-5, 1e-4, None], "max": [0, 0, 0]}}
    assert ratios(off, on) == [pytest.approx(0.01), pytest.approx(0.05), None]
    assert ratios({}, on) == [None, None, None]


# --- The plant's log against the reference --------------------------------------------------


def _friction(p: ParamsStruct, omega: FloatArray) -> FloatArray:
    """The machine file's law on the shaft: -(coulomb tanh(omega / omega_s) + viscous omega)."""
    out = np.empty_like(omega)
    for i in range(3):
        c = p.chain[i]
        out[:, i] = -(
            c.friction_coulomb * np.tanh(omega[:, i] / c.friction_omega_s)
            + c.friction_viscous * omega[:, i]
        )
    return out


def _consistent_log(ref: Reference, params: ParamsStruct, rows: int = 40) -> PlantLog:
    """A log whose rows obey the model: states along coning, tau = tau_model - tau_friction."""
    data = _log_array(rows)
    with ref.trajectory("coning") as traj:
        for k in range(rows):
            sp = traj.sample(0.013 * k)
            data[k, 1:4], data[k, 4:7], data[k, 7:10] = sp.phi, sp.dphi, sp.ddphi
    log = plant_log_from_array("synthetic", data)
    tau_model, ok = model_torques(ref, params, log.phi, log.dphi, log.ddphi)
    assert ok.all()
    ev = [ref.evaluate(params, _setpoint(log, k)) for k in range(rows)]
    omega = np.array([e.dtheta for e in ev])
    friction = _friction(params, omega)
    data[:, 13:16] = omega
    data[:, 19:22] = friction
    data[:, 16:19] = tau_model - friction
    return plant_log_from_array("synthetic", data)


def _setpoint(log: PlantLog, k: int) -> Setpoint:
    return Setpoint(log.phi[k], log.dphi[k], log.ddphi[k])


@needs_reference
def test_plant_dynamics_row_passes_a_consistent_log(ref: Reference, params: ParamsStruct) -> None:
    dc = check_plant_dynamics(ref, params, _consistent_log(ref, params))
    assert dc.residual.shape == (40, 3)
    assert dc.skipped == 0
    np.testing.assert_allclose(
        dc.limit, [PLANT_DYNAMICS_REL * params.chain[i].torque_peak for i in range(3)]
    )
    row = plant_dynamics_row(dc)
    assert row.passed, row
    assert row.worst is not None and row.worst < 1e-12


@needs_reference
@pytest.mark.parametrize(("scale", "passes"), [(0.5, True), (2.0, False)])
def test_plant_dynamics_row_fails_a_torque_off_by_more_than_its_tolerance(
    ref: Reference, params: ParamsStruct, scale: float, passes: bool
) -> None:
    log = _consistent_log(ref, params)
    data = np.column_stack(
        [log.t, log.phi, log.dphi, log.ddphi, log.theta, log.omega, log.tau, log.tau_friction]
    )
    # Motor 2 at row 17: its torque off by `scale` tolerances.
    data[17, 17] += scale * PLANT_DYNAMICS_REL * params.chain[1].torque_peak
    row = plant_dynamics_row(check_plant_dynamics(ref, params, plant_log_from_array("x", data)))
    assert row.passed is passes
    if not passes:
        assert row.drive == "2"
        assert row.at_t == pytest.approx(17 * CYCLE_US / 1e6)


@needs_reference
def test_plant_dynamics_leaves_out_rows_from_a_jam_on(ref: Reference, params: ParamsStruct) -> None:
    log = _consistent_log(ref, params)
    data = np.column_stack(
        [log.t, log.phi, log.dphi, log.ddphi, log.theta, log.omega, log.tau, log.tau_friction]
    )
    data[30:, 16] += 1.0  # after the jam: a constraint torque the model has no term for
    jammed = plant_log_from_array("x", data)
    assert not plant_dynamics_row(check_plant_dynamics(ref, params, jammed)).passed
    t_jam = jam_time(["--fault", f"jam:1@{30 * CYCLE_US / 1e6}"])
    dc = check_plant_dynamics(ref, params, jammed, t_jam)
    assert dc.residual.shape[0] == 30
    assert plant_dynamics_row(dc).passed


def test_plant_dynamics_row_without_a_log_fails() -> None:
    assert not plant_dynamics_row(None).passed


def test_jam_time_from_the_plant_options() -> None:
    assert jam_time(["--fault", "jam:2@0.25"]) == 0.25
    assert jam_time(["--fault=jam:3@1.5"]) == 1.5
    assert jam_time(["--fault", "frozen-encoder:1@0.2"]) is None
    assert jam_time([]) is None


# --- The hold after a fault -----------------------------------------------------------------


def test_hold_after_a_fault() -> None:
    rows = 200
    data = _log_array(rows)
    t = data[:, 0]
    t_fault = 100 * CYCLE_US / 1e6
    # Before the fault the motors turn at 10, 20, 30 rad/s; after it they creep by 1e-5 rad
    # over the rest of the log, with 1 mN*m of holding torque on motor 1 only.
    for i, w in enumerate((10.0, 20.0, 30.0)):
        data[:, 10 + i] = np.where(t < t_fault, w * t, w * t_fault + 1e-5 * (t - t_fault) / t[-1])
        data[:, 13 + i] = np.where(t < t_fault, w, 0.0)
    data[100:, 16] = 1e-3
    hold = hold_after(plant_log_from_array("x", data), t_fault)
    assert hold is not None
    assert hold.t_fault == pytest.approx(t_fault)
    for d in hold.drift:
        assert d == pytest.approx(1e-5 * (t[-1] - t_fault) / t[-1], rel=1e-9)
    assert hold.omega_end == (0.0, 0.0, 0.0)
    assert hold.torque_active == (True, False, False)
    assert hold_after(plant_log_from_array("x", data), 1.0) is None


# --- Checker rows of a closed-loop run ------------------------------------------------------


def test_servo_row_wants_one_frame_per_status_with_the_runs_ff() -> None:
    record = _record(20, _closed(ff="off"))
    assert _servo_row(record, 1).passed
    del record.nodes[2].servo[7]
    row = _servo_row(record, 2)
    assert not row.passed and "missing" in row.detail
    # Frames saying FF on in an ff-off run.
    record.nodes[3].servo[4] = _servo(3, 4, 4000, 0.0, ff=True)
    assert not _servo_row(record, 3).passed


def test_plant_row() -> None:
    record = _record(5, _closed())
    assert not _plant_row(record).passed  # no plant at all
    good = {"cycles": 40, "refused": {"wrong_cycle": 0}, "missing": {"1": 0}}
    record.plant = PlantRecord(argv=("p",), exit_status=0, summary=good)
    assert _plant_row(record).passed
    record.plant = PlantRecord(argv=("p",), exit_status=3, summary=good, stderr="node 2 missing")
    row = _plant_row(record)
    assert not row.passed and "node 2 missing" in row.detail
    bad = {"cycles": 40, "refused": {"wrong_cycle": 2}, "missing": {}}
    record.plant = PlantRecord(argv=("p",), exit_status=0, summary=bad)
    assert not _plant_row(record).passed


# --- Command line -------------------------------------------------------------------------


def _ns(**kw: object) -> argparse.Namespace:
    base: dict[str, object] = {
        "closed_loop": True,
        "params": Path("host/params/default.json"),
        **dict.fromkeys(
            ("plant_params", "ff", "plant_channel", "plant_log", "plant", "cycle_rate"), None
        ),
        **dict.fromkeys(("substeps", "plant_arg", "hold", "settle"), None),
    }
    base.update(kw)
    return argparse.Namespace(**base)


def test_closed_loop_defaults() -> None:
    cl = closed_loop_config(_ns(), 1000.0)
    assert cl is not None
    assert (cl.ff, cl.channel, cl.cycle_us, cl.hold_s) == ("on", "vcan1", 100, 0.0)
    assert cl.plant_params == Path("host/params/default.json").absolute()
    assert closed_loop_config(_ns(closed_loop=False), 1000.0) is None


@pytest.mark.parametrize(
    ("kw", "rate", "message"),
    [
        ({"closed_loop": False, "ff": "off"}, 1000.0, "only with --closed-loop"),
        ({"cycle_rate": 3000.0}, 1000.0, "whole number of microseconds"),
        ({"cycle_rate": 4000.0}, 3000.0, "whole number of control cycles"),
        ({"cycle_rate": 2000.0}, 3000.0, "whole number of control cycles"),
        ({"substeps": 0}, 1000.0, "--substeps"),
        ({"hold": -1.0}, 1000.0, "--hold"),
    ],
)
def test_closed_loop_options_that_cannot_work(
    kw: dict[str, object], rate: float, message: str
) -> None:
    with pytest.raises(records.RunError, match=message):
        closed_loop_config(_ns(**kw), rate)


# --- Plots and the comparison table ---------------------------------------------------------


def test_following_error_plot_is_written(tmp_path: Path) -> None:
    t = np.linspace(0.0, 1.0, 101)
    result = ClosedLoopResult(
        ff="off",
        following={n: ErrorSeries(t, np.sin(t * n)) for n in (1, 2, 3)},
        platform=ErrorSeries(t, np.abs(np.sin(t))),
    )
    path = write_following_error_plot(result, tmp_path, "coning")
    assert path.stat().st_size > 10_000  # a 11 x 6 inch figure with lines, not an empty file


def test_gain_sweep_plot_is_written(tmp_path: Path) -> None:
    points = [GainPoint(kp, (1e-3 / kp,) * 3, (1e-5 / kp,) * 3) for kp in (20.0, 50.0, 200.0)]
    path = write_gain_sweep_plot(points, tmp_path / "kp.png", "coning")
    assert path.stat().st_size > 10_000


def test_comparison_table() -> None:
    doc: dict[str, object] = {
        "goal": 0.05,
        "cycle_us": 500,
        "variant": "f32",
        "in_vm": True,
        "open_loop": {"dir": "run", "passed": True},
        "cases": [
            {
                "name": "coning",
                "off": {"following_error_rad": {"rms": [1e-3, 1e-3, 1e-3]}},
                "on": {"following_error_rad": {"rms": [1e-5, 4e-5, 6e-5]}},
                "ratio": [0.01, 0.04, 0.06],
                "ratio_settled": [0.5, 0.6, 0.7],
            }
        ],
    }
    lines = format_comparison(doc).splitlines()
    assert "control cycle 500 us" in lines[0] and "bus in the guest" in lines[0]
    axis_lines = [ln for ln in lines if ln.strip().startswith(("coning", "2", "3"))]
    assert [ln.split()[-1] for ln in axis_lines] == ["PASS", "PASS", "MISS"]
    assert lines[-1] == "open-loop check: PASS (run)"


# --- The run's analysis and its report sections --------------------------------------------


def _expected(n: int) -> Expected:
    z3 = np.zeros((n, 3))
    return Expected(
        t=np.arange(n) / RATE,
        phi=z3, dphi=z3, ddphi=z3, dddphi=z3, q=z3, qd=z3, qdd=z3, tau=z3,
        guard=np.zeros(n, dtype=np.int32),
        tau_cause=np.zeros((n, 4, 3)), tau_body=np.zeros((n, 6, 3)),
    )  # fmt: skip


@needs_reference
def test_analysis_report_sections_and_table(
    ref: Reference, params: ParamsStruct, tmp_path: Path
) -> None:
    # 301 setpoints at 1 kHz, a consistent plant log at 10 kHz over the same 0.3 s (its phi at
    # home, as commanded: no platform error), the drives' errors the sines of _record.
    n = 301
    log = _consistent_log(ref, params, rows=3001)
    data = np.column_stack(
        [log.t, log.phi, log.dphi, log.ddphi, log.theta, log.omega, log.tau, log.tau_friction]
    )
    path = _write_log(tmp_path / "plant.csv", data)
    record = _record(n, _closed(log=path))
    record.plant = PlantRecord(argv=("p",), exit_status=0, summary={"cycles": 3000}, log=path.name)
    prep = Prepared(ref, params, Protocol(), record.plan, _expected(n), params)
    analysis = analyse_closed_loop(prep, record)
    assert analysis.log_problem is None and analysis.hold is None
    assert plant_dynamics_row(analysis.dynamics).passed
    docs = analysis.documents(record)
    cl = docs["closed_loop"]
    assert isinstance(cl, dict) and set(cl) == {"ff", "following_error_rad", "platform_error_rad"}
    settled = docs["closed_loop_settled"]
    assert isinstance(settled, dict) and settled["from_s"] == 0.1
    # From 0.1 s on: 0.2 s of whole periods (and the t = 0.3 s sample's zero).
    rms_settled = settled["following_error_rad"]["rms"]
    for axis, a in enumerate(AMPLITUDE):
        assert rms_settled[axis] == pytest.approx(a / math.sqrt(2.0) * math.sqrt(200 / 201))
    plant = docs["plant"]
    assert isinstance(plant, dict) and plant["cycle_us"] == CYCLE_US and plant["exit_status"] == 0
    table = analysis.table(record)
    assert "control cycle 100 us (10 kHz)" in table
    assert "RMS from 0.1 s" in table


def test_analysis_without_a_log_says_why(tmp_path: Path) -> None:
    record = _record(5, _closed(log=tmp_path / "missing.csv"))
    prep = Prepared(None, None, None, record.plan, _expected(5), ParamsStruct())  # type: ignore[arg-type]
    analysis = analyse_closed_loop(prep, record)
    assert analysis.result is None and analysis.log_problem is not None
    assert "missing.csv" in analysis.log_problem
    assert analysis.documents(record)["closed_loop"] == {
        "ff": "on",
        "following_error_rad": None,
        "platform_error_rad": None,
    }
