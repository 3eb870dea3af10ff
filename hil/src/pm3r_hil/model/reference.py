"""The reference model (host/, double precision) called through its C ABI with ctypes.

This is the only way the Python side gets expected values: no copy of the model lives here. The
ctypes structures below mirror host/include/pm3r_ref.h field by field (the parameters' are
generated from the machine schema: pm3r_hil.model.params_layout); `Reference` refuses a library
whose `pm3r_ref_sizeof_*` disagree with them, so a change to the header that is not made here
too is an error at load, not garbage at run time; tests/python/test_reference_layout.py holds
them to the header field by field (offset, type and size of each, from the C compiler).

Units and frames are the header's (SI; base frame O-xyz, platform frame O'-uvw). Arrays handed
back are numpy float64, read-only; per-motor arrays hold motors 1..3 in that order (axis -1).
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from pm3r_hil.can.protocol import Wrench
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.locations import LocationError, built
from pm3r_hil.model import params_layout
from pm3r_hil.model.results import FloatArray

IntArray = NDArray[np.int32]

CHAINS: Final = 3
CAUSES: Final = 4  # acceleration, velocity, gravity, external (pm3r_cause)
BODIES: Final = 6  # platform, strut, slider, screw, rotor, external (pm3r_body)
#: The rows of tau_cause and tau_body by name, in the header's order (pm3r_cause, pm3r_body);
#: the same names as the Decomp_N frame's tau_* signals.
CAUSE_NAMES: Final = ("acc", "vel", "grav", "ext")
BODY_NAMES: Final = ("platform", "strut", "slider", "screw", "rotor", "ext")
ERR_LEN: Final = 512  # bytes for the library's error messages

MAP_EXACT: Final = 0  # omega = dphi_z z + dphi_y Rz y + dphi_x Rz Ry x
MAP_PAPER: Final = 1  # the paper's Eq. 2, omega = dphi

#: The header's return codes by number (the guard verdicts are the firmware's pm3r_status).
CODES: Final = params_layout.CODES

#: The parameter structs, generated from the machine schema (tools/machine_schema.py).
ChainStruct = params_layout.ChainStruct
LimitsStruct = params_layout.LimitsStruct
ParamsStruct = params_layout.ParamsStruct

_D3 = ctypes.c_double * 3
_D33 = _D3 * 3
_D32 = (ctypes.c_double * 2) * 3


class InputStruct(ctypes.Structure):
    """pm3r_ref_input."""

    _fields_ = (
        ("phi", _D3),  # rad
        ("dphi", _D3),  # rad/s
        ("ddphi", _D3),  # rad/s^2
        ("dddphi", _D3),  # rad/s^3
        ("force", _D3),  # N, base frame
        ("point", _D3),  # m, platform frame, from O'
        ("moment", _D3),  # N*m, base frame
    )


class OutputStruct(ctypes.Structure):
    """pm3r_ref_output."""

    _fields_ = (
        ("omega", _D3),
        ("alpha", _D3),
        ("jerk", _D3),
        ("q", _D3),  # m
        ("qd", _D3),  # m/s
        ("qdd", _D3),  # m/s^2
        ("qddd", _D3),  # m/s^3
        ("theta", _D3),  # rad at the motors
        ("dtheta", _D3),
        ("ddtheta", _D3),
        ("w", _D33),
        ("strut_euler", _D32),
        ("strut_omega", _D33),
        ("strut_alpha", _D33),
        ("jq", _D33),
        ("inverse_index", ctypes.c_double),
        ("direct_index", ctypes.c_double),
        ("jq_condition", ctypes.c_double),
        ("guard", ctypes.c_int),
        ("tau", _D3),  # N*m at the motor shafts
        ("tau_cause", _D3 * CAUSES),
        ("tau_body", _D3 * BODIES),
        ("power", _D3),  # W
        ("power_cause", _D3 * CAUSES),
        ("power_body", _D3 * BODIES),
        ("kinetic_energy", ctypes.c_double),  # J
        ("potential_energy", ctypes.c_double),  # J
        ("external_power", ctypes.c_double),  # W
    )


ID_PARAMS = 30  # PM3R_REF_ID_PARAMS: the dynamic parameters of the regressor form
ID_CONDITION_MAX = 1000.0  # PM3R_REF_ID_CONDITION_MAX: default refusal bound of a fit


class IdBaseStruct(ctypes.Structure):
    """pm3r_ref_id_base: the base parameters, base_k = sum_j combination[k][j] p_j, k < rank."""

    _fields_ = (
        ("rank", ctypes.c_int),
        ("column", ctypes.c_int * ID_PARAMS),
        ("combination", (ctypes.c_double * ID_PARAMS) * ID_PARAMS),
    )


class IdSampleStruct(ctypes.Structure):
    """pm3r_ref_id_sample: a state (rad, rad/s, rad/s^2) and the motor torques (N*m)."""

    _fields_ = (
        ("phi", ctypes.c_double * 3),
        ("dphi", ctypes.c_double * 3),
        ("ddphi", ctypes.c_double * 3),
        ("tau", ctypes.c_double * 3),
    )


class IdFitStruct(ctypes.Structure):
    """pm3r_ref_id_fit: the two-step WLS result (first base.rank entries of the arrays used)."""

    _fields_ = (
        ("base", IdBaseStruct),
        ("estimate", ctypes.c_double * ID_PARAMS),
        ("std_dev", ctypes.c_double * ID_PARAMS),
        ("nominal", ctypes.c_double * ID_PARAMS),
        ("held", ctypes.c_int * ID_PARAMS),
        ("condition", ctypes.c_double),
        ("residual_rms", ctypes.c_double * 3),
        ("sigma", ctypes.c_double * 3),
        ("samples", ctypes.c_size_t),
    )


class ExcitationOptionsStruct(ctypes.Structure):
    """pm3r_ref_excitation_options (0 or less: the library's default)."""

    _fields_ = (
        ("period", ctypes.c_double),
        ("harmonics", ctypes.c_int),
        ("seed", ctypes.c_ulonglong),
        ("evaluations", ctypes.c_int),
    )


class ReferenceModelError(Pm3rHilError, RuntimeError):
    """A call into the reference failed, or the library cannot be used; carries its code."""

    def __init__(self, code: int, message: str) -> None:
        self.code = code
        super().__init__(message)


def default_library_path() -> Path:
    """$PM3R_REF_LIB if set, else build/host/libpm3r_ref.so of the source tree (`make host`);
    LocationError for an installed package without either."""
    return built("PM3R_REF_LIB", "--ref-lib", ("build/host/libpm3r_ref.so",), "host")


def _array(values: object, shape: tuple[int, ...]) -> FloatArray:
    a = np.array(values, dtype=np.float64).reshape(shape)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Setpoint:
    """An orientation and its first three time derivatives (x, y, z components)."""

    phi: Sequence[float] | FloatArray  # rad, R = Rz(phi_z) Ry(phi_y) Rx(phi_x)
    dphi: Sequence[float] | FloatArray = (0.0, 0.0, 0.0)  # rad/s
    ddphi: Sequence[float] | FloatArray = (0.0, 0.0, 0.0)  # rad/s^2
    dddphi: Sequence[float] | FloatArray = (0.0, 0.0, 0.0)  # rad/s^3


@dataclass(frozen=True)
class Evaluation:
    """The model at one instant (a subset of pm3r_ref_output), motors 1..3 along axis 0."""

    q: FloatArray  # m, (3,)
    qd: FloatArray  # m/s
    qdd: FloatArray  # m/s^2
    qddd: FloatArray  # m/s^3
    theta: FloatArray  # rad at the motors
    dtheta: FloatArray  # rad/s
    tau: FloatArray  # N*m at the motor shafts
    tau_cause: FloatArray  # N*m, (CAUSES, 3)
    power: FloatArray  # W
    inverse_index: float
    direct_index: float
    guard: int  # 0, or the PM3R_REF_ERR_* (= pm3r_status) the firmware guard would give


@dataclass(frozen=True)
class Expected:
    """The reference along a sampled trajectory: the setpoints and what the drives must answer.

    Row k is the instant t[k]; (n, 3) arrays hold x, y, z (setpoints) or motors 1..3 (outputs).
    """

    t: FloatArray  # s, (n,)
    phi: FloatArray  # rad, (n, 3)
    dphi: FloatArray  # rad/s
    ddphi: FloatArray  # rad/s^2
    dddphi: FloatArray  # rad/s^3
    q: FloatArray  # m, (n, 3)
    qd: FloatArray  # m/s
    qdd: FloatArray  # m/s^2
    tau: FloatArray  # N*m
    guard: IntArray  # (n,), 0 or the guard's verdict
    tau_cause: FloatArray  # N*m, (n, CAUSES, 3): rows as CAUSE_NAMES
    tau_body: FloatArray  # N*m, (n, BODIES, 3): rows as BODY_NAMES

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])


class Trajectory:
    """A trajectory of the reference (built-in name or CSV file); `close` frees it."""

    def __init__(self, ref: Reference, handle: ctypes.c_void_p, name: str) -> None:
        self._ref = ref
        self._handle: ctypes.c_void_p | None = handle
        self.name = name

    def _live(self) -> ctypes.c_void_p:
        if self._handle is None:
            raise ReferenceModelError(-22, f"trajectory {self.name!r} was closed")
        return self._handle

    @property
    def duration(self) -> float:
        """s, the trajectory's natural length."""
        return float(self._ref.lib.pm3r_ref_trajectory_duration(self._live()))

    def sample(self, t: float) -> Setpoint:
        """The orientation and its derivatives at t (s)."""
        bufs = [_D3() for _ in range(4)]
        code = int(self._ref.lib.pm3r_ref_trajectory_sample(self._live(), float(t), *bufs))
        if code != 0:
            raise ReferenceModelError(code, f"trajectory {self.name!r}: sample at t = {t} s failed")
        phi, dphi, ddphi, dddphi = (_array(b, (3,)) for b in bufs)
        return Setpoint(phi, dphi, ddphi, dddphi)

    def close(self) -> None:
        if self._handle is not None:
            self._ref.lib.pm3r_ref_trajectory_free(self._handle)
            self._handle = None

    def __enter__(self) -> Trajectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _signatures() -> dict[str, tuple[tuple[Any, ...], Any]]:
    """The argument and return types of every function of pm3r_ref.h this binding calls."""
    ptr, dbl, i, sz = ctypes.POINTER, ctypes.c_double, ctypes.c_int, ctypes.c_size_t
    s, v, params = ctypes.c_char_p, ctypes.c_void_p, ctypes.POINTER(ParamsStruct)
    d3 = ptr(dbl)
    # The calls that can fail: an int status, the message into the buffer (char *, size_t)
    # that ends their arguments.
    fallible: dict[str, tuple[Any, ...]] = {
        "pm3r_ref_params_load": (s, params),
        "pm3r_ref_params_parse": (s, params),
        "pm3r_ref_params_check": (params,),
        "pm3r_ref_evaluate": (params, i, ptr(InputStruct), ptr(OutputStruct)),
        "pm3r_ref_trajectory_new": (s, ptr(v)),
        "pm3r_ref_forward_kinematics": (params, d3, d3, dbl, i, d3, ptr(i)),
        "pm3r_ref_id_regressor": (params, d3, d3, d3, d3),
        "pm3r_ref_id_base_describe": (ptr(IdBaseStruct),),
        "pm3r_ref_id_fit_run": (params, ptr(IdSampleStruct), sz, dbl, ptr(IdFitStruct)),
        "pm3r_ref_id_physical": (params, ptr(IdFitStruct), params, ptr(i)),
        "pm3r_ref_id_write_machine": (s, params, s),
        "pm3r_ref_excitation_new": (params, ptr(ExcitationOptionsStruct), ptr(v), d3),
    }
    table: dict[str, tuple[tuple[Any, ...], Any]] = {
        name: ((*args, s, sz), i) for name, args in fallible.items()
    }
    table.update({f"pm3r_ref_sizeof_{n}": ((), sz) for n in ("params", "input", "output")})
    table.update({f"pm3r_ref_trajectory_{n}": ((i,), s) for n in ("name", "description")})
    table.update(
        {
            "pm3r_ref_trajectory_count": ((), i),
            "pm3r_ref_trajectory_free": ((v,), None),
            "pm3r_ref_trajectory_duration": ((v,), dbl),
            "pm3r_ref_trajectory_sample": ((v, dbl, d3, d3, d3, d3), i),
            "pm3r_ref_id_name": ((i,), s),
            "pm3r_ref_id_vector": ((params, d3), i),
        }
    )
    return table


class Reference:
    """libpm3r_ref.so, loaded and checked: the struct sizes agree with the mirrors above."""

    def __init__(self, path: str | Path | None = None) -> None:
        try:
            self.path = Path(path) if path is not None else default_library_path()
        except LocationError as exc:
            raise ReferenceModelError(-21, str(exc)) from exc
        if not self.path.is_file():
            raise ReferenceModelError(
                -21, f"{self.path}: reference library not found (build it with `make host`)"
            )
        try:
            self.lib = ctypes.CDLL(str(self.path))
        except OSError as exc:
            raise ReferenceModelError(-21, f"{self.path}: cannot load: {exc}") from exc
        self._declare()
        for name, struct in (
            ("params", ParamsStruct),
            ("input", InputStruct),
            ("output", OutputStruct),
        ):
            theirs = int(getattr(self.lib, f"pm3r_ref_sizeof_{name}")())
            ours = ctypes.sizeof(struct)
            if theirs != ours:
                raise ReferenceModelError(
                    -22,
                    f"{self.path}: sizeof(pm3r_ref_{name}) is {theirs} bytes, the ctypes mirror "
                    f"in pm3r_hil/model/reference.py has {ours}: pm3r_ref.h changed, update the "
                    f"mirror",
                )

    def _declare(self) -> None:
        for name, (argtypes, restype) in _signatures().items():
            fn = getattr(self.lib, name)
            fn.argtypes, fn.restype = argtypes, restype

    # -- parameters ---------------------------------------------------------------------------

    def load_params(self, path: str | Path) -> ParamsStruct:
        """A machine parameter file (JSON), checked by the reference; ReferenceModelError if bad."""
        out, err = ParamsStruct(), ctypes.create_string_buffer(ERR_LEN)
        code = int(self.lib.pm3r_ref_params_load(os.fsencode(path), out, err, ERR_LEN))
        if code != 0:
            raise ReferenceModelError(code, f"{path}: {err.value.decode(errors='replace')}")
        return out

    def parse_params(self, text: str) -> ParamsStruct:
        out, err = ParamsStruct(), ctypes.create_string_buffer(ERR_LEN)
        code = int(self.lib.pm3r_ref_params_parse(text.encode(), out, err, ERR_LEN))
        if code != 0:
            raise ReferenceModelError(code, f"parameters: {err.value.decode(errors='replace')}")
        return out

    # -- the model ----------------------------------------------------------------------------

    def evaluate_raw(
        self, params: ParamsStruct, inp: InputStruct, model_map: int = MAP_EXACT
    ) -> OutputStruct:
        """pm3r_ref_evaluate as it is; ReferenceModelError where the model has no value."""
        out, err = OutputStruct(), ctypes.create_string_buffer(ERR_LEN)
        code = int(self.lib.pm3r_ref_evaluate(params, model_map, inp, out, err, ERR_LEN))
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return out

    def evaluate(
        self, params: ParamsStruct, setpoint: Setpoint, *, model_map: int = MAP_EXACT
    ) -> Evaluation:
        """The model at one setpoint, with no external wrench."""
        inp = InputStruct()
        for field in ("phi", "dphi", "ddphi", "dddphi"):
            vec = [float(v) for v in getattr(setpoint, field)]
            if len(vec) != 3:
                raise ReferenceModelError(-22, f"{field} must have 3 components, got {len(vec)}")
            getattr(inp, field)[:] = vec
        out = self.evaluate_raw(params, inp, model_map)
        return Evaluation(
            q=_array(out.q, (3,)),
            qd=_array(out.qd, (3,)),
            qdd=_array(out.qdd, (3,)),
            qddd=_array(out.qddd, (3,)),
            theta=_array(out.theta, (3,)),
            dtheta=_array(out.dtheta, (3,)),
            tau=_array(out.tau, (3,)),
            tau_cause=_array(out.tau_cause, (CAUSES, 3)),
            power=_array(out.power, (3,)),
            inverse_index=float(out.inverse_index),
            direct_index=float(out.direct_index),
            guard=int(out.guard),
        )

    # -- trajectories -------------------------------------------------------------------------

    def trajectory_names(self) -> list[tuple[str, str]]:
        """(name, description) of every built-in trajectory, in the library's order."""
        out = []
        for k in range(int(self.lib.pm3r_ref_trajectory_count())):
            name = self.lib.pm3r_ref_trajectory_name(k)
            text = self.lib.pm3r_ref_trajectory_description(k)
            if name is None:
                break
            out.append((bytes(name).decode(), bytes(text or b"").decode()))
        return out

    def trajectory(self, name_or_path: str | Path) -> Trajectory:
        """A built-in trajectory by name (e.g. "coning", "random_sines:7") or a CSV file."""
        handle, err = ctypes.c_void_p(), ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_trajectory_new(
                os.fsencode(name_or_path), ctypes.byref(handle), err, ERR_LEN
            )
        )
        if code != 0 or not handle.value:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return Trajectory(self, handle, str(name_or_path))

    # -- identification -----------------------------------------------------------------------

    def forward_kinematics(
        self,
        params: ParamsStruct,
        q: Sequence[float] | FloatArray,
        phi_start: Sequence[float] | FloatArray,
        tol: float = 1e-13,
        max_iter: int = 50,
    ) -> FloatArray:
        """phi (rad) of slider positions q (m), Newton from phi_start; error if none."""
        qa, start = (ctypes.c_double * 3)(*q), (ctypes.c_double * 3)(*phi_start)
        phi, its = (ctypes.c_double * 3)(), ctypes.c_int()
        err = ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_forward_kinematics(
                params, qa, start, tol, max_iter, phi, ctypes.byref(its), err, ERR_LEN
            )
        )
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return np.array(phi[:], dtype=np.float64)

    def id_names(self) -> list[str]:
        """The names of the ID_PARAMS dynamic parameters ("platform.Ixx", ...)."""
        return [(self.lib.pm3r_ref_id_name(j) or b"?").decode() for j in range(ID_PARAMS)]

    def id_vector(self, params: ParamsStruct) -> FloatArray:
        """p of a machine (pm3r_ref.h's PM3R_REF_ID_* order)."""
        out = (ctypes.c_double * ID_PARAMS)()
        code = int(self.lib.pm3r_ref_id_vector(params, out))
        if code != 0:
            raise ReferenceModelError(code, "pm3r_ref_id_vector refused the machine")
        return np.array(out[:], dtype=np.float64)

    def id_regressor(
        self,
        params: ParamsStruct,
        phi: Sequence[float] | FloatArray,
        dphi: Sequence[float] | FloatArray,
        ddphi: Sequence[float] | FloatArray,
    ) -> FloatArray:
        """Y (3 x ID_PARAMS) at one state: the motor torques are Y p, friction included."""
        y = (ctypes.c_double * (3 * ID_PARAMS))()
        err = ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_id_regressor(
                params,
                (ctypes.c_double * 3)(*phi),
                (ctypes.c_double * 3)(*dphi),
                (ctypes.c_double * 3)(*ddphi),
                y,
                err,
                ERR_LEN,
            )
        )
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return np.array(y[:], dtype=np.float64).reshape(3, ID_PARAMS)

    def id_describe(self, base: IdBaseStruct) -> list[str]:
        """The base set in words, one base parameter a line."""
        n = int(self.lib.pm3r_ref_id_base_describe(base, None, 0))
        if n < 0:
            raise ReferenceModelError(n, "pm3r_ref_id_base_describe refused the base set")
        buf = ctypes.create_string_buffer(n + 1)
        self.lib.pm3r_ref_id_base_describe(base, buf, n + 1)
        return buf.value.decode(errors="replace").splitlines()

    def id_fit(
        self,
        nominal: ParamsStruct,
        samples: NDArray[np.float64],
        condition_max: float = ID_CONDITION_MAX,
    ) -> IdFitStruct:
        """Two-step WLS of the base parameters from samples (n x 12: phi, dphi, ddphi, tau).

        ReferenceModelError (PM3R_REF_ERR_ARG with the reason) when refused: too few samples, the
        condition number above condition_max, a sample where the model has no value."""
        rows = np.ascontiguousarray(samples, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 12:
            raise ReferenceModelError(-22, f"samples must be n x 12, got {rows.shape}")
        buf = (IdSampleStruct * len(rows)).from_buffer_copy(rows.tobytes())
        out, err = IdFitStruct(), ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_id_fit_run(nominal, buf, len(rows), condition_max, out, err, ERR_LEN)
        )
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return out

    def id_physical(
        self, nominal: ParamsStruct, fit: IdFitStruct
    ) -> tuple[ParamsStruct, list[bool]]:
        """The machine of a fit and which entries of p it identified; ReferenceModelError naming
        the value when it is not physical."""
        out, ident = ParamsStruct(), (ctypes.c_int * ID_PARAMS)()
        err = ctypes.create_string_buffer(ERR_LEN)
        code = int(self.lib.pm3r_ref_id_physical(nominal, fit, out, ident, err, ERR_LEN))
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return out, [bool(v) for v in ident[:]]

    def id_write_machine(
        self, nominal_path: str | Path, machine: ParamsStruct, out_path: str | Path
    ) -> None:
        """The file at nominal_path with machine's dynamic parameters, written to out_path."""
        err = ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_id_write_machine(
                os.fsencode(nominal_path), machine, os.fsencode(out_path), err, ERR_LEN
            )
        )
        if code != 0:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))

    def excitation(
        self,
        params: ParamsStruct,
        period: float = 0.0,
        harmonics: int = 0,
        seed: int = 1,
        evaluations: int = 0,
    ) -> tuple[Trajectory, float]:
        """An excitation trajectory designed for the machine, and its condition number."""
        opt = ExcitationOptionsStruct(period, harmonics, seed, evaluations)
        handle, cond = ctypes.c_void_p(), ctypes.c_double()
        err = ctypes.create_string_buffer(ERR_LEN)
        code = int(
            self.lib.pm3r_ref_excitation_new(
                params, opt, ctypes.byref(handle), ctypes.byref(cond), err, ERR_LEN
            )
        )
        if code != 0 or not handle.value:
            raise ReferenceModelError(code, err.value.decode(errors="replace"))
        return Trajectory(self, handle, "excitation"), float(cond.value)

    def expected(
        self,
        params: ParamsStruct,
        trajectory: Trajectory,
        t: Sequence[float] | FloatArray,
        model_map: int = MAP_EXACT,
        wrench: Wrench | None = None,
    ) -> Expected:
        """The trajectory sampled at the times t (s) and the model evaluated at each: the values
        the drives are checked against. A pose where the model has no value raises.

        wrench: a constant external wrench on the platform at every sample (none: zero)."""
        times = np.array(t, dtype=np.float64).reshape(-1)
        n = times.shape[0]
        cols = {k: np.empty((n, 3)) for k in ("phi", "dphi", "ddphi", "dddphi")}
        bufs = [_D3() for _ in range(4)]
        handle = trajectory._live()
        for k in range(n):
            tk = float(times[k])
            code = int(self.lib.pm3r_ref_trajectory_sample(handle, tk, *bufs))
            if code != 0:
                raise ReferenceModelError(code, f"trajectory {trajectory.name!r}: t = {tk} s")
            for arr, buf in zip(cols.values(), bufs, strict=True):
                arr[k] = buf
        return self.expected_at_setpoints(params, times, model_map=model_map, wrench=wrench, **cols)

    def expected_at_setpoints(  # noqa: PLR0913
        self,
        params: ParamsStruct,
        t: Sequence[float] | FloatArray,
        *,
        phi: FloatArray,
        dphi: FloatArray,
        ddphi: FloatArray,
        dddphi: FloatArray,
        model_map: int = MAP_EXACT,
        wrench: Wrench | None = None,
    ) -> Expected:
        """The model evaluated at given setpoints ((n, 3) arrays, row k at the time t[k] s):
        e.g. the setpoints as a drive decodes them from the compact profile's frames. A pose
        where the model has no value raises."""
        times = np.array(t, dtype=np.float64).reshape(-1)
        n = times.shape[0]
        cols = {
            k: np.array(v, dtype=np.float64).reshape(n, 3)
            for k, v in (("phi", phi), ("dphi", dphi), ("ddphi", ddphi), ("dddphi", dddphi))
        }
        outs = {k: np.empty((n, 3)) for k in ("q", "qd", "qdd", "tau")}
        tau_cause: FloatArray = np.empty((n, CAUSES, 3))
        tau_body: FloatArray = np.empty((n, BODIES, 3))
        guard = np.zeros(n, dtype=np.int32)
        inp, out = InputStruct(), OutputStruct()
        if wrench is not None:
            inp.force[:], inp.point[:], inp.moment[:] = wrench.force, wrench.point, wrench.moment
        err = ctypes.create_string_buffer(ERR_LEN)
        lib = self.lib
        for k in range(n):
            for key, arr in cols.items():
                getattr(inp, key)[:] = [float(v) for v in arr[k]]
            code = int(lib.pm3r_ref_evaluate(params, model_map, inp, out, err, ERR_LEN))
            if code != 0:
                raise ReferenceModelError(
                    code, f"t = {float(times[k])} s: {err.value.decode(errors='replace')}"
                )
            for key, arr in outs.items():
                arr[k] = getattr(out, key)
            guard[k] = int(out.guard)
            tau_cause[k] = out.tau_cause
            tau_body[k] = out.tau_body
        for done in (*cols.values(), *outs.values(), tau_cause, tau_body):
            done.setflags(write=False)
        guard.setflags(write=False)
        times.setflags(write=False)
        return Expected(
            t=times, guard=guard, tau_cause=tau_cause, tau_body=tau_body, **cols, **outs
        )
