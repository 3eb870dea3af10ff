"""What `pm3r-hil run` leaves in its output folder.

report.json     the configuration, the verdict row by row, per-drive counters and faults,
                timings, and the names of the other files
bus.log         the capture: every frame sent and received, host clock (s from the start),
                in candump -l format (pm3r_hil.can.candump)
bus-canonical.log  lockstep only: the same frames in the canonical order, time stamps from
                the trajectory's time (equal files for equal runs)
drive-N.log     what drive N printed (drives this run started)
plots/*.png     per quantity: expected and measured for each drive, and the error with its
                tolerance
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Final

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pm3r_hil import __version__
from pm3r_hil.check.checker import QUANTITIES, UNITS, Verdict, expected_decomps
from pm3r_hil.model.results import FloatArray
from pm3r_hil.run.records import RunRecord, fault_summary

REPORT_FORMAT: Final = 1
DPI: Final = 110
MOTOR_COLOURS: Final = ("tab:blue", "tab:orange", "tab:green")
LABELS: Final = {
    "q": "slider travel q",
    "qd": "slider speed qd",
    "qdd": "slider acceleration qdd",
    "tau": "motor torque tau",
}


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def percentile(values: Sequence[float], p: float) -> float:
    """The p-th percentile (p in [0, 100]) of values, not empty: the sorted value at the index
    nearest p / 100 x (n - 1), halves to the even index (Python's round), numpy's "nearest"
    method. The one rule of the bridge's reports and of `make bench`."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(p / 100.0 * (len(ordered) - 1)))]


def latency_stats(values: Sequence[float]) -> dict[str, float] | None:
    """p50, p99 (percentile's rule), max and count of times in s; None if there are none."""
    if not values:
        return None
    return {
        "p50": percentile(values, 50.0),
        "p99": percentile(values, 99.0),
        "max": max(values),
        "count": len(values),
    }


def realtime_figures(record: RunRecord) -> dict[str, object] | None:
    """Real time, from the record's kernel time stamps (s, latency_stats): each
    setpoint's departure less its schedule; the arrival jitter, each step between two arrivals
    less the period (on vcan every socket, the drives' too, stamps a frame when the one
    delivery reaches it); each drive's statuses' lateness past the time its clock reached the
    setpoint (its own scheduling); setpoints late (departed more than lead - T behind: a drive
    underruns on it), missed (not answered by every drive), and frames the recorder dropped."""
    rt = record.realtime
    late = record.departure_late_s
    if rt is None or not late:
        return None
    # Arrival k - arrival k-1 less the period is late_k - late_k-1 (the schedule cancels).
    steps = [abs(b - a) for a, b in itertools.pairwise(late)]
    allowed = (rt.lead_us - rt.period_us) / 1e6
    missed = sum(
        1 for k in range(record.sent) if not all(k in n.status for n in record.nodes.values())
    )
    return {
        "departure_late": latency_stats(late),
        "arrival_jitter": latency_stats(steps),
        "status_late": {str(n): latency_stats(v) for n, v in record.status_late_s.items()},
        "late": sum(1 for x in late if x > allowed),
        "late_allowed": allowed,
        "missed": missed,
        "record_drops": record.record_drops,
    }


def frames_lost(record: RunRecord) -> int:
    """Statuses expected (one per drive and setpoint sent) but not received, plus with
    --decomp the decompositions expected (checker.expected_decomps) but not received."""
    statuses = sum(
        1 for rec in record.nodes.values() for k in range(record.sent) if k not in rec.status
    )
    want = expected_decomps(record)
    decomps = sum(1 for rec in record.nodes.values() for k in want if k not in rec.decomp)
    return statuses + decomps


def report_document(
    record: RunRecord, verdict: Verdict, files: Mapping[str, str], extra: Mapping[str, object]
) -> dict[str, object]:
    plan = record.plan
    cfg = plan.config
    nodes: dict[str, object] = {}
    for node, rec in record.nodes.items():
        nodes[str(node)] = {
            "statuses": len(rec.status),
            "decomps": len(rec.decomp),
            "faults": [fault_summary(f, plan.time_us[0]) for f in rec.faults],
            "counters_start": dict(rec.baseline.counters) if rec.baseline else None,
            "counters_end": dict(rec.final.counters) if rec.final else None,
            "variant": rec.final.variant.name if rec.final else None,
            "problems": list(rec.problems),
            "compute_ns_max": max((s.compute_ns for s in rec.status.values()), default=0),
        }
    return {
        "format": REPORT_FORMAT,
        "tool": f"pm3r-hil {__version__}",
        "passed": verdict.passed,
        "config": {
            "trajectory": cfg.trajectory,
            "params": str(cfg.params),
            "rate_hz": cfg.rate_hz,
            "duration_s": (plan.time_us[-1] - plan.time_us[0]) / 1e6 if plan.time_us else 0.0,
            "variant": cfg.variant.name.lower(),
            "timing": cfg.timing,
            "channel": cfg.channel,
            "step_timeout_s": cfg.step_timeout_s,
            "wrench": asdict(cfg.wrench) if cfg.wrench is not None else None,
            "decomp": cfg.decomp,
            "realtime": asdict(record.realtime) if record.realtime is not None else None,
        },
        "setpoints": {
            "planned": plan.count,
            "sent": record.sent,
            "guard_index": plan.guard_index,
            "guard_status": plan.guard_status,
            "timeout_at": record.timeout_at,
            "stopped_by_fault_at": record.stopped_by_fault_at,
        },
        "peaks": verdict.peaks,
        "rows": [
            {k: (_finite(v) if isinstance(v, float) else v) for k, v in asdict(r).items()}
            for r in verdict.rows
        ],
        "drives": nodes,
        "bad_frames": list(record.bad_frames),
        "timing_s": {"setup": record.setup_s, "stream": record.wall_s},
        "in_vm": record.in_vm,
        "frames_lost": frames_lost(record),
        "latency_s": latency_stats(record.step_rtt_s),
        "realtime_s": realtime_figures(record),
        "files": dict(files),
        **extra,
    }


def write_report(path: Path, document: Mapping[str, object]) -> None:
    path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# The smallest error drawn, in tolerances: a log axis has no zero, and an error a million times
# inside its tolerance is as good as none.
RATIO_FLOOR: Final = 1e-6


def error_in_tolerances(measured: FloatArray, expected: FloatArray, tolerance: float) -> FloatArray:
    """|measured - expected| / tolerance, at least RATIO_FLOOR (for a log axis); nan stays nan
    (a value that is not there is not drawn)."""
    ratio = np.abs(np.asarray(measured, dtype=np.float64) - expected) / tolerance
    return np.where(np.isnan(ratio), ratio, np.maximum(ratio, RATIO_FLOOR))


def write_plots(verdict: Verdict, out_dir: Path, title: str) -> list[Path]:
    """One PNG per quantity: left, expected (line) and measured (dots) per drive; right, the
    error |measured - expected| in units of its tolerance on a log axis, so that a pass (below
    1) and by how much are both seen whatever the tolerance's size."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nodes = sorted({node for node, _ in verdict.series})
    written = []
    for name in QUANTITIES:
        fig = Figure(figsize=(12.0, 2.6 * max(len(nodes), 1)), dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(max(len(nodes), 1), 2, sharex=True, squeeze=False)
        for row, node in enumerate(nodes):
            s = verdict.series[(node, name)]
            colour = MOTOR_COLOURS[(node - 1) % len(MOTOR_COLOURS)]
            left, right = axes[row, 0], axes[row, 1]
            left.plot(s.t, s.expected, color="black", linewidth=1.2, label="reference")
            left.plot(s.t, s.measured, ".", color=colour, markersize=2.5, label=f"drive {node}")
            left.set_ylabel(f"{name} [{UNITS[name]}]")
            left.legend(loc="best", fontsize="small", framealpha=0.9)
            ratio = error_in_tolerances(s.measured, s.expected, s.tolerance)
            right.plot(s.t, ratio, color=colour, linewidth=0.9)
            right.axhline(1.0, color="tab:red", linestyle="--", linewidth=0.8)
            right.set_yscale("log")
            top = float(np.max(ratio)) if ratio.size else 1.0
            right.set_ylim(RATIO_FLOOR / 2.0, max(2.0, 2.0 * top))
            right.set_ylabel(f"|error| / {s.tolerance:.3g} {UNITS[name]}")
            for ax in (left, right):
                ax.grid(visible=True, alpha=0.35)
            if s.t.size == 0:
                left.text(0.5, 0.5, "no values", transform=left.transAxes, ha="center")
        for ax in axes[-1]:
            ax.set_xlabel("time t [s]")
        axes[0, 0].set_title(f"{title}: {LABELS[name]}, reference and drives")
        axes[0, 1].set_title("|measured - reference| in tolerances: a pass is below the dashed 1")
        path = out_dir / f"{name}.png"
        fig.savefig(path)
        written.append(path)
    return written
