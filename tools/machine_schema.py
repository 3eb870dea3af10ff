"""The machine parameters: the one list every other one is generated from or checked against.

Each row is one field of the reference's pm3r_ref_params (host/include/pm3r_params.h), in its
order: where it stands in the JSON file, the rule its value obeys, its unit, whether the drive
carries it (pm3r_machine, firmware/include/pm3r/pm3r_machine.h) and, for the fields the cores
use, the Q format kind of the fixed-point core (pm3r_core_q31.h). tools/gen_params.py writes
from it the C structs, the X-macro lists the drive's conversions run over, the parser's table
and the Python ctypes mirror; adding a field is one row here, `make params-gen`, and the
field in the cores' structs (the compiler names any that is missing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final


@dataclass(frozen=True)
class Field:
    group: str  # "params" (top level), "chain" (one per chain), "limits"
    name: str  # the C member, alike in every struct
    count: int  # 1, 3 (a vector) or 9 (a 3x3 matrix, row-major)
    json: str  # its place in the file, dotted from the group's object; "[k]" an array slot
    rule: str  # "number", "positive", "non_negative" (each component checked alike)
    unit: str
    doc: str
    drive: bool  # carried by the drive's pm3r_machine
    q31: str | None = None  # the core's Q format kind (PM3R_QF_<q31>); None: not a core field


FIELDS: Final = (
    Field("params", "h", 3, "platform.center", "number", "m", "base frame: O'", True, "LEN"),
    Field(
        "params",
        "platform_mass",
        1,
        "platform.mass",
        "positive",
        "kg",
        "its centre is fixed: enters K and U only as constants",
        False,
    ),
    Field(
        "params",
        "platform_inertia",
        9,
        "platform.inertia",
        "number",
        "kg*m^2",
        "platform frame, about O'",
        True,
        "INERTIA",
    ),
    Field("params", "gravity", 3, "gravity", "number", "m/s^2", "base frame", True, "ACC"),
    Field("params", "home", 3, "home", "number", "rad", "home orientation phi", False),
    Field("chain", "a", 3, "a", "number", "m", "platform frame: A_i relative to O'", True, "LEN"),
    Field("chain", "b", 3, "b", "number", "m", "base frame: origin of slider travel", True, "LEN"),
    Field("chain", "d", 3, "d", "number", "m", "base frame: C_i from the screw axis", True, "LEN"),
    Field("chain", "e", 3, "e", "number", "1", "base frame: slider direction (unit)", True, "UNIT"),
    Field("chain", "strut_length", 1, "strut.length", "positive", "m", "C_i to A_i", True, "LEN"),
    Field("chain", "strut_mass", 1, "strut.mass", "positive", "kg", "", True, "MASS"),
    Field("chain", "strut_com", 1, "strut.com", "positive", "m", "from C_i", True, "LEN"),
    Field(
        "chain",
        "strut_inertia_t",
        1,
        "strut.inertia_transverse",
        "positive",
        "kg*m^2",
        "transverse, about the strut's centre",
        True,
        "INERTIA",
    ),
    Field(
        "chain",
        "strut_inertia_a",
        1,
        "strut.inertia_axial",
        "positive",
        "kg*m^2",
        "axial",
        True,
        "INERTIA",
    ),
    Field("chain", "slider_mass", 1, "slider.mass", "positive", "kg", "", True, "MASS"),
    Field("chain", "lead", 1, "screw.lead", "positive", "m/rev", "", True, "LEN"),
    Field("chain", "screw_inertia", 1, "screw.inertia", "positive", "kg*m^2", "", True, "INERTIA"),
    Field(
        "chain",
        "rotor_inertia",
        1,
        "motor.rotor_inertia",
        "positive",
        "kg*m^2",
        "rotor with coupler",
        True,
        "INERTIA",
    ),
    Field("chain", "stroke_min", 1, "slider.stroke[0]", "number", "m", "least q_i", True, "LEN"),
    Field("chain", "stroke_max", 1, "slider.stroke[1]", "number", "m", "greatest q_i", True, "LEN"),
    Field(
        "chain",
        "torque_continuous",
        1,
        "motor.torque_continuous",
        "positive",
        "N*m",
        "motor rating (reported against, never enforced)",
        False,
    ),
    Field(
        "chain",
        "torque_peak",
        1,
        "motor.torque_peak",
        "positive",
        "N*m",
        "the motor's limit (the plant and the servo clamp to it)",
        True,
    ),
    Field(
        "chain",
        "friction_coulomb",
        1,
        "friction.coulomb",
        "non_negative",
        "N*m",
        "at the motor shaft (see pm3r_ref_chain)",
        True,
    ),
    Field(
        "chain", "friction_viscous", 1, "friction.viscous", "non_negative", "N*m*s/rad", "", True
    ),
    Field(
        "chain",
        "friction_omega_s",
        1,
        "friction.smoothing_speed",
        "positive",
        "rad/s",
        "the speed below which Coulomb friction is smoothed",
        True,
    ),
    Field(
        "limits",
        "inverse_index_min",
        1,
        "inverse_index_min",
        "positive",
        "1",
        "guard: refuse below",
        True,
        "UNIT",
    ),
    Field(
        "limits",
        "direct_index_min",
        1,
        "direct_index_min",
        "positive",
        "1",
        "guard: refuse below",
        True,
        "UNIT",
    ),
    Field("limits", "phi_max", 1, "phi_max", "positive", "rad", "per component", True, "ANGLE"),
    Field("limits", "dphi_max", 1, "dphi_max", "positive", "rad/s", "", True, "RATE"),
    Field("limits", "ddphi_max", 1, "ddphi_max", "positive", "rad/s^2", "", True, "ANGACC"),
    Field("limits", "dddphi_max", 1, "dddphi_max", "positive", "rad/s^3", "", True, "ANGJERK"),
    Field("limits", "force_max", 1, "force_max", "positive", "N", "per component", True, "FORCE"),
    Field(
        "limits", "moment_max", 1, "moment_max", "positive", "N*m", "per component", True, "MOMENT"
    ),
    Field("limits", "point_max", 1, "point_max", "positive", "m", "per component", True, "LEN"),
)

#: Optional top-level keys that no struct holds.
OPTIONAL_TOP: Final = ("description",)
#: Top-level keys in the file's order, with the objects the groups live in.
CHAINS_KEY: Final = "chains"
LIMITS_KEY: Final = "limits"
CHAINS: Final = 3


@dataclass(frozen=True)
class Gain:
    """A servo gain the parameter service reads and writes by index (after the machine's
    fields): a member of pm3r_drive_config and pm3r_servo_params, checked by the servo's own
    rules (pm3r_servo_params_ok) as a whole."""

    name: str
    rule: str
    unit: str
    doc: str
    default: float  # pm3r_drive_config_default's (test_drive_param.c holds them together)


GAINS: Final = (
    Gain("kp", "positive", "1/s", "position loop gain: (0, pi fv]", 50.0),
    Gain("fv", "positive", "Hz", "velocity loop crossover: fv T <= 1/4", 100.0),
    Gain("fi", "non_negative", "Hz", "integral corner: [0, fv / 2]", 20.0),
    Gain("following_error_max", "positive", "rad", "fault threshold: (0, 256]", 1.0),
)


def group(name: str) -> tuple[Field, ...]:
    return tuple(f for f in FIELDS if f.group == name)
