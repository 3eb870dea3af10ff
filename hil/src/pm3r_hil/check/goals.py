"""The tolerances and goals, from their one table (pm3r_hil/data/goals.toml, package data).

The C comparator reads the same table through build/gen/pm3r_goals.h (tools/gen_goals.py),
the bridge's checker and compare command and `make bench` through this module; none types a
number of it again (tests/python/test_one_source.py). The table's comments say what each
number means and why it is what it is.
"""

from __future__ import annotations

import importlib.resources
import tomllib
from dataclasses import dataclass, fields
from typing import Any, Final, TypeVar

TABLE_NAME: Final = "goals.toml"
_T = TypeVar("_T")


@dataclass(frozen=True)
class Tolerance:
    """One core variant's accuracy against the reference and its comparator's guard band
    (goals.toml's [tolerance.VARIANT])."""

    q_abs_m: float  # m
    kin_rel: float  # of the peak |qd|, |qdd|, |qddd|
    tau_rel: float  # of the peak |tau|
    band_q_m: float  # m
    band_index: float
    band_input_rel: float


@dataclass(frozen=True)
class ClosedLoopGoals:
    """goals.toml's [closed_loop]: RMS following error with the feedforward over without."""

    ratio: float  # every axis, the exact plant
    ratio_mismatch: float  # every axis, the mismatched plant
    ratio_identified: float  # every axis, that plant with the identified machine in the drives
    step_change: float  # relative change of a ratio when the plant's step is halved


def read_table(text: str) -> tuple[dict[str, Tolerance], ClosedLoopGoals]:
    """The table from goals.toml's text; a missing, extra or non-positive entry is a
    ValueError that names it."""
    doc = tomllib.loads(text)
    tol = doc.get("tolerance")
    if not isinstance(tol, dict) or not tol:
        raise ValueError(f"{TABLE_NAME}: no [tolerance.VARIANT] table")
    tolerances = {str(v): _record(Tolerance, f"tolerance.{v}", entry) for v, entry in tol.items()}
    return tolerances, _record(ClosedLoopGoals, "closed_loop", doc.get("closed_loop"))


def _record(cls: type[_T], where: str, entry: object) -> _T:
    if not isinstance(entry, dict):
        raise ValueError(f"{TABLE_NAME}: no [{where}] table")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    if set(entry) != set(names):
        raise ValueError(f"{TABLE_NAME}: [{where}] has {sorted(entry)}, wants {sorted(names)}")
    values: dict[str, Any] = {}
    for name in names:
        v = entry[name]
        if not (isinstance(v, float) and v > 0.0):
            raise ValueError(f"{TABLE_NAME}: [{where}] {name} = {v!r} is not a positive float")
        values[name] = v
    return cls(**values)


def table_text() -> str:
    return (importlib.resources.files("pm3r_hil") / "data" / TABLE_NAME).read_text()


_TABLE: Final = read_table(table_text())
TOLERANCES: Final = _TABLE[0]  # by variant name ("f32", "q31")
CLOSED_LOOP: Final = _TABLE[1]
