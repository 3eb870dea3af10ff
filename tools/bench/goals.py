"""Every goal `make bench` judges a figure against, from its one source, and the judging.

The firmware's goals (instructions per step and per drive cycle, flash, static RAM plus stack,
the fixed-point speed-up) are firmware/targets/CPU/target.mk's, as tools/fw_icount.py,
tools/fw_report.py and tools/fw_targets.py read them. The accuracy tolerances and the
closed-loop goals are pm3r_hil/data/goals.toml's (pm3r_hil.check.goals). The bus goal is
tools/bench_canload.py's. Nothing here types one of their numbers again
(tests/python/test_one_source.py). Judging returns numbers and verdicts (True: met); the words
are render.py's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Final

from bench.common import FW_ICOUNT, FW_REPORT, MISMATCH, TARGET_FOLDERS
from pm3r_hil.check.goals import CLOSED_LOOP, TOLERANCES

# Instructions per step on the Cortex-M targets, by (target, path).
ICOUNT_GOALS: Final[dict[tuple[str, str], float]] = {
    key: float(goal) for key, goal in FW_ICOUNT.GOALS.items()
}
# Flash of the core and its static data plus stack, by target.
FLASH_GOALS: Final[dict[str, int]] = {k: int(v) for k, v in FW_REPORT.FLASH_GOALS.items()}
RAM_GOALS: Final[dict[str, int]] = {k: int(v) for k, v in FW_REPORT.RAM_GOALS.items()}
# The targets with both size goals.
GOAL_TARGETS: Final[tuple[str, ...]] = tuple(t for t in FLASH_GOALS if t in RAM_GOALS)
# Instructions of one whole control cycle of each drive image (interpolation, core fast path,
# servo setpoints, status packing): TARGET_GOALS cycle of its CPU's folder.
DRIVE_CYCLE_GOALS: Final[dict[str, float]] = {
    str(t.drive): float(t.goal("CYCLE"))
    for t in TARGET_FOLDERS.values()
    if t.drive is not None and t.goal("CYCLE") is not None
}

# Accuracy: the rows of tests/support/vectors.h, grouped as the tolerances are:
# group -> (the tolerance that applies, the unit of the error as shown).
ACC_GROUPS: Final = (
    ("q", "q", "m"),
    ("qd", "kin", "of peak qd"),
    ("qdd", "kin", "of peak qdd"),
    ("qddd", "kin", "of peak qddd"),
    ("tau", "tau", "of peak tau"),
    ("tau parts", "tau", "of peak tau"),
    ("power", "power", "of peak tau x peak dtheta"),
)
TOLERANCE: Final = {
    v: {"q": t.q_abs_m, "kin": t.kin_rel, "tau": t.tau_rel} for v, t in TOLERANCES.items()
}
# The closed-loop goals (issue 8): RMS following error with FF over without, every axis.
CL_GOAL: Final = CLOSED_LOOP.ratio
CL_GOAL_MISMATCH: Final = CLOSED_LOOP.ratio_mismatch
CL_STEP_GOAL: Final = CLOSED_LOOP.step_change  # relative change when the step is halved
# The bus runs against closed_loop_sim's (same drive library, same plant): relative, at most.
CL_SIM_AGREEMENT: Final = 0.01
# FF off / FF on after identification, every axis (the table's FF on / FF off inverted).
COMMISSION_GOAL: Final = 1.0 / CLOSED_LOOP.ratio_identified


def acc_group(name: str) -> str | None:
    """The tolerance group of one comparator row (None: not judged, the indices)."""
    if name in ("q", "qd", "qdd", "qddd", "tau"):
        return name
    if name.startswith(("tau_cause", "tau_body")):
        return "tau parts"
    if name.startswith("power"):
        return "power"
    return None


def accuracy(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Worst error per variant, path and quantity over every trajectory, as a fraction of the
    trajectory's own scale (the tolerance's units) and as a fraction of the tolerance."""
    out: dict[str, Any] = {}
    for entry in doc["accuracy"]:
        key = f"{entry['variant']}_{entry['path']}"
        agg = out.setdefault(
            key,
            {
                "variant": entry["variant"],
                "path": entry["path"],
                "status_mismatch": 0,
                "groups": {},
            },
        )
        agg["status_mismatch"] += entry["status_mismatch"]
        tol = dict(TOLERANCE[entry["variant"]])
        tol["power"] = tol["tau"] + tol["kin"]
        for row in entry["rows"]:
            group = acc_group(row["name"])
            if group is None or not row["judged"]:
                continue
            unit = next(u for g, _, u in ACC_GROUPS if g == group)
            scale = tol[next(t for g, t, _ in ACC_GROUPS if g == group)]
            bound = row["bound"]
            ratio = row["worst"] / bound if bound > 0 else (math.inf if row["worst"] else 0.0)
            g = agg["groups"].get(group)
            if g is None or ratio > g["ratio"]:
                agg["groups"][group] = {
                    "worst": ratio * scale,
                    "tolerance": scale,
                    "ratio": ratio,
                    "unit": unit,
                    "row": row["name"],
                    "trajectory": entry["trajectory"],
                    "abs": row["worst"],
                    "abs_unit": row["unit"],
                    "abs_bound": bound,
                }
    for agg in out.values():
        agg["passed"] = agg["status_mismatch"] == 0 and all(
            g["ratio"] <= 1.0 for g in agg["groups"].values()
        )
    return out


def ff_ratio_goal(plant: str) -> float:
    """The goal of the RMS following error with FF over without on a plant (file name)."""
    return CL_GOAL_MISMATCH if plant == MISMATCH.name else CL_GOAL


def ff_ratio_met(ratio: Sequence[float | None], goal: float) -> bool:
    """Every axis measured and at or under the goal."""
    return all(x is not None and x <= goal for x in ratio)


def step_change_met(change: Sequence[float | None]) -> bool:
    """Every axis's ratio moved by less than the goal when the plant's step was halved."""
    return all(x is not None and x < CL_STEP_GOAL for x in change)


def sim_agrees(deviations: Sequence[float | None]) -> bool:
    """Every RMS following error of the bus run within CL_SIM_AGREEMENT of closed_loop_sim's."""
    worst = max((d for d in deviations if d is not None), default=None)
    return worst is not None and None not in deviations and worst <= CL_SIM_AGREEMENT
