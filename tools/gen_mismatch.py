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

Usage: tools/gen_mismatch.py [--base FILE] [--out FILE] [--check FILE]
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


class _Factors:
    def __init__(self) -> None:
        self.k = 0

    def next(self) -> float:
        f = MASS_FACTORS[self.k % len(MASS_FACTORS)]
        self.k += 1
        return f


def _scaled(value: Any, factor: float) -> Any:
    if isinstance(value, list):
        return [_scaled(v, factor) for v in value]
    if isinstance(value, int | float) and not isinstance(value, bool):
        # Rounded to 12 significant digits: the file reads as the intended factor.
        return float(f"{float(value) * factor:.12g}")
    raise ValueError(f"not a number or a list of numbers: {value!r}")


def mismatched(base: dict[str, Any]) -> dict[str, Any]:
    """The base machine with its masses, inertias and friction perturbed (a new document)."""
    doc: dict[str, Any] = json.loads(json.dumps(base))
    factors = _Factors()
    doc["description"] = (
        "pm3r model-mismatch machine (tools/gen_mismatch.py): the base machine with masses and "
        "inertias scaled by up to 10 % and friction by 30 %, for the closed-loop goal with "
        "model error"
    )
    platform = doc["platform"]
    platform["mass"] = _scaled(platform["mass"], factors.next())
    platform["inertia"] = _scaled(platform["inertia"], factors.next())
    for i, chain in enumerate(doc["chains"]):
        for group, key in CHAIN_MASS_KEYS:
            chain[group][key] = _scaled(chain[group][key], factors.next())
        friction = chain.get("friction")
        if isinstance(friction, dict):
            f_c = FRICTION_FACTORS[i % 2]
            f_v = FRICTION_FACTORS[(i + 1) % 2]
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
    args = ap.parse_args(argv)
    try:
        base = json.loads(args.base.read_text(encoding="utf-8"))
        text = render(mismatched(base))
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
