"""pm3r-ident: a machine's dynamic parameters from a closed-loop run (docs/identification.md).

    pm3r-ident --params NOMINAL.json --out IDENTIFIED.json [--plant-params TRUE.json]
               [--report R.json] [--work DIR] [--duration S] [--sim PROGRAM]
    pm3r-ident fit --params NOMINAL.json --log DIR --out IDENTIFIED.json [--report R.json]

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
from pm3r_hil.exchange import SERVO_CSV_HEADER
from pm3r_hil.reference import (
    ID_CONDITION_MAX,
    ID_PARAMS,
    IdFitStruct,
    ParamsStruct,
    Reference,
    ReferenceModelError,
)

FloatArray = NDArray[np.float64]

CUTOFF_HZ: Final = 50.0  # low-pass corner: far above the excitation's harmonics (~1 Hz), low
# enough that the encoder's quantisation, differentiated twice, stays small
REVERSAL_SPEED: Final = 10.0  # samples with a motor slower than this many friction_omega_s left out
EDGE_S: Final = 0.1  # s left out at each end (the filter's start and end transients)
MIN_SAMPLES: Final = 200  # fewer rows than this: too short to fit
EXIT_REFUSED: Final = 1  # the log was refused or the set is not physical
EXIT_USAGE: Final = 2
TOP: Final = Path(__file__).resolve().parents[3]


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


def _machine_of(nominal: ParamsStruct, p: FloatArray) -> ParamsStruct:
    """nominal with the dynamic parameters p; IdentError naming a value that is not physical."""
    out = ParamsStruct.from_buffer_copy(nominal)
    inertia = np.array([[p[0], p[1], p[2]], [p[1], p[3], p[4]], [p[2], p[4], p[5]]])
    if not np.all(np.linalg.eigvalsh(inertia) > 0.0):
        raise IdentError("platform inertia not positive definite")
    for r in range(3):
        for c in range(3):
            out.platform_inertia[r][c] = float(inertia[r, c])
    for i in range(3):
        ch, base_i = out.chain[i], 6 + 6 * i
        m, moment, i_c = p[base_i], p[base_i + 1], p[base_i + 2]
        values = {
            "strut_mass": m,
            "strut_com": moment / m if m > 0.0 else -1.0,
            "strut_inertia_t": i_c - moment**2 / m if m > 0.0 else -1.0,
            "slider_mass": p[base_i + 3],
            "screw_inertia": p[base_i + 4],
            "rotor_inertia": p[base_i + 5],
            "friction_coulomb": p[24 + 2 * i],
            "friction_viscous": p[25 + 2 * i],
        }
        for name, v in values.items():
            ok = v >= 0.0 if name.startswith("friction") else v > 0.0
            if name == "strut_com":
                ok = 0.0 <= v <= ch.strut_length
            if not ok:
                raise IdentError(f"chain {i + 1} {name} = {v:.6g}")
            setattr(ch, name, float(v))
    return out


def spread_machine(
    ref: Reference, nominal: ParamsStruct, fit: IdFitStruct
) -> tuple[ParamsStruct, list[bool], list[int]]:
    """A physical machine carrying the fit's base parameters, p the nearest to nominal in the
    relative sense: p = p0 + D K_S^T (K_S D K_S^T)^-1 (b_S - K_S p0) with D = diag(scale_j^2)
    (scale_j the size of p0_j, the platform's mean diagonal inertia for its zero products of
    inertia), so that each base parameter's change is shared among the parameters it combines
    in proportion to their sizes. S: the base parameters taken, the best determined first
    (smallest relative std dev), each kept only if the machine stays physical with it; the
    others stay at their nominal value and are returned (indices into the base set)."""
    rank = fit.base.rank
    k_mat = np.array([fit.base.combination[k][:] for k in range(rank)])
    b = np.array(fit.estimate[:rank])
    p0 = ref.id_vector(nominal)
    scale = np.abs(p0)
    scale[0:6] = np.where(scale[0:6] > 0.0, scale[0:6], np.mean(p0[[0, 3, 5]]))
    d = scale**2
    rel = [
        fit.std_dev[k] / max(abs(fit.estimate[k]) + abs(fit.nominal[k]), 1e-300)
        for k in range(rank)
    ]
    taken: list[int] = []
    dropped: list[int] = []
    machine = ParamsStruct.from_buffer_copy(nominal)
    p_best = p0
    for k in sorted(range(rank), key=lambda j: rel[j]):
        trial = [*taken, k]
        target = k_mat @ p0
        target[trial] = b[trial]
        p = p0 + d * (k_mat.T @ np.linalg.solve((k_mat * d) @ k_mat.T, target - k_mat @ p0))
        try:
            machine = _machine_of(nominal, p)
        except IdentError:
            dropped.append(k)
            continue
        taken, p_best = trial, p
    machine = _machine_of(nominal, p_best)
    changed = [
        bool(abs(p_best[j] - p0[j]) > 1e-12 * max(1.0, abs(p0[j]))) for j in range(ID_PARAMS)
    ]
    return machine, changed, sorted(dropped)


SIGNIFICANT: Final = 3.0  # a torque shift above this many residuals is not negligible ...
NEGLIGIBLE: Final = 1e-3  # ... unless it is below this fraction of the peak torque


def _torque_shift(
    ref: Reference, nominal: ParamsStruct, fit: IdFitStruct, dropped: list[int], rows: FloatArray
) -> float:
    """RMS (N*m) over rows and motors of sum_k Y[:, column_k] (estimate_k - nominal_k), k in
    dropped: what holding those base parameters at nominal changes in the torque."""
    if not dropped:
        return 0.0
    cols = [fit.base.column[k] for k in dropped]
    delta = np.array([fit.estimate[k] - fit.nominal[k] for k in dropped])
    shifts = [ref.id_regressor(nominal, r[0:3], r[3:6], r[6:9])[:, cols] @ delta for r in rows]
    return float(np.sqrt(np.mean(np.square(shifts))))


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
) -> FitResult:
    """The fit and its report; IdentError when refused (short, poorly excited)."""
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
    machine: ParamsStruct | None = None
    try:
        machine, identified = ref.id_physical(nominal, fit)
        report["mapping"] = "each base parameter's change on its own column's parameter"
    except ReferenceModelError as exc:
        # That rule can leave a strut's inertia about its centre negative where a base
        # parameter mixes it with another chain's first moment; sharing the change is the
        # second rule (the base parameters, all the feedforward depends on, are the same).
        machine, identified, dropped = spread_machine(ref, nominal, fit)
        report["mapping"] = f"changes shared in proportion to size ({exc})"
        report["not_physical_kept_nominal"] = [base[k]["name"] for k in dropped]
        # Kept at nominal, those base parameters change the torque the machine file predicts
        # by this much over the fit's own samples: more than SIGNIFICANT times the residual and
        # NEGLIGIBLE of the peak torque, and the file would not be the identified machine.
        shift = _torque_shift(ref, nominal, fit, dropped, samples.rows[::10])
        report["not_physical_torque_shift_nm"] = shift
        peak = float(np.max(np.abs(samples.rows[:, 9:12])))
        bound = max(SIGNIFICANT * float(np.mean(fit.residual_rms)), NEGLIGIBLE * peak)
        if shift > bound:
            report["physical"] = False
            report["not_physical"] = (
                f"{exc}; keeping {len(dropped)} base parameters at nominal would move the torque "
                f"by {shift:.3g} N*m RMS, above {bound:.3g} ({SIGNIFICANT:g}x the residual or "
                f"{100 * NEGLIGIBLE:g} % of the peak torque)"
            )
            machine = None
    if machine is not None:
        report["physical"] = True
        pid = ref.id_names()
        p_nom, p_id = ref.id_vector(nominal), ref.id_vector(machine)
        report["kept_from_nominal"] = [pid[j] for j in range(ID_PARAMS) if not identified[j]]
        report["identified"] = {
            pid[j]: {"value": float(p_id[j]), "nominal": float(p_nom[j])}
            for j in range(ID_PARAMS)
            if identified[j]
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


def _tool(name: str, rel: str) -> str:
    built = TOP / rel
    if built.is_file():
        return str(built)
    found = shutil.which(name)
    if found is None:
        raise IdentError(f"{name} not found (build it: make {rel})")
    return found


def run_excitation(  # noqa: PLR0913
    nominal_path: Path,
    plant_path: Path,
    work: Path,
    *,
    duration: float,
    sim: str | None,
    evaluations: int,
    cycle_rate: float,
) -> Path:
    """Excitation designed and run in closed loop; returns the run's folder (servo.csv in it)."""
    work.mkdir(parents=True, exist_ok=True)
    traj = work / "excitation.csv"
    cmd = [
        _tool("pm3r-ref", "build/host/pm3r-ref"),
        "excitation",
        "--params",
        str(nominal_path),
        "--out",
        str(traj),
        "--duration",
        f"{duration:g}",
        "--evaluations",
        str(evaluations),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise IdentError(f"pm3r-ref excitation failed: {done.stderr.strip()}")
    print(done.stdout.strip())
    run = work / "run"
    run.mkdir(exist_ok=True)
    if sim is not None:
        cmd = [
            sim,
            "--params",
            str(nominal_path),
            "--plant-params",
            str(plant_path),
            "--trajectory",
            str(traj),
            "--servo-log",
            str(run / "servo.csv"),
            "--cycle-rate",
            f"{cycle_rate:g}",
        ]
    else:
        cmd = [
            sys.executable,
            "-m",
            "pm3r_hil",
            "run",
            "--closed-loop",
            "--lockstep",
            "--params",
            str(nominal_path),
            "--plant-params",
            str(plant_path),
            "--trajectory",
            str(traj),
            "--out",
            str(run),
            "--no-plots",
            "--quiet",
            "--cycle-rate",
            f"{cycle_rate:g}",
        ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, env=dict(os.environ))
    if not (run / "servo.csv").is_file():
        raise IdentError(
            f"the closed-loop run wrote no servo log (exit {done.returncode}): "
            f"{(done.stderr or done.stdout).strip()[-2000:]}"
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


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    fit_only = bool(args_in) and args_in[0] == "fit"
    ap = argparse.ArgumentParser(
        prog="pm3r-ident fit" if fit_only else "pm3r-ident",
        description=(__doc__ or "").splitlines()[0],
    )
    _common(ap)
    if fit_only:
        ap.add_argument("--log", type=Path, required=True, help="a run's folder (servo.csv)")
        args_in = args_in[1:]
    else:
        ap.add_argument("--plant-params", type=Path, help="the plant's machine (default nominal)")
        ap.add_argument("--work", type=Path, help="folder for the excitation and the run")
        add_bounded(ap, "--duration", IDENT_BOUNDS, "excitation period, s", default=5.0)
        add_bounded(ap, "--evaluations", IDENT_BOUNDS, "excitation design budget", default=3000)
        ap.add_argument("--sim", help="closed_loop_sim program instead of pm3r-hil run")
        add_bounded(
            ap,
            "--cycle-rate",
            IDENT_BOUNDS,
            help_text="drives' control cycle, Hz (default 10000 with --sim, else 2000: what the "
            "VM's bus carries at a useful speed, docs/closed_loop.md)",
        )
    args = ap.parse_args(args_in)
    if not (args.cutoff > 0.0 and args.torque_noise >= 0.0 and args.condition_max > 0.0):
        print(
            "pm3r-ident: --cutoff and --condition-max must be > 0, --torque-noise >= 0",
            file=sys.stderr,
        )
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
                sim=args.sim,
                evaluations=args.evaluations,
                cycle_rate=args.cycle_rate or (10000.0 if args.sim else 2000.0),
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
    except (IdentError, ReferenceModelError) as exc:
        print(f"pm3r-ident: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    _write_report(args.report, result.report)
    print(_summary(result))
    return 0 if result.machine is not None else EXIT_REFUSED


if __name__ == "__main__":
    sys.exit(main())
