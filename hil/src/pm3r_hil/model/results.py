"""Readers for the output of `pm3r-ref simulate`: the results CSV and the energy summary JSON.

The results CSV has one header row of column names and one row per sample, in SI units: time in s,
orientation phi (docs/model.md: R = Rz(phi_z) Ry(phi_y) Rx(phi_x)) in rad, slider travel q_i in m,
its derivatives, motor torques in N*m at the motor shafts, powers in W. Columns are found by name;
columns this module does not know are kept in `Results.columns` and otherwise ignored. Motors are
numbered 1..3 in the file and indexed 0..2 in the arrays (axis 1 of every (n, 3) array). A table
the guard stopped ends with one line "# stopped: t = T s: REASON" after its last row
(`Results.stopped`).

Both readers check everything before returning and raise `ResultsFormatError`, whose message names
the file and the offending column, row or key. They never modify their input.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pm3r_hil.errors import Pm3rHilError

FloatArray = NDArray[np.float64]

MOTORS: Final = (1, 2, 3)
#: How `pm3r-ref simulate` ends a table the guard stopped: this, then "t = T s: REASON".
STOPPED_MARK: Final = "# stopped:"
#: Torque and power components by cause (docs/model.md, "Decomposition"): their sum is the total.
CAUSES: Final = ("acc", "vel", "grav", "ext")
#: Torque components by body. The external force's share equals the cause "ext", so the file has
#: one column for it (tau_ext_i); `Results.tau_body_with_external` adds it back to this set.
BODIES: Final = ("platform", "strut", "slider", "screw", "rotor")


def motor_columns(prefix: str) -> tuple[str, ...]:
    """The three per-motor column names for a quantity, e.g. q -> (q_1, q_2, q_3)."""
    return tuple(f"{prefix}_{i}" for i in MOTORS)


REQUIRED_COLUMNS: Final[tuple[str, ...]] = (
    "t",
    "phi_x",
    "phi_y",
    "phi_z",
    *motor_columns("q"),
    *motor_columns("qd"),
    *motor_columns("qdd"),
    *motor_columns("qddd"),
    *motor_columns("tau"),
    *(name for cause in CAUSES for name in motor_columns(f"tau_{cause}")),
    *(name for body in BODIES for name in motor_columns(f"tau_{body}")),
    *motor_columns("P"),
    *(name for cause in CAUSES for name in motor_columns(f"P_{cause}")),
    "inverse_index",
    "direct_index",
)


class ResultsFormatError(Pm3rHilError, ValueError):
    """A results CSV or energy summary that cannot be used; the message says where and why."""


@dataclass(frozen=True)
class Results:
    """One simulation run. Every array is read-only; (n, 3) arrays hold motors 1..3 in columns."""

    source: Path
    t: FloatArray  # s, (n,), strictly increasing
    phi: FloatArray  # rad, (n, 3): phi_x, phi_y, phi_z
    q: FloatArray  # m, slider travel along e_i
    qd: FloatArray  # m/s
    qdd: FloatArray  # m/s^2
    qddd: FloatArray  # m/s^3
    tau: FloatArray  # N*m, total motor torque
    tau_cause: Mapping[str, FloatArray]  # N*m, keys CAUSES
    tau_body: Mapping[str, FloatArray]  # N*m, keys BODIES
    power: FloatArray  # W, tau_i * dtheta_i
    power_cause: Mapping[str, FloatArray]  # W, keys CAUSES
    inverse_index: FloatArray  # dimensionless, (n,): min_i w_i.e_i
    direct_index: FloatArray  # dimensionless, (n,): normalised |det| of the direct Jacobian
    columns: Mapping[str, FloatArray]  # every column of the file by name, known or not
    # Where the guard stopped the run, from the table's final "# stopped: ..." line: "t = T s:
    # REASON"; None for a run that went to its end.
    stopped: str | None = None

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def tau_body_with_external(self) -> Mapping[str, FloatArray]:
        """Torque by body including the external force ("ext"), so that the parts sum to tau."""
        return MappingProxyType({**self.tau_body, "ext": self.tau_cause["ext"]})


@dataclass(frozen=True)
class MotorEnergy:
    """One motor's figures over the whole trajectory, as the reference model computed them."""

    motor: int  # 1..3
    work: float  # J, net: integral of P dt (regeneration counted as negative work)
    work_no_regen: float  # J, integral of max(P, 0) dt
    tau_peak: float  # N*m, max |tau|
    tau_rms: float  # N*m, time-weighted RMS
    power_peak: float  # W, max |P|
    # The motor's ratings, when the summary carries them (pm3r-ref writes both); never enforced.
    torque_peak_rated: float | None = None  # N*m
    torque_continuous_rated: float | None = None  # N*m


@dataclass(frozen=True)
class EnergySummary:
    source: Path
    motors: tuple[MotorEnergy, MotorEnergy, MotorEnergy]  # motors 1, 2, 3 in that order
    trajectory: str
    duration: float  # s
    quadrature: str  # e.g. "trapezoid"


@dataclass(frozen=True)
class GuardLimits:
    """The singularity guard's thresholds from a machine parameter file (its "limits" object,
    as pm3r_ref_limits), dimensionless: the guard refuses a pose whose index is below them."""

    source: Path
    inverse_index_min: float
    direct_index_min: float


def _read_only(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def read_results(path: str | Path) -> Results:
    """Reads and checks a results CSV (see the module docstring for its form)."""
    src = Path(path)
    try:
        with src.open(newline="", encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise ResultsFormatError(f"{src}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ResultsFormatError(f"{src}: not a UTF-8 text file") from exc

    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise ResultsFormatError(f"{src}: empty file, expected a header row of column names")
    header = [name.strip() for name in next(csv.reader([lines[0]]))]
    if any(not name for name in header):
        raise ResultsFormatError(f"{src}: header row has an empty column name")
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise ResultsFormatError(f"{src}: column '{name}' appears twice in the header")
        seen.add(name)
    missing = [name for name in REQUIRED_COLUMNS if name not in seen]
    if missing:
        shown = ", ".join(f"'{m}'" for m in missing[:8])
        more = f" and {len(missing) - 8} more" if len(missing) > 8 else ""
        raise ResultsFormatError(
            f"{src}: missing column{'s' if len(missing) > 1 else ''} {shown}{more} "
            f"(the header has {len(header)} columns)"
        )

    body = [line for line in lines[1:] if line.strip()]
    stopped = None
    if body and body[-1].startswith(STOPPED_MARK):
        stopped = body.pop()[len(STOPPED_MARK) :].strip()
    if len(body) < 2:
        raise ResultsFormatError(f"{src}: {len(body)} data rows, at least 2 are needed")
    data = _parse_rows(src, header, body)

    for j, name in enumerate(header):
        bad = np.flatnonzero(~np.isfinite(data[:, j]))
        if bad.size:
            raise ResultsFormatError(
                f"{src}: data row {int(bad[0]) + 1} (line {int(bad[0]) + 2}): column '{name}' "
                f"is not finite ({data[bad[0], j]!r})"
            )

    col = {name: _read_only(np.ascontiguousarray(data[:, j])) for j, name in enumerate(header)}
    t = col["t"]
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        k = int(bad[0])
        raise ResultsFormatError(
            f"{src}: column 't' must increase strictly: data row {k + 2} (line {k + 3}) has "
            f"t = {t[k + 1]!r} after t = {t[k]!r}"
        )

    def motors(prefix: str) -> FloatArray:
        return _read_only(np.column_stack([col[c] for c in motor_columns(prefix)]))

    return Results(
        source=src,
        t=t,
        phi=_read_only(np.column_stack([col["phi_x"], col["phi_y"], col["phi_z"]])),
        q=motors("q"),
        qd=motors("qd"),
        qdd=motors("qdd"),
        qddd=motors("qddd"),
        tau=motors("tau"),
        tau_cause=MappingProxyType({c: motors(f"tau_{c}") for c in CAUSES}),
        tau_body=MappingProxyType({b: motors(f"tau_{b}") for b in BODIES}),
        power=motors("P"),
        power_cause=MappingProxyType({c: motors(f"P_{c}") for c in CAUSES}),
        inverse_index=col["inverse_index"],
        direct_index=col["direct_index"],
        columns=MappingProxyType(col),
        stopped=stopped,
    )


def _parse_rows(src: Path, header: list[str], body: list[str]) -> FloatArray:
    """Parses the data rows into an (n, columns) array, naming the first bad field on failure."""
    try:
        # numpy's C parser first (a long run has 10^5 rows); on any failure the slow path below
        # finds the first bad row and field, to name them.
        fast = np.loadtxt(body, delimiter=",", dtype=np.float64, ndmin=2, comments=None)
        if fast.shape == (len(body), len(header)):
            return fast
    except ValueError:
        pass
    data = np.empty((len(body), len(header)), dtype=np.float64)
    for k, row in enumerate(csv.reader(body)):
        if len(row) != len(header):
            raise ResultsFormatError(
                f"{src}: data row {k + 1} has {len(row)} fields, the header has {len(header)}"
            )
        try:
            data[k, :] = [float(field) for field in row]
        except ValueError:
            for j, field in enumerate(row):
                try:
                    float(field)
                except ValueError:
                    raise ResultsFormatError(
                        f"{src}: data row {k + 1}: column '{header[j]}' is not a number "
                        f"({field.strip()!r})"
                    ) from None
            raise  # some field failed above, so this line is never reached
    return data


def _number(src: Path, where: str, value: object) -> float:
    # bool is an int in Python; true/false in the JSON is a mistake, not 1/0.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ResultsFormatError(f"{src}: {where} must be a number, got {json.dumps(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise ResultsFormatError(f"{src}: {where} is not finite")
    return x


def _field(src: Path, obj: Mapping[str, object], key: str, where: str) -> object:
    if key not in obj:
        raise ResultsFormatError(f"{src}: {where} has no key '{key}'")
    return obj[key]


_MOTOR_KEYS: Final = (
    ("work_J", "work"),
    ("work_no_regen_J", "work_no_regen"),
    ("tau_peak_Nm", "tau_peak"),
    ("tau_rms_Nm", "tau_rms"),
    ("power_peak_W", "power_peak"),
)
_MOTOR_RATING_KEYS: Final = (
    ("torque_peak_rated_Nm", "torque_peak_rated"),
    ("torque_continuous_rated_Nm", "torque_continuous_rated"),
)


def read_summary(path: str | Path) -> EnergySummary:
    """Reads and checks the energy summary JSON of `pm3r-ref simulate --summary`.

    Form: {"motors": [{"motor": 1, "work_J": .., "work_no_regen_J": .., "tau_peak_Nm": ..,
    "tau_rms_Nm": .., "power_peak_W": ..}, ... for motors 1..3], "trajectory": "coning",
    "duration_s": .., "quadrature": "trapezoid"}; each motor may also have
    "torque_peak_rated_Nm" and "torque_continuous_rated_Nm". Other keys are ignored.
    """
    src = Path(path)
    doc = _load_json_object(src)
    duration = _number(src, "'duration_s'", _field(src, doc, "duration_s", "the summary"))
    if duration <= 0.0:
        raise ResultsFormatError(f"{src}: 'duration_s' must be positive, got {duration!r}")
    return EnergySummary(
        source=src,
        motors=_read_motors(src, _field(src, doc, "motors", "the summary")),
        trajectory=_text(src, doc, "trajectory"),
        duration=duration,
        quadrature=_text(src, doc, "quadrature"),
    )


def _load_json_object(src: Path) -> dict[str, object]:
    try:
        doc: object = json.loads(src.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ResultsFormatError(f"{src}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ResultsFormatError(f"{src}: not a UTF-8 text file") from exc
    except json.JSONDecodeError as exc:
        raise ResultsFormatError(
            f"{src}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
        ) from exc
    if not isinstance(doc, dict):
        raise ResultsFormatError(f"{src}: the top level must be a JSON object")
    return doc


def _text(src: Path, doc: Mapping[str, object], key: str) -> str:
    value = _field(src, doc, key, "the summary")
    if not isinstance(value, str) or not value:
        raise ResultsFormatError(f"{src}: '{key}' must be a non-empty string")
    return value


def _read_motors(src: Path, raw: object) -> tuple[MotorEnergy, MotorEnergy, MotorEnergy]:
    if not isinstance(raw, list) or len(raw) != len(MOTORS):
        raise ResultsFormatError(f"{src}: 'motors' must be a list of {len(MOTORS)} objects")
    by_number: dict[int, MotorEnergy] = {}
    for k, entry in enumerate(raw):
        where = f"motors[{k}]"
        if not isinstance(entry, dict):
            raise ResultsFormatError(f"{src}: {where} must be an object")
        number = _field(src, entry, "motor", where)
        if isinstance(number, bool) or not isinstance(number, int) or number not in MOTORS:
            raise ResultsFormatError(
                f"{src}: {where}.motor must be one of 1, 2, 3, got {json.dumps(number)}"
            )
        if number in by_number:
            raise ResultsFormatError(f"{src}: motor {number} appears twice in 'motors'")
        values = {
            attr: _number(src, f"{where}.{key}", _field(src, entry, key, where))
            for key, attr in _MOTOR_KEYS
        }
        ratings = {
            attr: _number(src, f"{where}.{key}", entry[key])
            for key, attr in _MOTOR_RATING_KEYS
            if key in entry
        }
        by_number[number] = MotorEnergy(motor=number, **values, **ratings)
    # Three distinct numbers out of 1..3: each motor is there exactly once.
    return by_number[1], by_number[2], by_number[3]


def read_guard_limits(path: str | Path) -> GuardLimits:
    """The guard thresholds of a machine parameter file (host/params/*.json): its "limits" object's
    "inverse_index_min" and "direct_index_min". Nothing else of the file is read or checked here:
    the reference model checks it whole."""
    src = Path(path)
    doc = _load_json_object(src)
    limits = _field(src, doc, "limits", "the parameter file")
    if not isinstance(limits, dict):
        raise ResultsFormatError(f"{src}: 'limits' must be an object")
    inverse_min, direct_min = (
        _number(src, f"limits.{key}", _field(src, limits, key, "'limits'"))
        for key in ("inverse_index_min", "direct_index_min")
    )
    return GuardLimits(source=src, inverse_index_min=inverse_min, direct_index_min=direct_min)
