"""Cumulative motor work, against integrals done by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from synthetic_run import (
    PERIOD,
    columns,
    net_work_by_hand,
    summary_document,
    times,
    trapezoid_error_bound,
    write_csv,
    write_summary,
)

from pm3r_hil.model.energy import cumulative_trapezoid, cumulative_work, summary_mismatches
from pm3r_hil.model.results import REQUIRED_COLUMNS, read_results, read_summary


def test_trapezoid_is_exact_for_a_ramp_on_uneven_steps() -> None:
    # P = 2 t - 4 W on t in [0, 4] s with uneven steps. The trapezoid rule is exact for a linear
    # integrand: W(t) = t^2 - 4 t (J), so W = 0, -1.75, -3.75, -4, -3, 0 at the sample times.
    t = np.array([0.0, 0.5, 1.5, 2.0, 3.0, 4.0])
    p = 2.0 * t - 4.0
    np.testing.assert_allclose(
        cumulative_trapezoid(t, p), [0.0, -1.75, -3.75, -4.0, -3.0, 0.0], rtol=0, atol=1e-12
    )


def test_work_and_no_regen_work_of_ramps_by_hand(tmp_path: Path) -> None:
    # Three motors with power ramps whose sign changes at a sample (t = 2 s), so max(P, 0) is
    # linear between samples and the trapezoid rule is still exact:
    #   motor 1: P = 2 t - 4  -> net t^2 - 4 t;   no regen: 0 for t <= 2, (t - 2)^2 after
    #   motor 2: P = 4 - 2 t  -> net 4 t - t^2;   no regen: 4 t - t^2 for t <= 2, then 4
    #   motor 3: P = 3 (constant) -> net = no regen = 3 t
    t = np.array([0.0, 0.5, 1.5, 2.0, 3.0, 4.0])
    col = {name: np.ones_like(t) for name in REQUIRED_COLUMNS}
    col["t"] = t
    col["P_1"], col["P_2"], col["P_3"] = 2.0 * t - 4.0, 4.0 - 2.0 * t, np.full_like(t, 3.0)
    work = cumulative_work(read_results(write_csv(tmp_path / "r.csv", col)))
    net = np.column_stack([t**2 - 4 * t, 4 * t - t**2, 3 * t])
    no_regen = np.column_stack(
        [np.where(t <= 2, 0.0, (t - 2) ** 2), np.where(t <= 2, 4 * t - t**2, 4.0), 3 * t]
    )
    np.testing.assert_allclose(work.net, net, rtol=0, atol=1e-12)
    np.testing.assert_allclose(work.no_regen, no_regen, rtol=0, atol=1e-12)


def test_no_regen_work_of_a_sine_by_hand() -> None:
    # P = A sin(w t) over one period T: the net work is 0 and the positive half gives
    # int_0^{T/2} A sin(w t) dt = 2 A / w = A T / pi. Trapezoid error <= T h^2 A w^2 / 12 per
    # integral (|P''| <= A w^2; the kinks of max(P, 0) fall on samples, at 0, T/2 and T).
    amplitude, period, n = 3.0, 2.0, 401
    w, h = 2 * math.pi / period, period / (n - 1)
    t = np.linspace(0.0, period, n)
    p = amplitude * np.sin(w * t)
    bound = period * h**2 * amplitude * w**2 / 12
    assert cumulative_trapezoid(t, p)[-1] == pytest.approx(0.0, abs=bound)
    no_regen = cumulative_trapezoid(t, np.maximum(p, 0.0))
    assert no_regen[-1] == pytest.approx(amplitude * period / math.pi, abs=bound)
    # Past T/2 the power is negative: nothing more is drawn.
    assert no_regen[n // 2] == pytest.approx(amplitude * period / math.pi, abs=bound)
    assert np.all(no_regen[n // 2 :] == no_regen[n // 2])


def test_cumulative_work_of_analytic_run_matches_closed_form(good_csv: Path) -> None:
    r = read_results(good_csv)
    work = cumulative_work(r)
    bound = trapezoid_error_bound()
    # At every sample, not only at the end: the curve in energy.png is the closed form.
    np.testing.assert_allclose(work.net, net_work_by_hand(r.t), rtol=0, atol=bound)
    # The end values are C B_k a^2 w^2 T / 2 (synthetic_run's docstring): 2.48, 4.96, 7.44 J.
    a, w, c = 0.01, math.pi, 2 * math.pi / 0.005
    for k, damping in enumerate((2.0, 4.0, 6.0)):
        assert work.net[-1, k] == pytest.approx(c * damping * a**2 * w**2 * PERIOD / 2, abs=bound)
    # Not drawing energy back can only cost more, and it never decreases.
    assert np.all(work.no_regen >= work.net - 1e-12)
    assert np.all(np.diff(work.no_regen, axis=0) >= 0.0)


def test_summary_that_agrees_gives_no_mismatch(good_csv: Path, good_summary: Path) -> None:
    r = read_results(good_csv)
    assert summary_mismatches(r, cumulative_work(r), read_summary(good_summary)) == []


def test_summary_that_disagrees_is_reported(good_csv: Path, tmp_path: Path) -> None:
    doc = summary_document(columns(times()))
    motors = doc["motors"]
    assert isinstance(motors, list)
    motors[1]["work_J"] *= 1.01  # 1 % off, far above the 1e-5 tolerance
    motors[2]["work_no_regen_J"] -= 0.5
    summary = read_summary(write_summary(tmp_path / "e.json", doc))
    r = read_results(good_csv)
    lines = summary_mismatches(r, cumulative_work(r), summary)
    assert len(lines) == 2
    assert lines[0].startswith("motor 2 net work: summary")
    assert lines[1].startswith("motor 3 work with no regeneration: summary")


def test_lengths_that_differ_are_refused() -> None:
    with pytest.raises(ValueError, match="lengths differ"):
        cumulative_trapezoid(np.arange(3.0), np.arange(4.0))
