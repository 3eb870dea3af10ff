"""pm3r-ident: a machine's dynamic parameters from a closed-loop run (docs/identification.md).

    pm3r-ident --params NOMINAL.json --out IDENTIFIED.json [--plant-params TRUE.json]
               [--report R.json] [--work DIR] [--duration S] [--sim PROGRAM]
    pm3r-ident fit --params NOMINAL.json --log DIR --out IDENTIFIED.json [--report R.json]
    either with --push [--channel IF] [--interface NAME]: the identified machine then goes to
    the running drives (pm3r_hil.params.service, as `pm3r-hil params push`)

The first designs an excitation (`pm3r-ref excitation`), runs it in closed loop (`pm3r-hil run
--closed-loop`, or with --sim the host-side closed_loop_sim of the bench, same drives and plant
without the bus), and fits; `fit` fits from a run's OUT/servo.csv. The fit uses only what a real
machine's drives give: each drive's Servo_N theta_meas (encoder angle) and tau_mean (the mean of
the torque it commanded over the setpoint period: a box average of every control cycle's
torque, so no cycle is missed and the loops' cycle-to-cycle ripple is averaged out, which a
single cycle's tau_motor would alias into the data). Orientation from the angles by the forward
kinematics (warm-started from the previous sample), then a zero-phase Butterworth low-pass
(second order, run forward and backward: fourth-order magnitude, no phase) on the orientation
and on the torque alike, and central differences for the rates.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pm3r_hil.bounds import IDENT_BOUNDS, add_bounded
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.ident import physfit
from pm3r_hil.locations import source_tree
from pm3r_hil.logs import add_verbosity_options, configure
from pm3r_hil.model.reference import (
    ID_CONDITION_MAX,
    ID_PARAMS,
    IdFitStruct,
    ParamsStruct,
    Reference,
    ReferenceModelError,
)
from pm3r_hil.run.exchange import SERVO_CSV_HEADER

FloatArray = NDArray[np.float64]

CUTOFF_HZ: Final = 50.0  # low-pass corner: far above the excitation's harmonics (~1 Hz), low
# enough that the encoder's quantisation, differentiated twice, stays small
REVERSAL_SPEED: Final = 10.0  # samples with a motor slower than this many friction_omega_s left out
EDGE_S: Final = 0.1  # s left out at each end (the filter's start and end transients)
MIN_SAMPLES: Final = 200  # fewer rows than this: too short to fit
RUN_STEP_TIMEOUT_S: Final = 10.0  # s, pm3r-hil run's lockstep wait for one setpoint's statuses:
# a VM on a loaded machine was seen to need more than its default 2 s, and waiting costs nothing
RUN_END_SLACK_S: Final = 0.01  # s: a log ending earlier than the excitation is a run cut short
EXIT_REFUSED: Final = 1  # the log was refused or the set is not physical
EXIT_USAGE: Final = 2
log = logging.getLogger(__name__)


class IdentError(Pm3rHilError, RuntimeError):
    """A refusal: the reason is the message."""


@dataclass(frozen=True)
class ServoLog:
    t: FloatArray  # s
    theta: FloatArray  # n x 3, rad
    tau_mean: FloatArray  # n x 3, N*m
    tau_motor: FloatArray  # n x 3, N*m


def read_servo_csv(path: Path) -> ServoLog:
    """OUT/servo.csv as `pm3r-hil run --closed-loop` (and closed_loop_sim --servo-log) write it."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise IdentError(f"{path}: cannot be read: {exc.strerror}") from exc
    if not lines or lines[0].strip() != SERVO_CSV_HEADER:
        raise IdentError(f"{path}: not a servo log (header must be {SERVO_CSV_HEADER})")
    rows: list[list[float]] = []
    for no, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != 10:
            raise IdentError(f"{path}:{no}: {len(cells)} columns, 10 expected")
        try:
            rows.append([float(c) for c in cells])
        except ValueError as exc:
            raise IdentError(f"{path}:{no}: {exc}") from exc
    a = np.array(rows, dtype=np.float64).reshape(-1, 10)
    a = a[np.all(np.isfinite(a), axis=1)]
    return ServoLog(a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7:10])


def butter2(cutoff_hz: float, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Second-order Butterworth low-pass (b, a) by the bilinear transform, prewarped."""
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    q = math.sqrt(2.0)
    norm = 1.0 / (1.0 + q * k + k * k)
    b = np.array([k * k, 2.0 * k * k, k * k]) * norm
    a = np.array([1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - q * k + k * k) * norm])
    return b, a


def _lfilter(b: FloatArray, a: FloatArray, x: FloatArray) -> FloatArray:
    """Direct form II transposed along axis 0, started at rest at x[0] (steady state)."""
    y = np.empty_like(x)
    # The state that makes a constant input x[0] its own steady output.
    z1 = x[0] * (b[1] + b[2] - a[1] - a[2])
    z2 = x[0] * (b[2] - a[2])
    for n in range(len(x)):
        xn = x[n]
        yn = b[0] * xn + z1
        z1 = b[1] * xn - a[1] * yn + z2
        z2 = b[2] * xn - a[2] * yn
        y[n] = yn
    return y


def filtfilt(x: FloatArray, cutoff_hz: float, rate_hz: float) -> FloatArray:
    """Zero-phase low-pass of the columns of x: butter2 forward, then backward, each end padded
    with the signal's odd reflection (3 / cutoff seconds) so the transients fall outside."""
    b, a = butter2(cutoff_hz, rate_hz)
    pad = min(len(x) - 1, int(3.0 * rate_hz / cutoff_hz))
    head = 2.0 * x[0] - x[pad:0:-1]
    tail = 2.0 * x[-1] - x[-2 : -pad - 2 : -1]
    ext = np.concatenate([head, x, tail])
    y = _lfilter(b, a, ext)
    y = _lfilter(b, a, y[::-1])[::-1]
    return np.asarray(y[pad : pad + len(x)], dtype=np.float64)


@dataclass(frozen=True)
class Samples:
    t: FloatArray
    rows: FloatArray  # n x 12: phi, dphi, ddphi, tau


def samples_from_log(  # noqa: PLR0913
    ref: Reference,
    nominal: ParamsStruct,
    log: ServoLog,
    *,
    cutoff_hz: float = CUTOFF_HZ,
    torque_noise: float = 0.0,
    seed: int = 1,
    reversal_speed: float = REVERSAL_SPEED,
) -> Samples:
    """The fit's rows from the drives' log: FK of the angles, filtered, differentiated; the torque
    filtered alike. torque_noise (N*m, Gaussian, seeded) is added to the logged torque first:
    for the tests and the bench only (the plant has no torque noise of its own)."""
    n = len(log.t)
    if n < MIN_SAMPLES:
        raise IdentError(f"log too short: {n} samples, at least {MIN_SAMPLES} needed")
    dt = float(np.median(np.diff(log.t)))
    if not dt > 0.0 or np.any(np.abs(np.diff(log.t) - dt) > 1e-3 * dt + 2e-6):
        raise IdentError("log rows are not evenly spaced in time")
    leads = np.array([nominal.chain[i].lead for i in range(3)])
    q = log.theta * leads / (2.0 * math.pi)  # m, slider travel
    phi = np.empty((n, 3))
    start = [nominal.home[k] for k in range(3)]
    for k in range(n):
        try:
            phi[k] = ref.forward_kinematics(nominal, q[k], start)
        except ReferenceModelError as exc:
            raise IdentError(
                f"sample {k} (t = {log.t[k]:.4f} s): forward kinematics: {exc}"
            ) from exc
        start = list(phi[k])
    tau = log.tau_mean.copy()
    if torque_noise > 0.0:
        tau += np.random.default_rng(seed).normal(0.0, torque_noise, tau.shape)
    rate = 1.0 / dt
    phi_f = filtfilt(phi, cutoff_hz, rate)
    tau_f = filtfilt(tau, cutoff_hz, rate)
    # tau_mean at t_k is the mean over the setpoint period ending at t_k: centred half a
    # period earlier. The mean of two neighbours is the torque at t_k to second order.
    tau_at = 0.5 * (tau_f[:-1] + tau_f[1:])
    dphi = np.gradient(phi_f, dt, axis=0)
    ddphi = np.gradient(dphi, dt, axis=0)
    # Near a reversal the Coulomb term tanh(omega / omega_s) turns within milliseconds, faster
    # than any filter that leaves the rest of the signal whole: those samples are left out.
    omega = np.gradient(filtfilt(log.theta, cutoff_hz, rate), dt, axis=0)
    omega_s = np.array([nominal.chain[i].friction_omega_s for i in range(3)])
    moving = np.all(np.abs(omega) > reversal_speed * omega_s, axis=1)
    # ... together with their neighbours within the filter's reach (3 / cutoff).
    reach = math.ceil(3.0 * rate / cutoff_hz)
    still = np.convolve((~moving).astype(np.float64), np.ones(2 * reach + 1), mode="same") > 0.0
    edge = max(2, int(EDGE_S / dt))
    keep = np.zeros(n - 1, dtype=bool)
    keep[edge : n - 1 - edge] = True
    keep &= ~still[:-1]
    rows = np.hstack([phi_f[:-1], dphi[:-1], ddphi[:-1], tau_at])[keep]
    if len(rows) < MIN_SAMPLES:
        raise IdentError(f"log too short: {len(rows)} usable samples, at least {MIN_SAMPLES}")
    return Samples(log.t[:-1][keep], np.ascontiguousarray(rows))


def predict(ref: Reference, params: ParamsStruct, states: FloatArray) -> FloatArray:
    """Motor torques (n x 3, N*m, friction included) of a machine at states (n x 9): Y p."""
    p = ref.id_vector(params)
    out = np.empty((len(states), 3))
    for k, s in enumerate(states):
        out[k] = ref.id_regressor(params, s[0:3], s[3:6], s[6:9]) @ p
    return out


def trajectory_states(ref: Reference, name: str, rate_hz: float = 1000.0) -> FloatArray:
    """phi, dphi, ddphi (n x 9) of a trajectory sampled at rate_hz over its natural length."""
    with ref.trajectory(name) as traj:
        n = int(traj.duration * rate_hz)
        rows = []
        for k in range(n + 1):
            sp = traj.sample(k / rate_hz)
            rows.append([*sp.phi, *sp.dphi, *sp.ddphi])
    return np.array(rows, dtype=np.float64)


def prediction_error(
    ref: Reference, truth: ParamsStruct, model: ParamsStruct, states: FloatArray
) -> float:
    """RMS over motors and samples of model - truth torque, over the truth's peak |torque|."""
    true_tau = predict(ref, truth, states)
    err = predict(ref, model, states) - true_tau
    return float(np.sqrt(np.mean(err**2)) / np.max(np.abs(true_tau)))


SIGNIFICANT: Final = 3.0  # a torque shift above this many residuals is not negligible ...
NEGLIGIBLE: Final = 1e-3  # ... unless it is below this fraction of the peak torque
# Fields of the machine file that no torque depends on: kept from the nominal file.
NOT_IN_THE_MODEL: Final = (
    "platform.mass (its centre is at O', so its weight does no work)",
    "chains[i].strut.inertia_axial (a strut does not spin about its axis)",
    "chains[i].friction.smoothing_speed (the model is not linear in it)",
)


def base_prediction_error(
    ref: Reference, truth: ParamsStruct, nominal: ParamsStruct, fit: IdFitStruct, states: FloatArray
) -> float:
    """prediction_error of the fitted base parameters themselves (tau = sum_k Y[:, column_k]
    b_k, Y of the nominal machine), whether or not a physical machine carries them."""
    cols = [fit.base.column[k] for k in range(fit.base.rank)]
    b = np.array(fit.estimate[: fit.base.rank])
    true_tau = predict(ref, truth, states)
    model = np.array(
        [ref.id_regressor(nominal, s[0:3], s[3:6], s[6:9])[:, cols] @ b for s in states]
    )
    return float(np.sqrt(np.mean((model - true_tau) ** 2)) / np.max(np.abs(true_tau)))


PREDICTION_TRAJECTORIES: Final = ("coning", "random_sines")  # built-ins that are not the excitation


def prediction_report(
    ref: Reference, truth: ParamsStruct, nominal: ParamsStruct, result: FitResult
) -> dict[str, dict[str, float | None]]:
    """Per trajectory (not the excitation): the RMS torque prediction error over the truth's
    peak, of the nominal machine, of the unconstrained fit's base parameters and of the machine
    file (None when none was written)."""
    out: dict[str, dict[str, float | None]] = {}
    for name in PREDICTION_TRAJECTORIES:
        states = trajectory_states(ref, name)[::4]
        out[name] = {
            "nominal": prediction_error(ref, truth, nominal, states),
            "unconstrained": base_prediction_error(ref, truth, nominal, result.fit, states),
            "machine_file": None
            if result.machine is None
            else prediction_error(ref, truth, result.machine, states),
        }
    return out


@dataclass
class FitResult:
    fit: IdFitStruct
    report: dict[str, object]
    machine: ParamsStruct | None  # None: not physical


def identify(
    ref: Reference,
    nominal_path: Path,
    samples: Samples,
    *,
    condition_max: float = ID_CONDITION_MAX,
    prior_width: float = physfit.PRIOR_WIDTH,
) -> FitResult:
    """The fit and its report; IdentError when refused (short, poorly excited). The machine is
    None when no physical machine carries the fit (reported, with the reason)."""
    nominal = ref.load_params(nominal_path)
    try:
        fit = ref.id_fit(nominal, samples.rows, condition_max)
    except ReferenceModelError as exc:
        raise IdentError(f"fit refused: {exc}") from exc
    rank = fit.base.rank
    names = ref.id_describe(fit.base)
    base = [
        {
            "name": names[k] if k < len(names) else f"base {k}",
            "estimate": fit.estimate[k],
            "std_dev": fit.std_dev[k],
            "nominal": fit.nominal[k],
            "held_at_nominal": bool(fit.held[k]),
        }
        for k in range(rank)
    ]
    report: dict[str, object] = {
        "nominal": str(nominal_path),
        "samples": int(fit.samples),
        "condition_number": fit.condition,
        "condition_max": condition_max,
        "torque_residual_rms_nm": list(fit.residual_rms),
        "torque_sigma_nm": list(fit.sigma),
        "base_parameters": base,
    }
    # The physical machine: the fit constrained to physical values (pm3r_hil.ident.physfit), from
    # the nominal machine, on the same weighted residual.
    prob = physfit.problem_of(ref, nominal, fit, samples.rows)
    con = physfit.constrained_fit(nominal, prob, prior_width=prior_width)
    peak = float(np.max(np.abs(samples.rows[:, 9:12])))
    bound = max(SIGNIFICANT * float(np.mean(con.fit_residual_rms)), NEGLIGIBLE * peak)
    report["unconstrained_fit"] = {
        "torque_residual_rms_nm": list(con.fit_residual_rms),
        "note": "the two-step WLS of the base parameters above (held ones at nominal)",
    }
    report["constrained_fit"] = {
        "method": "physical coordinates (log-Cholesky pseudo-inertia, log masses and "
        "inertias, strut centre on the strut, log friction), Levenberg-Marquardt on the "
        f"weighted torque residual plus a prior toward nominal of width {prior_width:g} "
        "(log units)",
        "iterations": con.iterations,
        "torque_residual_rms_nm": list(con.residual_rms),
        "torque_shift_nm": con.shift_rms,
        "torque_shift_bound_nm": bound,
        "weighted_cost_increase": con.data_cost - con.fit_cost,
        "prior_cost": con.prior_cost,
    }
    machine: ParamsStruct | None = con.machine
    if con.shift_rms > bound:
        # No physical machine predicts what the data say: the file would not be the machine
        # identified.
        report["physical"] = False
        report["not_physical"] = (
            f"the nearest physical machine predicts torques {con.shift_rms:.3g} N*m RMS away "
            f"from the unconstrained fit over the samples, above {bound:.3g} "
            f"({SIGNIFICANT:g}x its residual or {100 * NEGLIGIBLE:g} % of the peak torque)"
        )
        machine = None
    else:
        report["physical"] = True
        pid = ref.id_names()
        p_nom = ref.id_vector(nominal)
        base_cols = {fit.base.column[k] for k in range(rank)}
        seen = np.any(prob.k_mat != 0.0, axis=0)
        report["kept_from_nominal"] = [
            *NOT_IN_THE_MODEL,
            *(pid[j] for j in range(ID_PARAMS) if not seen[j]),
        ]
        report["only_in_combination"] = [
            pid[j] for j in range(ID_PARAMS) if seen[j] and j not in base_cols
        ]
        report["identified"] = {
            pid[j]: {"value": float(con.p[j]), "nominal": float(p_nom[j])} for j in range(ID_PARAMS)
        }
    return FitResult(fit, report, machine)


def fit_log(  # noqa: PLR0913
    ref: Reference,
    nominal_path: Path,
    log_dir: Path,
    out: Path,
    *,
    cutoff_hz: float = CUTOFF_HZ,
    torque_noise: float = 0.0,
    condition_max: float = ID_CONDITION_MAX,
) -> FitResult:
    """From OUT/servo.csv of a run to the identified machine file at out (when physical)."""
    nominal = ref.load_params(nominal_path)
    log = read_servo_csv(log_dir / "servo.csv")
    samples = samples_from_log(ref, nominal, log, cutoff_hz=cutoff_hz, torque_noise=torque_noise)
    result = identify(ref, nominal_path, samples, condition_max=condition_max)
    result.report.update(
        {
            "log": str(log_dir / "servo.csv"),
            "torque_signal": "Servo_N tau_mean",
            "filter": f"Butterworth 2nd order, {cutoff_hz:g} Hz, forward-backward",
            "torque_noise_added_nm": torque_noise,
        }
    )
    if result.machine is not None:
        try:
            ref.id_write_machine(nominal_path, result.machine, out)
        except ReferenceModelError as exc:
            raise IdentError(f"{out}: {exc}") from exc
        result.report["out"] = str(out)
    return result


def _ref_cli() -> str:
    """pm3r-ref: $PM3R_REF_CLI, else the source tree's build, else the one on PATH."""
    env = os.environ.get("PM3R_REF_CLI")
    if env:
        return env
    top = source_tree()
    if top is not None and (top / "build/host/pm3r-ref").is_file():
        return str(top / "build/host/pm3r-ref")
    found = shutil.which("pm3r-ref")
    if found is None:
        raise IdentError(
            "pm3r-ref not found: set PM3R_REF_CLI or put it on PATH (make host builds it)"
        )
    return found


def run_excitation(  # noqa: PLR0913
    nominal_path: Path,
    plant_path: Path,
    work: Path,
    *,
    duration: float,
    harmonics: int,
    sim: str | None,
    evaluations: int,
    cycle_rate: float,
    attach: bool = False,
    variant: str = "f32",
) -> Path:
    """Excitation designed and run in closed loop; returns the run's folder (servo.csv in it).
    attach: on closed-loop drives already running at cycle_rate (pm3r-hil run --attach)."""
    work.mkdir(parents=True, exist_ok=True)
    traj = work / "excitation.csv"
    cmd = [_ref_cli(), "excitation", "--params", str(nominal_path), "--out", str(traj)]
    cmd += ["--duration", f"{duration:g}", "--evaluations", str(evaluations)]
    cmd += ["--harmonics", str(harmonics)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise IdentError(f"pm3r-ref excitation failed: {done.stderr.strip()}")
    log.info("%s", done.stdout.strip())
    run = work / "run"
    run.mkdir(exist_ok=True)
    # The same machines, trajectory and control cycle for either loop.
    loop = ["--params", str(nominal_path), "--plant-params", str(plant_path)]
    loop += ["--trajectory", str(traj), "--cycle-rate", f"{cycle_rate:g}", "--variant", variant]
    if sim is not None:
        cmd = [sim, *loop, "--servo-log", str(run / "servo.csv")]
    else:
        # --quiet: no progress lines; its errors still come on stderr, into the refusal below.
        cmd = [sys.executable, "-m", "pm3r_hil", "run", "--closed-loop", "--lockstep", *loop]
        cmd += ["--out", str(run), "--no-plots", "--quiet"]
        cmd += ["--step-timeout", f"{RUN_STEP_TIMEOUT_S:g}"]
        cmd += ["--attach"] if attach else []
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, env=dict(os.environ))
    why = (done.stderr or done.stdout).strip()[-2000:]
    if not (run / "servo.csv").is_file():
        raise IdentError(f"the closed-loop run wrote no servo log (exit {done.returncode}): {why}")
    # A run that stopped early (a timeout, a fault) leaves a log of part of the excitation:
    # said so here, rather than as a poorly excited fit.
    logged = read_servo_csv(run / "servo.csv").t
    if len(logged) == 0 or logged[-1] < duration - RUN_END_SLACK_S:
        end = logged[-1] if len(logged) else 0.0
        raise IdentError(
            f"the closed-loop run ended at t = {end:.3f} s of the {duration:g} s excitation "
            f"(exit {done.returncode}): {why}"
        )
    return run


def _write_report(path: Path | None, report: dict[str, object]) -> None:
    if path is not None:
        path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


def _summary(result: FitResult) -> str:
    r = result.report
    lines = [
        f"condition number {r['condition_number']:.4g}, samples {r['samples']}, "
        f"torque residual RMS {', '.join(f'{v:.3g}' for v in result.fit.residual_rms)} N*m"
    ]
    base = r["base_parameters"]
    assert isinstance(base, list)
    for b in base:
        held = " (held at nominal)" if b["held_at_nominal"] else ""
        lines.append(
            f"  {b['estimate']: .6g} +- {b['std_dev']:.2g} (nominal {b['nominal']:.6g}){held}  "
            f"{b['name']}"
        )
    con = r["constrained_fit"]
    assert isinstance(con, dict)
    lines.append(
        "physical machine (constrained fit): torque residual RMS "
        f"{', '.join(f'{v:.3g}' for v in con['torque_residual_rms_nm'])} N*m, "
        f"{con['torque_shift_nm']:.3g} N*m RMS from the unconstrained fit "
        f"(bound {con['torque_shift_bound_nm']:.3g})"
    )
    pred = r.get("prediction_vs_plant")
    if isinstance(pred, dict):
        for name, e in pred.items():
            file_e = "-" if e["machine_file"] is None else f"{100 * e['machine_file']:.3f} %"
            lines.append(
                f"{name}: RMS prediction error / peak torque: machine file {file_e}, "
                f"unconstrained {100 * e['unconstrained']:.3f} %, "
                f"nominal {100 * e['nominal']:.2f} %"
            )
    if result.machine is None:
        lines.append(f"NOT PHYSICAL, no machine file written: {r['not_physical']}")
    return "\n".join(lines)


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--params", type=Path, required=True, help="the nominal machine (JSON)")
    ap.add_argument("--out", type=Path, required=True, help="the identified machine file")
    ap.add_argument("--report", type=Path, help="the fit's report (JSON)")
    add_bounded(ap, "--cutoff", IDENT_BOUNDS, "low-pass corner, Hz", default=CUTOFF_HZ)
    add_bounded(
        ap,
        "--condition-max",
        IDENT_BOUNDS,
        "refuse a fit whose condition number is above this",
        default=ID_CONDITION_MAX,
    )
    add_bounded(
        ap,
        "--torque-noise",
        IDENT_BOUNDS,
        default=0.0,
        help_text="N*m: Gaussian noise added to the logged torques (tests and bench only)",
    )
    ap.add_argument(
        "--push",
        action="store_true",
        help="push the identified machine to the running drives (they must be IDLE)",
    )
    ap.add_argument("--channel", default="vcan0", help="--push: the drives' bus (vcan0)")
    ap.add_argument(
        "--interface", default="socketcan", help="--push: the python-can interface (socketcan)"
    )
    add_verbosity_options(ap)


def build_parser(fit_only: bool) -> argparse.ArgumentParser:
    """pm3r-ident's options, or with fit_only those of `pm3r-ident fit` (a run's log only)."""
    ap = argparse.ArgumentParser(
        prog="pm3r-ident fit" if fit_only else "pm3r-ident",
        description=(__doc__ or "").splitlines()[0],
    )
    _common(ap)
    if fit_only:
        ap.add_argument("--log", type=Path, required=True, help="a run's folder (servo.csv)")
    else:
        ap.add_argument("--plant-params", type=Path, help="the plant's machine (default nominal)")
        ap.add_argument("--work", type=Path, help="folder for the excitation and the run")
        add_bounded(ap, "--duration", IDENT_BOUNDS, "excitation period, s", default=5.0)
        add_bounded(ap, "--evaluations", IDENT_BOUNDS, "excitation design budget", default=3000)
        add_bounded(ap, "--harmonics", IDENT_BOUNDS, "excitation harmonics per axis", default=5)
        ap.add_argument("--sim", help="closed_loop_sim program instead of pm3r-hil run")
        ap.add_argument(
            "--variant", choices=("f32", "q31"), default="f32", help="the excitation run's core"
        )
        ap.add_argument(
            "--attach",
            action="store_true",
            help="run the excitation on closed-loop drives already running at --cycle-rate "
            "(pm3r-hil run --attach), the drives --push then pushes to",
        )
        add_bounded(
            ap,
            "--cycle-rate",
            IDENT_BOUNDS,
            help_text="drives' control cycle, Hz (default 10000 with --sim, else 2000: what the "
            "VM's bus carries at a useful speed, docs/closed_loop.md)",
        )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    fit_only = bool(args_in) and args_in[0] == "fit"
    ap = build_parser(fit_only)
    args = ap.parse_args(args_in[1:] if fit_only else args_in)
    configure(ap.prog, args.verbose, args.quiet)
    if not (args.cutoff > 0.0 and args.torque_noise >= 0.0 and args.condition_max > 0.0):
        log.error("--cutoff and --condition-max must be > 0, --torque-noise >= 0")
        return EXIT_USAGE
    if not fit_only and args.attach and args.sim:
        log.error("--attach is for drives on a bus; --sim has none")
        return EXIT_USAGE
    try:
        ref = Reference()
        ref.load_params(args.params)
        if fit_only:
            log_dir = args.log
        else:
            work = args.work if args.work is not None else args.out.with_suffix(".ident")
            plant = args.plant_params if args.plant_params is not None else args.params
            ref.load_params(plant)
            log_dir = run_excitation(
                args.params,
                plant,
                work,
                duration=args.duration,
                harmonics=args.harmonics,
                sim=args.sim,
                evaluations=args.evaluations,
                cycle_rate=args.cycle_rate or (10000.0 if args.sim else 2000.0),
                attach=args.attach,
                variant=args.variant,
            )
        result = fit_log(
            ref,
            args.params,
            log_dir,
            args.out,
            cutoff_hz=args.cutoff,
            torque_noise=args.torque_noise,
            condition_max=args.condition_max,
        )
        if not fit_only:
            # The plant's machine is known here: how well each model predicts its torques.
            result.report["plant"] = str(plant)
            result.report["prediction_vs_plant"] = prediction_report(
                ref, ref.load_params(plant), ref.load_params(args.params), result
            )
    except (IdentError, ReferenceModelError) as exc:
        log.error("%s", exc)
        return EXIT_REFUSED
    if args.push and result.machine is not None:
        from pm3r_hil.params.service import ParamsError, push_file  # noqa: PLC0415

        try:
            result.report["pushed_id"] = (
                f"0x{push_file(args.out, args.channel, args.interface):08x}"
            )
        except ParamsError as exc:
            _write_report(args.report, result.report)
            log.error("%s: not pushed: %s", args.out, exc)
            return EXIT_REFUSED
    _write_report(args.report, result.report)
    print(_summary(result))
    if "pushed_id" in result.report:
        print(f"pushed to the drives: set {result.report['pushed_id']}")
    return 0 if result.machine is not None else EXIT_REFUSED


if __name__ == "__main__":
    sys.exit(main())
