#!/usr/bin/env python3
"""A model-mismatched machine: the base machine file with every mass and inertia scaled by up to
10 % and every friction coefficient by 30 %, deterministically (no random numbers: the same
base gives the same file byte for byte).

It is the plant's machine for the closed-loop goal with model error: the drives keep the base
machine, the plant runs this one, and the RMS following error with feedforward must stay within
1/4 of that without (docs/closed_loop.md).

What is scaled (the factor of each quantity in order, cycling through MASS_FACTORS):
  platform.mass, platform.inertia (the whole matrix, so it stays positive definite), and per
  chain strut.mass, strut.inertia_transverse, strut.inertia_axial, slider.mass, screw.inertia,
  motor.rotor_inertia;
  per chain friction.coulomb and friction.viscous by FRICTION_FACTORS (chain by chain,
  alternating); friction.smoothing_speed is a model choice, not a property, and stays.
Geometry, gravity, motor ratings and limits stay as they are: the mismatch is in what the
drives' feedforward assumes about the loads, not in what the position loop measures.

With --spread M,F the mass factors' deviations are scaled to at most M and the friction
factors' to F (default 0.10,0.30): `--spread 0.2,0.2` makes host/params/ident_true.json, the
plant of the identification goal (masses, inertias and friction up to 20 % off;
docs/identification.md).

Usage: tools/gen_mismatch.py [--base FILE] [--out FILE] [--check FILE] [--spread M,F]
  --check FILE  exit 1 unless FILE is what this would write (the committed copy is current)
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

TOP: Final = Path(__file__).resolve().parents[1]
BASE: Final = TOP / "host" / "params" / "default.json"
# Each within +-10 %, both signs, the extremes included.
MASS_FACTORS: Final = (1.10, 0.90, 1.07, 0.93, 1.04, 0.96, 1.10, 0.90)
# Coulomb and viscous of chain i: FRICTION_FACTORS[i % 2] and the other one.
FRICTION_FACTORS: Final = (1.30, 0.70)
CHAIN_MASS_KEYS: Final = (
    ("strut", "mass"),
    ("strut", "inertia_transverse"),
    ("strut", "inertia_axial"),
    ("slider", "mass"),
    ("screw", "inertia"),
    ("motor", "rotor_inertia"),
)


MASS_SPREAD: Final = 0.10  # the largest |factor - 1| of MASS_FACTORS
FRICTION_SPREAD: Final = 0.30  # that of FRICTION_FACTORS


def _spread(factor: float, spread: float, of: float) -> float:
    """factor with its deviation from 1 rescaled from `of` to `spread`."""
    return float(f"{1.0 + (factor - 1.0) * spread / of:.12g}")


class _Factors:
    def __init__(self, spread: float) -> None:
        self.k = 0
        self.spread = spread

    def next(self) -> float:
        f = MASS_FACTORS[self.k % len(MASS_FACTORS)]
        self.k += 1
        return _spread(f, self.spread, MASS_SPREAD)


def _scaled(value: Any, factor: float) -> Any:
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    if isinstance(value, int | float) and not isinstance(value, bool):
        # Rounded to 12 significant digits: the file reads as the intended factor.
        return float(f"{float(value) * factor:.12g}")
    raise ValueError(f"not a number or a list of numbers: {value!r}")


def mismatched(
    base: dict[str, Any], mass_spread: float = MASS_SPREAD, friction_spread: float = FRICTION_SPREAD
) -> dict[str, Any]:
    """The base machine with its masses, inertias and friction perturbed (a new document)."""
    doc: dict[str, Any] = json.loads(json.dumps(base))
    factors = _Factors(mass_spread)
    if (mass_spread, friction_spread) == (MASS_SPREAD, FRICTION_SPREAD):
        doc["description"] = (
            "pm3r model-mismatch machine (tools/gen_mismatch.py): the base machine with masses "
            "and inertias scaled by up to 10 % and friction by 30 %, for the closed-loop goal "
            "with model error"
        )
    else:
        doc["description"] = (
            f"pm3r model-mismatch machine (tools/gen_mismatch.py --spread "
            f"{mass_spread:g},{friction_spread:g}): the base machine with masses and inertias "
            f"scaled by up to {100 * mass_spread:g} % and friction by {100 * friction_spread:g} %"
        )
    platform = doc["platform"]
    platform["mass"] = _scaled(platform["mass"], factors.next())
    platform["inertia"] = _scaled(platform["inertia"], factors.next())
    for i, chain in enumerate(doc["chains"]):
        for group, key in CHAIN_MASS_KEYS:
            chain[group][key] = _scaled(chain[group][key], factors.next())
        friction = chain.get("friction")
        if isinstance(friction, dict):
            f_c = _spread(FRICTION_FACTORS[i % 2], friction_spread, FRICTION_SPREAD)
            f_v = _spread(FRICTION_FACTORS[(i + 1) % 2], friction_spread, FRICTION_SPREAD)
            friction["coulomb"] = _scaled(friction["coulomb"], f_c)
            friction["viscous"] = _scaled(friction["viscous"], f_v)
    return doc


def render(doc: dict[str, Any]) -> str:
    """JSON, two-space indented, with every list of numbers (and of such lists) on one line,
    as the base file is written."""
    text = json.dumps(doc, indent=2)
    # Innermost lists of numbers first, then the lists of those (the inertia matrix).
    number_list = re.compile(r"\[\s*(-?[0-9.eE+-]+(?:,\s*-?[0-9.eE+-]+)*)\s*\]")
    text = number_list.sub(lambda m: "[" + re.sub(r",\s*", ", ", m.group(1)) + "]", text)
    list_of_lists = re.compile(r"\[\s*(\[[^\[\]]*\](?:,\s*\[[^\[\]]*\])*)\s*\]")
    text = list_of_lists.sub(lambda m: "[" + re.sub(r"\],\s*\[", "], [", m.group(1)) + "]", text)
    return text + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, default=BASE, help="the drives' machine (default.json)")
    ap.add_argument("--out", type=Path, help="where to write (default: stdout)")
    ap.add_argument("--check", type=Path, help="exit 1 unless this file is current")
    ap.add_argument(
        "--spread",
        default=f"{MASS_SPREAD:g},{FRICTION_SPREAD:g}",
        metavar="M,F",
        help="largest relative change of masses/inertias and of friction (default 0.1,0.3)",
    )
    args = ap.parse_args(argv)
    try:
        m_text, f_text = str(args.spread).split(",")
        mass_spread, friction_spread = float(m_text), float(f_text)
        if not (0.0 <= mass_spread < 1.0 and 0.0 <= friction_spread < 1.0):
            raise ValueError(f"--spread {args.spread}: each must lie in [0, 1)")
    except ValueError as exc:
        print(f"gen_mismatch: --spread {args.spread}: {exc}", file=sys.stderr)
        return 2
    try:
        base = json.loads(args.base.read_text(encoding="utf-8"))
        text = render(mismatched(base, mass_spread, friction_spread))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"gen_mismatch: {args.base}: {exc}", file=sys.stderr)
        return 1
    if args.check is not None:
        try:
            current = args.check.read_text(encoding="utf-8")
        except OSError as exc:
            print(f"gen_mismatch: {args.check}: {exc.strerror}", file=sys.stderr)
            return 1
        if current != text:
            fix = f"tools/gen_mismatch.py --out {args.check}"
            print(f"gen_mismatch: {args.check} is stale: run {fix}", file=sys.stderr)
            return 1
        return 0
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
