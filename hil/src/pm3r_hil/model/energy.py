"""Motor work over time from sampled power, by the trapezoid rule.

This is the quadrature the reference model states for its energy summary (pm3r_ref_energy_compute:
trapezoid for the net work, and for the work with no regeneration the trapezoid rule applied to the
samples of max(P, 0)); so the end values here are comparable with the summary's, to rounding of
the CSV.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pm3r_hil.model.results import MOTORS, EnergySummary, FloatArray, Results


def cumulative_trapezoid(t: FloatArray, y: FloatArray) -> FloatArray:
    """Running integral of y over t, zero at t[0]: out[k] = sum_{j<k} (y[j] + y[j+1])/2 dt_j.

    t has shape (n,); y has shape (n,) or (n, m), integrated along axis 0.
    """
    if t.ndim != 1 or y.shape[0] != t.shape[0]:
        raise ValueError(f"t has shape {t.shape}, y has shape {y.shape}: lengths differ")
    dt = np.diff(t)
    if y.ndim == 2:
        dt = dt[:, np.newaxis]
    out = np.zeros(y.shape, dtype=np.float64)
    np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0, out=out[1:])
    return out


@dataclass(frozen=True)
class CumulativeWork:
    """Work done by each motor from the start up to each sample, (n, 3), J."""

    net: FloatArray  # integral of P dt: what regeneration gives back is subtracted
    no_regen: FloatArray  # integral of max(P, 0) dt: drawn energy when nothing is recovered


def cumulative_work(results: Results) -> CumulativeWork:
    return CumulativeWork(
        net=cumulative_trapezoid(results.t, results.power),
        no_regen=cumulative_trapezoid(results.t, np.maximum(results.power, 0.0)),
    )


def summary_mismatches(
    results: Results, work: CumulativeWork, summary: EnergySummary, rel_tol: float = 1e-5
) -> list[str]:
    """Where the summary's end values disagree with the work integrated from the CSV.

    The scale of the tolerance is each motor's integral of |P| dt, so a motor that does little
    work is judged against its own size; rel_tol = 1e-5 allows for a CSV printed to about six
    significant digits. Returns one line per disagreement; empty when all agree. Only meaningful
    when the summary's quadrature is the trapezoid rule.
    """
    out: list[str] = []
    abs_power_integral = cumulative_trapezoid(results.t, np.abs(results.power))[-1]
    span = float(results.t[-1] - results.t[0])
    if abs(span - summary.duration) > rel_tol * max(summary.duration, 1e-12):
        out.append(f"duration: summary {summary.duration:.9g} s, CSV spans {span:.9g} s")
    for k, motor in enumerate(MOTORS):
        entry = summary.motors[k]
        tol = rel_tol * float(abs_power_integral[k]) + 1e-12
        for label, expected, got in (
            ("net work", entry.work, float(work.net[-1, k])),
            ("work with no regeneration", entry.work_no_regen, float(work.no_regen[-1, k])),
        ):
            if abs(expected - got) > tol:
                out.append(
                    f"motor {motor} {label}: summary {expected:.9g} J, "
                    f"CSV integrates to {got:.9g} J"
                )
    return out
