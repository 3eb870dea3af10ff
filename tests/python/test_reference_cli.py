"""Against the real `pm3r-ref simulate` (host/): its files read, plotted and cross-checked.

`make test-python` builds pm3r-ref and passes its path in PM3R_REF_CLI (and the default machine
in PM3R_REF_PARAMS); run outside make without them, these tests are skipped with that reason.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from programs import REF_CLI, REF_PARAMS, needs_ref_cli, run_ok

from pm3r_hil.cli.main import main
from pm3r_hil.model.energy import cumulative_work, summary_mismatches
from pm3r_hil.model.results import CAUSES, read_results, read_summary

pytestmark = needs_ref_cli


def _simulate(tmp_path: Path, trajectory: str, duration: float) -> tuple[Path, Path]:
    results, summary = tmp_path / "results.csv", tmp_path / "energy.json"
    simulate = [REF_CLI, "simulate", "--params", REF_PARAMS, "--trajectory", trajectory]
    rate = ["--duration", str(duration), "--rate", "500"]
    run_ok([*simulate, *rate, "--out", results, "--summary", summary], timeout=120)
    return results, summary


# Short runs of three unlike trajectories: smooth periodic, rest-to-rest, random.
@pytest.mark.parametrize(
    ("trajectory", "duration"), [("coning", 1.0), ("point_to_point", 2.25), ("random_sines", 1.0)]
)
def test_reference_run_is_read_consistently(
    tmp_path: Path, trajectory: str, duration: float
) -> None:
    results_path, summary_path = _simulate(tmp_path, trajectory, duration)
    r = read_results(results_path)
    s = read_summary(summary_path)
    assert s.trajectory == trajectory
    assert r.t[-1] - r.t[0] == pytest.approx(duration, rel=1e-12)
    # docs/model.md invariant 2, through this reader's mapping of names to arrays: the parts sum to
    # the total, by cause and by body, for torque and power; and P_i = tau_i dtheta_i.
    scale_tau = float(np.max(np.abs(r.tau)))
    scale_p = float(np.max(np.abs(r.power)))
    by_cause = sum((r.tau_cause[c] for c in CAUSES), np.zeros_like(r.tau))
    by_body = sum(r.tau_body_with_external.values(), np.zeros_like(r.tau))
    p_by_cause = sum((r.power_cause[c] for c in CAUSES), np.zeros_like(r.power))
    np.testing.assert_allclose(by_cause, r.tau, rtol=0, atol=1e-12 * scale_tau)
    np.testing.assert_allclose(by_body, r.tau, rtol=0, atol=1e-12 * scale_tau)
    np.testing.assert_allclose(p_by_cause, r.power, rtol=0, atol=1e-12 * scale_p)
    dtheta = np.column_stack([r.columns[f"dtheta_{i}"] for i in (1, 2, 3)])
    np.testing.assert_allclose(r.tau * dtheta, r.power, rtol=0, atol=1e-12 * scale_p)
    # The C++ energy summary and this package's trapezoid on the CSV are two implementations of
    # the same rule: they must agree to the CSV's 17 digits, far inside the 1e-5 tolerance.
    work = cumulative_work(r)
    assert summary_mismatches(r, work, s, rel_tol=1e-9) == []
    for k, m in enumerate(s.motors):
        assert m.tau_peak == pytest.approx(float(np.max(np.abs(r.tau[:, k]))), rel=1e-12)
        assert m.power_peak == pytest.approx(float(np.max(np.abs(r.power[:, k]))), rel=1e-12)


def test_make_sim_plot_step_on_a_reference_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results, summary = _simulate(tmp_path, "coning", 1.0)
    out = tmp_path / "plots"
    status = main(
        [
            "plot",
            "--results",
            str(results),
            "--summary",
            str(summary),
            "--params",
            REF_PARAMS,
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert captured.err == ""
    assert len(list(out.glob("*.png"))) == 7
