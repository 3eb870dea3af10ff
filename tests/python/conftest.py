"""Fixtures: the analytic run of synthetic_run.py written as the reference CLI's files would be;
the reference library (pm3r_hil.model.reference) and the default machine loaded by it, once a
module."""

from __future__ import annotations

from pathlib import Path

import pytest
from synthetic_run import (
    columns,
    params_document,
    summary_document,
    times,
    write_csv,
    write_summary,
)

from pm3r_hil.model.params_layout import ParamsStruct
from pm3r_hil.model.reference import Reference

DEFAULT_MACHINE = Path(__file__).resolve().parents[2] / "host" / "params" / "default.json"


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference()


@pytest.fixture(scope="module")
def params(ref: Reference) -> ParamsStruct:
    return ref.load_params(DEFAULT_MACHINE)


@pytest.fixture
def good_csv(tmp_path: Path) -> Path:
    return write_csv(tmp_path / "results.csv", columns(times()))


@pytest.fixture
def good_summary(tmp_path: Path) -> Path:
    return write_summary(tmp_path / "energy.json", summary_document(columns(times()), "coning"))


@pytest.fixture
def good_params(tmp_path: Path) -> Path:
    return write_summary(tmp_path / "params.json", params_document())
