"""What a closed-loop run measured: the following error, the platform's orientation error, the
plant's log checked against the reference, and the hold after a fault.

Following error (per axis, rad at the motor shaft): each drive's Servo_N, theta_cmd -
theta_meas, at every setpoint the drive answered in ENABLED (the status of the same seq says
so). RMS and max |.| over those setpoints.

Platform error (rad): the angle of R_cmd^T R_true, R_cmd the rotation of the setpoint's phi,
R_true the plant's true phi (its log) at the row whose time is the setpoint's (the log's row at
t is the state at the start of the cycle starting at t, so a setpoint time on the cycle grid
has its own row). R = Rz(phi_z) Ry(phi_y) Rx(phi_x), the reference's convention. The angle of
a rotation R is atan2(|axial(R - R^T)| / 2, (trace R - 1) / 2), accurate at small angles
(where acos of the trace is not).

The plant's log against the reference's inverse dynamics: at every row, the applied torque
plus the friction torque on the shaft must equal pm3r_ref_evaluate's tau at the logged phi,
dphi, ddphi (dddphi 0, no wrench) of the plant's machine, within 1e-6 of the motor's peak
torque (the machine file's torque_peak). Rows from a jam on are left out (the held slider
takes a constraint force the rigid model has no term for).
"""

from __future__ import annotations

import csv
import ctypes
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pm3r_hil.can.protocol import NODES, DriveState
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.model.reference import (
    ERR_LEN,
    MAP_EXACT,
    InputStruct,
    OutputStruct,
    ParamsStruct,
    Reference,
)
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run.records import RunRecord

IndexArray = NDArray[np.intp]

PLANT_LOG_HEADER: Final = [
    "t",
    *(f"{q}_{a}" for q in ("phi", "dphi", "ddphi") for a in "xyz"),
    *(f"{q}_{m}" for q in ("theta", "omega", "tau", "tau_friction") for m in "123"),
]
# The plant-log check's tolerance, of each motor's peak torque (machine file torque_peak).
PLANT_DYNAMICS_REL: Final = 1e-6


class PlantLogError(Pm3rHilError, ValueError):
    """A plant log that cannot be read; the message names the file and the problem."""


@dataclass(frozen=True)
class PlantLog:
    """pm3r-plant --log: one row per cycle, SI. (n,) and (n, 3) arrays; motors 1..3 or x, y, z."""

    source: str
    t: FloatArray  # s, the start of the cycle
    phi: FloatArray  # rad
    dphi: FloatArray  # rad/s
    ddphi: FloatArray  # rad/s^2, at t
    theta: FloatArray  # rad, motor angles
    omega: FloatArray  # rad/s
    tau: FloatArray  # N*m applied at the shaft over the cycle, after the limit
    tau_friction: FloatArray  # N*m, friction torque on the shaft

    @property
    def rows(self) -> int:
        return int(self.t.shape[0])


def read_plant_log(path: Path) -> PlantLog:
    """The plant's CSV log, header checked; PlantLogError for anything else."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise PlantLogError(f"{path}: empty")
            if [h.strip() for h in header] != PLANT_LOG_HEADER:
                raise PlantLogError(f"{path}: header is not pm3r-plant's: {','.join(header)}")
            rows = [r for r in reader if r]
    except OSError as exc:
        raise PlantLogError(f"{path}: {exc.strerror or exc}") from exc
    try:
        data = np.array(rows, dtype=np.float64).reshape(-1, len(PLANT_LOG_HEADER))
    except ValueError as exc:
        raise PlantLogError(f"{path}: a row that is not {len(PLANT_LOG_HEADER)} numbers") from exc
    if not np.all(np.isfinite(data)):
        raise PlantLogError(f"{path}: a value that is not finite")
    if data.shape[0] >= 2 and not np.all(np.diff(data[:, 0]) > 0.0):
        raise PlantLogError(f"{path}: times not increasing")
    return plant_log_from_array(str(path), data)


def plant_log_from_array(source: str, data: FloatArray) -> PlantLog:
    """A PlantLog from an (n, 22) array in the log's column order."""

    def cols(first: int) -> FloatArray:
        return np.ascontiguousarray(data[:, first : first + 3])

    return PlantLog(
        source=source,
        t=np.ascontiguousarray(data[:, 0]),
        phi=cols(1),
        dphi=cols(4),
        ddphi=cols(7),
        theta=cols(10),
        omega=cols(13),
        tau=cols(16),
        tau_friction=cols(19),
    )


# --- Orientation ---------------------------------------------------------------------------


def rotations(phi: FloatArray) -> FloatArray:
    """(n, 3, 3): R = Rz(phi_z) Ry(phi_y) Rx(phi_x) of each row of phi (rad)."""
    phi = np.asarray(phi, dtype=np.float64).reshape(-1, 3)
    cx, cy, cz = np.cos(phi[:, 0]), np.cos(phi[:, 1]), np.cos(phi[:, 2])
    sx, sy, sz = np.sin(phi[:, 0]), np.sin(phi[:, 1]), np.sin(phi[:, 2])
    r = np.empty((phi.shape[0], 3, 3))
    r[:, 0, 0] = cz * cy
    r[:, 0, 1] = cz * sy * sx - sz * cx
    r[:, 0, 2] = cz * sy * cx + sz * sx
    r[:, 1, 0] = sz * cy
    r[:, 1, 1] = sz * sy * sx + cz * cx
    r[:, 1, 2] = sz * sy * cx - cz * sx
    r[:, 2, 0] = -sy
    r[:, 2, 1] = cy * sx
    r[:, 2, 2] = cy * cx
    return r


def rotation_angles(r: FloatArray) -> FloatArray:
    """(n,): the angle (rad, 0..pi) of each rotation matrix in r (n, 3, 3)."""
    axial = np.stack(
        (r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]), axis=1
    )
    s = 0.5 * np.linalg.norm(axial, axis=1)
    c = 0.5 * (np.trace(r, axis1=1, axis2=2) - 1.0)
    angles: FloatArray = np.arctan2(s, c)
    return angles


def orientation_error(phi_cmd: FloatArray, phi_true: FloatArray) -> FloatArray:
    """(n,): the angle of R_cmd^T R_true, row by row (rad)."""
    rc, rt = rotations(phi_cmd), rotations(phi_true)
    return rotation_angles(np.einsum("nji,njk->nik", rc, rt))


# --- The run's figures -------------------------------------------------------------------


@dataclass(frozen=True)
class ErrorSeries:
    """One quantity over the run, at the setpoints used."""

    t: FloatArray  # s
    value: FloatArray

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.value**2))) if self.value.size else math.nan

    @property
    def max(self) -> float:
        return float(np.max(np.abs(self.value))) if self.value.size else math.nan

    def since(self, t0: float) -> ErrorSeries:
        """The samples at t >= t0 (s)."""
        keep = self.t >= t0
        return ErrorSeries(self.t[keep], self.value[keep])


@dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop run's figures: report.json's closed_loop and the plots' data."""

    ff: str  # "on" | "off"
    following: dict[int, ErrorSeries]  # node: following error (rad)
    platform: ErrorSeries | None  # orientation error (rad); None without a plant log

    def since(self, t0: float) -> ClosedLoopResult:
        """The same figures over t >= t0 (s) only: after the loop's start transient."""
        return ClosedLoopResult(
            ff=self.ff,
            following={n: s.since(t0) for n, s in self.following.items()},
            platform=self.platform.since(t0) if self.platform is not None else None,
        )

    def document(self) -> dict[str, object]:
        """report.json's closed_loop (NaN, where nothing was measured, as null)."""

        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "ff": self.ff,
            "following_error_rad": {
                "rms": [num(self.following[n].rms) for n in sorted(self.following)],
                "max": [num(self.following[n].max) for n in sorted(self.following)],
            },
            "platform_error_rad": {
                "rms": num(self.platform.rms) if self.platform is not None else None,
                "max": num(self.platform.max) if self.platform is not None else None,
            },
        }


def enabled_setpoints(record: RunRecord) -> list[int]:
    """Setpoints every drive answered in ENABLED (before any fault), in order."""
    out = []
    for k in range(record.sent):
        statuses = [n.status.get(k) for n in record.nodes.values()]
        if all(s is not None and s.state == DriveState.ENABLED for s in statuses):
            out.append(k)
    return out


def following_errors(record: RunRecord, indices: Sequence[int]) -> dict[int, ErrorSeries]:
    """Each drive's following error from its Servo_N at those setpoints (those it sent)."""
    plan = record.plan
    out = {}
    for node, rec in sorted(record.nodes.items()):
        ks = [k for k in indices if k in rec.servo]
        out[node] = ErrorSeries(
            t=np.array([plan.time_us[k] / 1e6 for k in ks]),
            value=np.array([rec.servo[k].following_error for k in ks]),
        )
    return out


def log_rows_at(log: PlantLog, times: FloatArray, cycle_s: float) -> tuple[IndexArray, IndexArray]:
    """(indices into times, log rows) of the times that have a log row within a quarter cycle."""
    if log.rows == 0 or times.size == 0:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    right = np.clip(np.searchsorted(log.t, times), 0, log.rows - 1)
    left = np.clip(right - 1, 0, log.rows - 1)
    nearer = np.where(np.abs(log.t[left] - times) <= np.abs(log.t[right] - times), left, right)
    ok = np.abs(log.t[nearer] - times) <= 0.25 * cycle_s
    return np.flatnonzero(ok), nearer[ok]


def platform_error(
    log: PlantLog, t: FloatArray, phi_cmd: FloatArray, cycle_s: float
) -> ErrorSeries:
    """The orientation error at the setpoint times t (s) with commanded phi_cmd (n, 3)."""
    which, rows = log_rows_at(log, t, cycle_s)
    return ErrorSeries(t=t[which], value=orientation_error(phi_cmd[which], log.phi[rows]))


def closed_loop_result(
    record: RunRecord, phi_cmd: FloatArray, log: PlantLog | None
) -> ClosedLoopResult:
    """The run's closed-loop figures; phi_cmd is the setpoints' phi (plan order, (n, 3))."""
    cl = record.plan.config.closed_loop
    if cl is None:
        raise ValueError("not a closed-loop run")
    ks = enabled_setpoints(record)
    platform = None
    if log is not None:
        t = np.array([record.plan.time_us[k] / 1e6 for k in ks])
        platform = platform_error(log, t, phi_cmd[ks], cl.cycle_us / 1e6)
    return ClosedLoopResult(ff=cl.ff, following=following_errors(record, ks), platform=platform)


# --- The plant's log against the reference ------------------------------------------------


@dataclass(frozen=True)
class DynamicsCheck:
    """tau + tau_friction - tau_model per row and motor, and the tolerance per motor."""

    t: FloatArray  # s, the rows checked
    residual: FloatArray  # N*m, (n, 3)
    limit: FloatArray  # N*m, (3,)
    skipped: int  # rows left out (from a jam on, or where the model has no value)


def model_torques(
    ref: Reference, params: ParamsStruct, phi: FloatArray, dphi: FloatArray, ddphi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(tau (n, 3), ok (n,)): the reference's motor torques at each state (dddphi 0, no
    wrench); ok False where the model has no value there."""
    n = phi.shape[0]
    tau = np.full((n, 3), math.nan)
    ok = np.zeros(n, dtype=bool)
    inp, out = InputStruct(), OutputStruct()
    err = ctypes.create_string_buffer(ERR_LEN)
    evaluate = ref.lib.pm3r_ref_evaluate
    for k in range(n):
        inp.phi[:] = phi[k]
        inp.dphi[:] = dphi[k]
        inp.ddphi[:] = ddphi[k]
        if int(evaluate(params, MAP_EXACT, inp, out, err, ERR_LEN)) == 0:
            tau[k] = out.tau
            ok[k] = True
    return tau, ok


def check_plant_dynamics(
    ref: Reference, params: ParamsStruct, log: PlantLog, until_t: float | None = None
) -> DynamicsCheck:
    """The log's torque balance at every row before until_t (s; None: all rows)."""
    keep = np.ones(log.rows, dtype=bool) if until_t is None else log.t < until_t
    tau_model, ok = model_torques(ref, params, log.phi[keep], log.dphi[keep], log.ddphi[keep])
    applied = log.tau[keep] + log.tau_friction[keep]
    residual = (applied - tau_model)[ok]
    peak = np.array([params.chain[i].torque_peak for i in range(3)])
    return DynamicsCheck(
        t=log.t[keep][ok],
        residual=residual,
        limit=PLANT_DYNAMICS_REL * peak,
        skipped=int(log.rows - np.count_nonzero(ok)),
    )


def jam_time(plant_args: Sequence[str]) -> float | None:
    """The time of a --fault jam:NODE@T among the plant's options, if any (s)."""
    for k, arg in enumerate(plant_args):
        spec = arg.removeprefix("--fault=") if arg.startswith("--fault=") else None
        if spec is None and arg == "--fault" and k + 1 < len(plant_args):
            spec = plant_args[k + 1]
        if spec is not None and spec.startswith("jam:") and "@" in spec:
            try:
                return float(spec.rsplit("@", 1)[1])
            except ValueError:
                return None
    return None


# --- The hold after a fault ----------------------------------------------------------------


@dataclass(frozen=True)
class Hold:
    """The plant's motors after the drives' fault: how far each moved from where it was at
    the fault, and how fast it still turned at the end."""

    t_fault: float  # s
    t_end: float  # s, the log's last row
    drift: tuple[float, float, float]  # rad, max |theta - theta(t_fault)| after the fault
    omega_end: tuple[float, float, float]  # rad/s, |omega| at the last row
    torque_active: tuple[bool, bool, bool]  # a non-zero torque after the fault (the loop holds)

    def document(self) -> dict[str, object]:
        return {
            "t_fault_s": self.t_fault,
            "t_end_s": self.t_end,
            "drift_rad": list(self.drift),
            "omega_end_rad_s": list(self.omega_end),
            "torque_active": list(self.torque_active),
        }


def hold_after(log: PlantLog, t_fault: float) -> Hold | None:
    """The hold seen on the plant from t_fault on; None if the log ends before."""
    after = log.t >= t_fault
    if not np.any(after):
        return None
    first = int(np.argmax(after))
    theta0 = log.theta[first]
    drift = np.max(np.abs(log.theta[first:] - theta0), axis=0)
    active = np.any(log.tau[first:] != 0.0, axis=0)

    def three(a: FloatArray) -> tuple[float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]))

    return Hold(
        t_fault=float(log.t[first]),
        t_end=float(log.t[-1]),
        drift=three(drift),
        omega_end=three(np.abs(log.omega[-1])),
        torque_active=(bool(active[0]), bool(active[1]), bool(active[2])),
    )


# --- Comparison of ff off and on -----------------------------------------------------------


def ratios(off: Mapping[str, object], on: Mapping[str, object]) -> list[float | None]:
    """Per axis, RMS following error with FF over without, from two report closed_loop
    documents (None where either is missing or the one without is 0)."""
    out: list[float | None] = []
    for a, b in zip(_rms(off), _rms(on), strict=True):
        out.append(b / a if a is not None and b is not None and a > 0.0 else None)
    return out


def _rms(doc: Mapping[str, object]) -> list[float | None]:
    fe = doc.get("following_error_rad")
    rms = fe.get("rms") if isinstance(fe, dict) else None
    if not isinstance(rms, list) or len(rms) != len(NODES):
        return [None] * len(NODES)
    return [float(v) if isinstance(v, int | float) else None for v in rms]
