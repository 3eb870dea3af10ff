"""The error plots of `pm3r-hil run` draw |measured - expected| in units of the tolerance on a
log axis: 1 is the tolerance, a pass is below it however small the tolerance."""

from __future__ import annotations

import math

import numpy as np

from pm3r_hil.check.report import RATIO_FLOOR, error_in_tolerances


def test_error_in_tolerances_by_hand() -> None:
    measured = np.array([1.5, 1.0, math.nan, 1.0 + 1e-12, 0.0])
    expected = np.ones(5)
    r = error_in_tolerances(measured, expected, 0.5)
    assert r[0] == 1.0  # 0.5 off, a tolerance of 0.5: exactly at the line
    assert r[1] == RATIO_FLOOR  # no error: drawn at the floor of the log axis
    assert math.isnan(r[2])  # a value that never came is not drawn
    assert r[3] == RATIO_FLOOR  # 2e-12 tolerances: below the floor
    assert r[4] == 2.0  # 1.0 off: twice the tolerance, a fail


def test_same_error_same_picture_whatever_the_unit() -> None:
    # 1e-9 m off with a 1e-7 m tolerance and 1 mm off with a 10 cm one: both 1/100.
    a = error_in_tolerances(np.array([1e-9]), np.array([0.0]), 1e-7)
    b = error_in_tolerances(np.array([1e-3]), np.array([0.0]), 1e-1)
    assert np.allclose(a, 0.01, rtol=1e-12) and np.allclose(b, 0.01, rtol=1e-12)
