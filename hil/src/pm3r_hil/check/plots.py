"""PNG figures of one simulation run, after the paper's Section 5.

Figures are built on matplotlib's object API with the Agg canvas (no pyplot, no GUI, no global
state), so they render the same on a headless machine or CI. Each figure's title names the
trajectory; each axis names its quantity and unit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pm3r_hil.check.closed_loop import ClosedLoopResult
from pm3r_hil.model.energy import CumulativeWork
from pm3r_hil.model.results import CAUSES, MOTORS, EnergySummary, FloatArray, GuardLimits, Results

DPI = 120
MOTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green")
CAUSE_LABELS = {"acc": "acceleration", "vel": "velocity", "grav": "gravity", "ext": "external"}
CAUSE_COLOURS = {"acc": "tab:red", "vel": "tab:purple", "grav": "tab:brown", "ext": "tab:cyan"}
BODY_LABELS = {
    "platform": "platform",
    "strut": "strut",
    "slider": "slider",
    "screw": "lead screw",
    "rotor": "rotor + coupler",
    "ext": "external force",
}
BODY_COLOURS = {
    "platform": "tab:red",
    "strut": "tab:purple",
    "slider": "tab:brown",
    "screw": "tab:olive",
    "rotor": "tab:pink",
    "ext": "tab:cyan",
}
TOTAL_COLOUR = "black"
TOTAL_WIDTH = 2.0


@dataclass(frozen=True)
class Breakdown:
    """How a total and its parts are drawn: the total's legend label, each part's label and
    colour by key (a cause or a body)."""

    total_label: str
    labels: Mapping[str, str]
    colours: Mapping[str, str]


@dataclass(frozen=True)
class PlotInput:
    results: Results
    work: CumulativeWork
    summary: EnergySummary | None
    limits: GuardLimits | None
    trajectory: str  # the name the titles show


def _new_figure(
    rows: int, height: float, zero_line: Sequence[bool] | None = None
) -> tuple[Figure, list[Axes]]:
    """A column of axes sharing the time axis; zero_line[r] draws y = 0 on row r (default all)."""
    fig = Figure(figsize=(10.0, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)
    flat: list[Axes] = [axes[r, 0] for r in range(rows)]
    for r, ax in enumerate(flat):
        ax.grid(visible=True, alpha=0.35)
        if zero_line is None or zero_line[r]:
            ax.axhline(0.0, color="0.6", linewidth=0.6)
    flat[-1].set_xlabel("time t [s]")
    return fig, flat


def _finish(fig: Figure, axes: Sequence[Axes], t: FloatArray, title: str, inp: PlotInput) -> None:
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(f"{title}: trajectory '{inp.trajectory}'", fontsize=13, fontweight="bold")


def _per_motor_lines(ax: Axes, t: FloatArray, y: FloatArray, scale: float = 1.0) -> None:
    for k, motor in enumerate(MOTORS):
        ax.plot(t, y[:, k] * scale, color=MOTOR_COLOURS[k], linewidth=1.4, label=f"motor {motor}")


def orientation_figure(inp: PlotInput) -> Figure:
    r = inp.results
    fig, (ax,) = _new_figure(1, 4.0)
    for k, (name, colour) in enumerate(
        zip(("phi_x (roll)", "phi_y (pitch)", "phi_z (yaw)"), MOTOR_COLOURS, strict=True)
    ):
        ax.plot(r.t, np.degrees(r.phi[:, k]), color=colour, linewidth=1.4, label=name)
    ax.set_ylabel("platform orientation [deg]")
    fig.legend(loc="outside lower center", ncols=3, frameon=False)
    _finish(fig, [ax], r.t, "Platform orientation, R = Rz Ry Rx", inp)
    return fig


def slider_kinematics_figure(inp: PlotInput) -> Figure:
    r = inp.results
    # No zero line for positions: it would squash tens of mm of travel around q = 0.
    fig, axes = _new_figure(4, 11.0, zero_line=(False, True, True, True))
    # Slider travel is tens of millimetres: mm-based units keep the tick labels short.
    panels = (
        (r.q, "position q [mm]", "Slider positions"),
        (r.qd, "velocity dq/dt [mm/s]", "Slider velocities"),
        (r.qdd, "acceleration [mm/s²]", "Slider accelerations"),
        (r.qddd, "jerk [mm/s³]", "Slider jerks"),
    )
    for ax, (y, ylabel, name) in zip(axes, panels, strict=True):
        _per_motor_lines(ax, r.t, y, scale=1e3)
        ax.set_ylabel(ylabel)
        ax.set_title(name, fontsize=10, loc="left")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, frameon=False)
    _finish(fig, axes, r.t, "Slider kinematics", inp)
    return fig


def _draw_breakdown(
    ax: Axes, t: FloatArray, total: FloatArray, parts: Mapping[str, FloatArray], style: Breakdown
) -> None:
    """One motor's total (thick, black, drawn last so it stays on top) and its parts."""
    for key, y in parts.items():
        ax.plot(t, y, color=style.colours[key], linewidth=1.2)
    ax.plot(t, total, color=TOTAL_COLOUR, linewidth=TOTAL_WIDTH)


def _breakdown_legend(fig: Figure, style: Breakdown, keys: Sequence[str]) -> None:
    handles = [Line2D([], [], color=TOTAL_COLOUR, linewidth=TOTAL_WIDTH)] + [
        Line2D([], [], color=style.colours[key], linewidth=1.2) for key in keys
    ]
    fig.legend(
        handles,
        [style.total_label] + [style.labels[key] for key in keys],
        loc="outside lower center",
        ncols=len(handles),
        frameon=False,
    )


def _rating_note(inp: PlotInput, k: int) -> str:
    """How the peak torque compares with the motor's ratings, when the summary has them. As text:
    rating lines would squash the curves whenever the ratings are far above the load."""
    m = inp.summary.motors[k] if inp.summary is not None else None
    if m is None or m.torque_peak_rated is None:
        return ""
    note = f": peak |tau| {m.tau_peak:.3g} N·m = {100 * m.tau_peak / m.torque_peak_rated:.3g} % "
    note += f"of the rated peak {m.torque_peak_rated:.3g} N·m"
    if m.torque_continuous_rated is not None:
        note += f"; RMS {m.tau_rms:.3g} N·m = "
        note += f"{100 * m.tau_rms / m.torque_continuous_rated:.3g} % of the rated continuous"
        note += f" {m.torque_continuous_rated:.3g} N·m"
    return note


def _torque_breakdown_figure(
    inp: PlotInput, parts: Mapping[str, FloatArray], style: Breakdown, title: str
) -> Figure:
    r = inp.results
    fig, axes = _new_figure(len(MOTORS), 10.0)
    for k, (ax, motor) in enumerate(zip(axes, MOTORS, strict=True)):
        _draw_breakdown(ax, r.t, r.tau[:, k], {key: y[:, k] for key, y in parts.items()}, style)
        ax.set_ylabel("motor torque [N·m]")
        ax.set_title(f"motor {motor}{_rating_note(inp, k)}", fontsize=10, loc="left")
    _breakdown_legend(fig, style, list(parts))
    _finish(fig, axes, r.t, title, inp)
    return fig


def torque_by_cause_figure(inp: PlotInput) -> Figure:
    style = Breakdown("total torque", CAUSE_LABELS, CAUSE_COLOURS)
    return _torque_breakdown_figure(inp, inp.results.tau_cause, style, "Motor torques by cause")


def torque_by_body_figure(inp: PlotInput) -> Figure:
    style = Breakdown("total torque", BODY_LABELS, BODY_COLOURS)
    parts = inp.results.tau_body_with_external
    return _torque_breakdown_figure(inp, parts, style, "Motor torques by body")


def power_figure(inp: PlotInput) -> Figure:
    r = inp.results
    style = Breakdown("total power", CAUSE_LABELS, CAUSE_COLOURS)
    fig, axes = _new_figure(1 + len(MOTORS), 12.0)
    _per_motor_lines(axes[0], r.t, r.power)
    axes[0].set_ylabel("power P [W]")
    axes[0].set_title("total power of each motor (P = tau · dtheta/dt)", fontsize=10, loc="left")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for k, (ax, motor) in enumerate(zip(axes[1:], MOTORS, strict=True)):
        parts = {cause: y[:, k] for cause, y in r.power_cause.items()}
        _draw_breakdown(ax, r.t, r.power[:, k], parts, style)
        ax.set_ylabel("power [W]")
        ax.set_title(f"motor {motor} by cause", fontsize=10, loc="left")
    _breakdown_legend(fig, style, CAUSES)
    _finish(fig, axes, r.t, "Motor powers", inp)
    return fig


def energy_figure(inp: PlotInput) -> Figure:
    r, w, s = inp.results, inp.work, inp.summary
    fig = Figure(figsize=(11.0, 7.5 if s is not None else 5.5), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    if s is not None:
        ax, table_ax = fig.subplots(2, 1, height_ratios=(3.0, 1.0))
    else:
        ax = fig.subplots(1, 1)
        table_ax = None
    ax.grid(visible=True, alpha=0.35)
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    for k, motor in enumerate(MOTORS):
        colour = MOTOR_COLOURS[k]
        ax.plot(r.t, w.net[:, k], color=colour, linewidth=1.6, label=f"motor {motor}: net")
        ax.plot(
            r.t,
            w.no_regen[:, k],
            color=colour,
            linewidth=1.6,
            linestyle="--",
            label=f"motor {motor}: no regeneration",
        )
        if s is not None:
            # The reference model's own end values, to show that the curves land on them.
            ax.plot(
                r.t[-1], s.motors[k].work, marker="o", color=colour, markersize=7, clip_on=False
            )
            ax.plot(
                r.t[-1],
                s.motors[k].work_no_regen,
                marker="D",
                color=colour,
                markersize=6,
                markerfacecolor="none",
                clip_on=False,
            )
    ax.set_xlim(float(r.t[0]), float(r.t[-1]))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("cumulative work [J]")
    ax.set_title(
        "solid: net work ∫P dt    dashed: with no regeneration ∫max(P, 0) dt"
        + ("    markers: summary end values" if s is not None else ""),
        fontsize=10,
        loc="left",
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=9)
    if table_ax is not None and s is not None:
        table_ax.axis("off")
        labels = [
            "motor",
            "net work\n[J]",
            "no-regen work\n[J]",
            "peak |tau|\n[N·m]",
            "RMS tau\n[N·m]",
            "peak |P|\n[W]",
        ]
        rows = [
            [
                f"{m.motor}",
                f"{m.work:.4g}",
                f"{m.work_no_regen:.4g}",
                f"{m.tau_peak:.4g}",
                f"{m.tau_rms:.4g}",
                f"{m.power_peak:.4g}",
            ]
            for m in s.motors
        ]
        if all(m.torque_peak_rated is not None for m in s.motors):
            labels.append("peak |tau|\n/ rated peak")
            for row, m in zip(rows, s.motors, strict=True):
                row.append(f"{m.tau_peak / (m.torque_peak_rated or 1.0):.3g}")
        table = table_ax.table(
            cellText=rows,
            colLabels=labels,
            loc="center",
            cellLoc="center",
        )
        table.auto_set_font_size(False)
        table.set_fontsize(10)
        table.scale(1.0, 1.4)
        for (row, _), cell in table.get_celld().items():
            if row == 0:  # two-line headers
                cell.set_height(1.7 * cell.get_height())
        table_ax.set_title(
            f"summary over {s.duration:.4g} s ({s.quadrature} rule)", fontsize=10, loc="left"
        )
    fig.suptitle(f"Motor energy: trajectory '{inp.trajectory}'", fontsize=13, fontweight="bold")
    return fig


def singularity_figure(inp: PlotInput) -> Figure:
    r, lim = inp.results, inp.limits
    fig, axes = _new_figure(2, 6.5)
    panels = (
        (
            r.inverse_index,
            "inverse index min w·e",
            "Inverse (serial) singularity: 0 at u·e = 0",
            lim.inverse_index_min if lim is not None else None,
        ),
        (
            r.direct_index,
            "direct index",
            "Direct (parallel) singularity: 0 at det = 0",
            lim.direct_index_min if lim is not None else None,
        ),
    )
    for ax, (y, ylabel, name, threshold) in zip(axes, panels, strict=True):
        ax.plot(r.t, y, color="tab:blue", linewidth=1.6, label="index")
        if threshold is not None:
            ax.axhline(threshold, color="tab:red", linestyle="--", label="guard threshold")
        top = max(float(np.max(y)), threshold or 0.0)
        ax.set_ylim(0.0, 1.08 * top if top > 0.0 else 1.0)
        ax.set_ylabel(f"{ylabel} [1]")
        ax.set_title(name, fontsize=10, loc="left")
        ax.legend(loc="best")
    _finish(fig, axes, r.t, "Distance from singularities", inp)
    return fig


#: File name of each figure, in the order they are written.
FIGURES = (
    ("orientation.png", orientation_figure),
    ("slider_kinematics.png", slider_kinematics_figure),
    ("torque_by_cause.png", torque_by_cause_figure),
    ("torque_by_body.png", torque_by_body_figure),
    ("power.png", power_figure),
    ("energy.png", energy_figure),
    ("singularity.png", singularity_figure),
)


def write_figures(inp: PlotInput, out_dir: Path) -> list[Path]:
    """Renders every figure into out_dir (which must exist); returns the paths written."""
    written: list[Path] = []
    for name, build in FIGURES:
        fig = build(inp)
        path = out_dir / name
        fig.savefig(path, format="png", dpi=DPI)
        written.append(path)
    return written


# --- Closed loop (pm3r-hil run --closed-loop, pm3r-hil compare) -----------------------------


def following_error_figure(result: ClosedLoopResult, title: str) -> Figure:
    """Top: each axis' following error theta_cmd - theta_meas (rad at the motor) over time;
    bottom: the platform's orientation error, the angle of R_cmd^T R_true (rad)."""
    fig = Figure(figsize=(11.0, 6.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True, squeeze=True)
    for node, series in sorted(result.following.items()):
        colour = MOTOR_COLOURS[(node - 1) % len(MOTOR_COLOURS)]
        top.plot(
            series.t,
            series.value,
            color=colour,
            linewidth=0.9,
            label=f"axis {node}: RMS {series.rms:.3g} rad",
        )
    top.set_ylabel("following error [rad]")
    top.legend(loc="best", fontsize="small", framealpha=0.9)
    top.set_title(f"{title}: closed loop, feedforward {result.ff}")
    p = result.platform
    if p is not None and p.t.size:
        bottom.plot(p.t, p.value, color=TOTAL_COLOUR, linewidth=0.9, label=f"RMS {p.rms:.3g} rad")
        bottom.legend(loc="best", fontsize="small", framealpha=0.9)
    else:
        bottom.text(0.5, 0.5, "no plant log", transform=bottom.transAxes, ha="center")
    bottom.set_ylabel("platform error [rad]")
    bottom.set_xlabel("time t [s]")
    for ax in (top, bottom):
        ax.grid(visible=True, alpha=0.35)
    return fig


def write_following_error_plot(result: ClosedLoopResult, out_dir: Path, title: str) -> Path:
    """plots/following_error.png of a closed-loop run."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "following_error.png"
    following_error_figure(result, title).savefig(path)
    return path


@dataclass(frozen=True)
class GainPoint:
    """One position-loop gain of a sweep: RMS following error per axis with and without FF."""

    kp: float  # 1/s
    rms_off: tuple[float, float, float]  # rad
    rms_on: tuple[float, float, float]  # rad


def gain_sweep_figure(points: Sequence[GainPoint], title: str) -> Figure:
    """RMS following error against the position loop gain Kp, per axis, FF off (dashed) and on
    (solid), log-log: the picture a loop is tuned by."""
    fig = Figure(figsize=(8.0, 5.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ordered = sorted(points, key=lambda p: p.kp)
    kp = np.array([p.kp for p in ordered])
    for axis in range(3):
        colour = MOTOR_COLOURS[axis]
        off = np.array([p.rms_off[axis] for p in ordered])
        on = np.array([p.rms_on[axis] for p in ordered])
        ax.plot(kp, off, "--o", color=colour, markersize=3.5, label=f"axis {axis + 1}, FF off")
        ax.plot(kp, on, "-o", color=colour, markersize=3.5, label=f"axis {axis + 1}, FF on")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("position loop gain Kp [1/s]")
    ax.set_ylabel("RMS following error [rad]")
    ax.set_title(f"{title}: following error against Kp")
    ax.grid(visible=True, which="both", alpha=0.35)
    ax.legend(loc="best", fontsize="small", ncol=2, framealpha=0.9)
    return fig


def write_gain_sweep_plot(points: Sequence[GainPoint], path: Path, title: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    gain_sweep_figure(points, title).savefig(path)
    return path
