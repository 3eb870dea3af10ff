"""host/params/mismatch.json, the plant's machine for the closed-loop goal with model error: it
is what tools/gen_mismatch.py makes of default.json (drift test), every mass and inertia is
off by at most 10 % (and some by exactly 10 %), every friction coefficient by 30 %, and
nothing else differs; the reference accepts it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from programs import TOP, load_tool, run_ok, tool

from pm3r_hil.model.reference import Reference, default_library_path

BASE = TOP / "host" / "params" / "default.json"
MISMATCH = TOP / "host" / "params" / "mismatch.json"
# The masses and inertias, by their units in the machine schema: (object, key) in the file.
MASS_KEYS = {
    tuple(f.json.split(".")[:2])
    for f in load_tool("machine_schema").FIELDS
    if f.unit in ("kg", "kg*m^2")
}


def _load(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert isinstance(doc, dict)
    return doc


def _leaves(doc: Any, path: tuple[str, ...] = ()) -> dict[tuple[str, ...], float]:
    """Every number in the document by its path (list items by index)."""
    if isinstance(doc, dict):
        return {k: v for key, val in doc.items() for k, v in _leaves(val, (*path, key)).items()}
    if isinstance(doc, list):
        return {k: v for i, val in enumerate(doc) for k, v in _leaves(val, (*path, str(i))).items()}
    if isinstance(doc, int | float) and not isinstance(doc, bool):
        return {path: float(doc)}
    return {}


def test_committed_file_is_the_generators() -> None:
    run_ok(tool("gen_mismatch.py", "--check", MISMATCH))


def test_only_masses_inertias_and_friction_differ_and_by_how_much() -> None:
    base, mism = _leaves(_load(BASE)), _leaves(_load(MISMATCH))
    assert base.keys() == mism.keys()
    mass_ratios, friction_ratios = [], []
    for path, b in base.items():
        m = mism[path]
        # ("platform", "inertia", i, j) -> ("platform", "inertia"); ("chains", n, g, k) -> (g, k)
        group_key = path[:2] if path[0] == "platform" else path[2:4]
        if group_key in MASS_KEYS:
            if b != 0.0:
                mass_ratios.append(m / b)
            else:
                assert m == 0.0, path  # the inertia's zero products stay zero
        elif group_key in {("friction", "coulomb"), ("friction", "viscous")}:
            friction_ratios.append(m / b)
        else:
            assert m == b, path
    assert mass_ratios and all(0.9 - 1e-12 <= r <= 1.1 + 1e-12 for r in mass_ratios)
    assert max(mass_ratios) == pytest.approx(1.1) and min(mass_ratios) == pytest.approx(0.9)
    assert len(friction_ratios) == 6
    assert sorted({round(r, 12) for r in friction_ratios}) == [0.7, 1.3]


@pytest.mark.skipif(not default_library_path().is_file(), reason="reference library not built")
def test_the_reference_accepts_it() -> None:
    params = Reference().load_params(MISMATCH)
    assert params.platform_mass == pytest.approx(8.8)
