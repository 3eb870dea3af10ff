"""report.md's Markdown, from report.json's document alone (a part left out renders nothing):
the summary, the goals met or missed, each part's tables, and how each figure is measured."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import bench_canload
import bench_realtime

from bench.common import CPU_NAME, IDENT_TRAJECTORIES, IMPL_LABEL, IMPLS, TARGET_FOLDERS
from bench.goals import (
    ACC_GROUPS,
    DRIVE_CYCLE_GOALS,
    FLASH_GOALS,
    GOAL_TARGETS,
    ICOUNT_GOALS,
    RAM_GOALS,
)
from pm3r_hil.run.records import FROM_REST_S

# What the drive image's "measure KEY VALUE" lines mean (firmware/port/cortexm/
# pm3r_drive_image.c), in the report's words.
DRIVE_MEASURES: Final[tuple[tuple[str, str], ...]] = (
    ("cycle_mean", "control cycle, mean of all (10 kHz, setpoints at 1 kHz)"),
    ("cycle_interp_mean", "cycle between setpoints: interpolation, core fast path, servo"),
    ("cycle_status_mean", "cycle at a setpoint: core, servo, status packed"),
    ("cycle_status_max", "the same, worst (in the stream's tail: with a segment set-up)"),
    ("cycle_max", "worst cycle while setpoints arrive"),
    ("cycle_tail_max", "worst cycle after the last setpoint (sets up the queued segments)"),
    ("rx_setpoint_mean", "one setpoint's handling, real time (unpack, checks, segment set-up)"),
    ("rx_setpoint_max", "the same, worst"),
    ("setpoint_mean", "one setpoint's handling, lockstep (unpack, checks, 10 cycles, status)"),
    ("status_step_mean", "core call of a status step (lockstep, fast path)"),
    ("interp_setup_mean", "interpolation: one segment's set-up"),
    ("interp_eval_mean", "interpolation: one point, in the core's setpoint"),
)


def fmt_int(x: float) -> str:
    return f"{x:,.0f}"


def verdict(met: bool) -> str:
    """A goal's verdict in the report's words."""
    return "met" if met else "**MISSED**"


def _section(
    key: str, title: str, body: Callable[[Mapping[str, Any]], list[str]]
) -> Callable[[Mapping[str, Any]], list[str]]:
    """The renderer of a section with its own heading: the body of the document's part key, or
    why there is none."""

    def render_section(doc: Mapping[str, Any]) -> list[str]:
        part = doc[key]
        lines = ["", f"## {title}", ""]
        if not part.get("measured"):
            return [*lines, f"not measured: {part.get('reason')}"]
        return [*lines, *body(part)]

    return render_section


def goal_text(value: float, goal: float | None) -> str:
    if goal is None:
        return ""
    return f"{fmt_int(goal)}: {verdict(value <= goal)}"


def table(head: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> list[str]:
    al = align or "l" + "r" * (len(head) - 1)
    sep = ["---:" if a == "r" else "---" for a in al]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def render_meta(doc: Mapping[str, Any]) -> list[str]:
    """Where and when: commit, CPU, load."""
    meta = doc["meta"]
    dirty = meta["dirty"]
    note = f" (core or reference sources differ from it: {dirty})" if dirty else ""
    return [
        f"Run {meta['date']} at commit {meta['commit']}{note}; {meta['cpu']}, "
        f"{meta['cores']} cores, load average {meta['load_start']} at the start; "
        f"{meta.get('compiler', '')}.",
        "",
    ]


def goal_verdict(value: float, goal: float) -> str:
    if value <= goal:
        return f"met ({100 * (goal - value) / goal:.0f}% to spare)"
    over = value - goal
    # a fraction (a bus load) in percentage points, a count or a size as it is
    amount = f"{100 * over:.1f} points" if goal <= 1.0 else fmt_int(over)
    return f"**MISSED** by {amount} ({100 * over / goal:.0f}% over)"


def _drive_goal_rows(doc: Mapping[str, Any]) -> list[list[str]]:
    """The drive images' whole-control-cycle goals: the mean cycle and the cycle at a setpoint."""
    rows: list[list[str]] = []
    drives = (doc.get("cortex_m") or {}).get("drives") or {}
    for target, goal in DRIVE_CYCLE_GOALS.items():
        if target not in drives:
            continue
        ic = drives[target]["icount"]
        for key, what in (
            ("cycle_mean", "mean of all cycles"),
            ("cycle_status_mean", "a cycle at a setpoint, with the status"),
            ("cycle_max", "worst cycle while setpoints arrive"),
            ("cycle_tail_max", "worst cycle after the last setpoint"),
        ):
            if key not in ic:
                continue
            rows.append(
                [
                    f"drive_{target} whole control cycle <= {fmt_int(goal)} instructions ({what})",
                    fmt_int(ic[key]),
                    goal_verdict(ic[key], goal),
                ]
            )
    return rows


def _closed_loop_goal_rows(doc: Mapping[str, Any]) -> list[list[str]]:
    """The closed loop's goals: the FF ratios per case and the plant-step halving."""
    rows: list[list[str]] = []
    c = doc.get("closed_loop") or {}
    if not c.get("measured"):
        return rows
    for r in c["goals"]:
        rows.append(
            [
                f"closed loop, {r['trajectory']}, plant {r['plant']}: RMS following error "
                f"with FF <= 1/{1 / r['goal']:.0f} of without, every axis",
                _ratios_text(r["ratio"]),
                verdict(r["met"]),
            ]
        )
    x = c.get("cross_check") or {}
    if x.get("measured"):
        worst_x = x["worst_deviation"]
        rows.append(
            [
                "closed loop: the bus runs and closed_loop_sim agree to 1%",
                "-" if worst_x is None else f"{100 * worst_x:.3f}%",
                verdict(x["met"]),
            ]
        )
    for hv in c["step_halving"]:
        worst = max((x for x in hv["change"] if x is not None), default=math.nan)
        rows.append(
            [
                f"closed loop, {hv['trajectory']}: plant step halved moves the ratios < 1%",
                f"{100 * worst:.2f}%",
                verdict(hv["met"]),
            ]
        )
    return rows


def _bus_goal_rows(doc: Mapping[str, Any]) -> list[list[str]]:
    """The bus goal: three drives at 2.5 kHz under 70% with worst-case stuffing, per profile."""
    goal = (doc.get("can") or {}).get("goal")
    if not goal:
        return []
    rows: list[list[str]] = []
    for mode, name in (("status", "verification"), ("compact", "compact")):
        load = goal[mode]["load_worst"]
        rows.append(
            [
                f"bus, {name} profile: three drives at {goal['rate_hz']:,.0f} Hz under "
                f"{100 * goal['limit']:.0f}% load (worst-case stuffing)",
                f"{100 * load:.1f}%",
                goal_verdict(load, goal["limit"]),
            ]
        )
    return rows


def render_goals(doc: Mapping[str, Any]) -> list[str]:
    """Every goal of the firmware issue that this run measured: met or missed, plainly."""
    rows: list[list[str]] = []
    targets = (doc.get("cortex_m") or {}).get("targets", {})
    for (target, path), goal in ICOUNT_GOALS.items():
        if target in targets:
            v = targets[target]["icount"][path]
            rows.append(
                [
                    f"{target} {path} path <= {fmt_int(goal)} instructions/step",
                    fmt_int(v),
                    goal_verdict(v, goal),
                ]
            )
    for folder in TARGET_FOLDERS.values():
        speedup = folder.goal("SOFT_SPEEDUP")
        fixed, soft = targets.get(folder.shipped), targets.get(f"{folder.cpu}_f32")
        if speedup is None or fixed is None or soft is None or folder.shipped.endswith("_f32"):
            continue
        ratio = soft["icount"]["full"] / fixed["icount"]["full"]
        rows.append(
            [
                f"{folder.shipped} full path >= {speedup:g}x faster than the float core in "
                "soft float",
                f"{ratio:.2f}x",
                "met"
                if ratio >= speedup
                else f"**MISSED** ({100 * (1 - ratio / speedup):.0f}% short)",
            ]
        )
    sizes = (doc.get("host") or {}).get("sizeof", {})
    for target in GOAL_TARGETS:
        if target not in targets:
            continue
        sz = targets[target]["size"]
        rows.append(
            [
                f"{target} core flash (with the libgcc/libm/libc it pulls in) <= "
                f"{fmt_int(FLASH_GOALS[target])} B",
                fmt_int(sz["flash"]),
                goal_verdict(sz["flash"], FLASH_GOALS[target]),
            ]
        )
        inst = sizes.get(f"instance_{targets[target]['variant']}")
        extra = f" ({fmt_int(sz['ram'] + inst)} with the caller's instance)" if inst else ""
        rows.append(
            [
                f"{target} static data + worst stack <= {fmt_int(RAM_GOALS[target])} B",
                fmt_int(sz["ram"]) + extra,
                goal_verdict(sz["ram"], RAM_GOALS[target]),
            ]
        )
    rows += _drive_goal_rows(doc)
    for key, a in (doc.get("accuracy") or {}).items():
        worst = max(g["ratio"] for g in a["groups"].values())
        rows.append(
            [
                f"{key.replace('_', ' ')} path within the accuracy tolerances",
                f"worst {100 * worst:.0f}% of its tolerance",
                verdict(a["passed"]),
            ]
        )
    h = doc.get("hil") or {}
    if h.get("measured"):
        lost = h["frames_lost"]
        rows.append(["HIL: no frame lost", str(lost), verdict(lost == 0)])
    rows += _closed_loop_goal_rows(doc)
    rows += _bus_goal_rows(doc)
    if not rows:
        return []
    missed = any("MISSED" in r[2] for r in rows)
    why = (
        [
            "Why a core or drive goal is missed, with the per-function measurements and what was"
            ' tried: firmware/README.md, "The second step, and why the goals are still missed",'
            ' and docs/fixed_point_drive.md, "Measurements".',
            "",
        ]
        if missed
        else []
    )
    return [
        "**Goals** of the firmware issue",
        "",
        *table(["goal", "measured", "verdict"], rows, "lrl"),
        "",
        *why,
    ]


def render_matrix(doc: Mapping[str, Any]) -> list[str]:
    """One table of the headline figures, implementation by implementation."""
    cols = ("f32_full", "f32_fast", "q31_full", "q31_fast", "ref")
    head = ["", "float full", "float fast", "fixed full", "fixed fast", "reference"]
    rows: list[list[str]] = []
    host = doc.get("host")
    if host:
        st = host["timing"]["stats"]
        rows.append(
            ["host ns/step, median (IQR)"]
            + [f"{st[c]['median']:.0f} ({st[c]['iqr']:.0f})" for c in cols]
        )
    cg = doc.get("callgrind")
    if cg:
        rows.append(
            ["host instructions/step (callgrind)"] + [fmt_int(cg[c]["ir_per_step"]) for c in cols]
        )
    targets = (doc.get("cortex_m") or {}).get("targets", {})
    for cpu in ("m4f", "m3", "m0p"):
        row = [f"{CPU_NAME[cpu]} instructions/step"]
        for c in cols[:4]:
            variant, path = c.split("_")
            t = targets.get(f"{cpu}_{variant}")
            soft = " (soft float)" if t and variant == "f32" and cpu != "m4f" else ""
            goal = ICOUNT_GOALS.get((f"{cpu}_{variant}", path))
            met = bool(t) and goal is not None and t["icount"][path] <= goal
            mark = "" if goal is None else f" (goal {fmt_int(goal)}: {verdict(met)})"
            row.append(f"{fmt_int(t['icount'][path])}{soft}{mark}" if t else "-")
        if any(v != "-" for v in row[1:]):
            rows.append([*row, "-"])
    acc = doc.get("accuracy")
    if acc:
        rows.append(
            ["worst error, share of its tolerance"]
            + [f"{100 * max(g['ratio'] for g in acc[c]['groups'].values()):.0f}%" for c in cols[:4]]
            + ["-"]
        )
    if not rows:
        return []
    return ["**Summary**", "", *table(head, rows), ""]


def render(doc: Mapping[str, Any]) -> tuple[list[str], list[str]]:
    """(summary lines, method lines) in Markdown; a part left out renders nothing."""
    summary = render_meta(doc) + render_matrix(doc) + render_goals(doc)
    for key, part in (
        ("host", render_host),
        ("cortex_m", render_cortex_m),
        ("accuracy", render_accuracy),
        ("hil", render_hil),
        ("realtime", bench_realtime.render),
        ("closed_loop", render_closed_loop),
        ("identification", render_identification),
        ("commissioning", render_commissioning),
        ("can", render_can),
        ("safety", render_safety),
    ):
        if doc.get(key) is not None:
            summary += part(doc)
    return summary, method_text(doc)


def render_host(doc: Mapping[str, Any]) -> list[str]:
    """The host table: timings and callgrind counts."""
    summary: list[str] = []
    host = doc["host"]
    cg = doc.get("callgrind")
    st = host["timing"]["stats"]
    n = host["steps_benchmarked"]
    summary.append(
        f"**Host** (x86-64, -O2; {fmt_int(n)} steps of every built-in trajectory "
        f"at {host['rate_hz']:g} Hz, the same inputs for all; "
        f"{host['timing']['reps']} samples of one pass each after "
        f"{host['timing']['warmup']} warm-up passes)"
    )
    summary.append("")
    rows = []
    for impl in IMPLS:
        s = st[impl]
        c = cg[impl] if cg else None
        rows.append(
            [
                IMPL_LABEL[impl],
                f"{s['median']:.1f}",
                f"{s['q1']:.1f} - {s['q3']:.1f}",
                f"{s['min']:.1f} - {s['max']:.1f}",
                f"{s['vs_ref']:.3f} ({1 / s['vs_ref']:.1f}x faster)" if impl != "ref" else "1",
                fmt_int(c["ir_per_step"]) if c else "not measured",
                (f"{c['vs_ref']:.3f} ({1 / c['vs_ref']:.1f}x fewer)" if impl != "ref" else "1")
                if c
                else "",
            ]
        )
    summary += table(
        [
            "implementation",
            "ns/step median",
            "IQR",
            "min - max",
            "time / reference",
            "instructions/step (callgrind)",
            "instructions / reference",
        ],
        rows,
    )
    summary.append("")
    return summary


def render_cortex_m(doc: Mapping[str, Any]) -> list[str]:
    """The Cortex-M tables: instructions, sizes, soft float, the drive."""
    summary: list[str] = []
    cm = doc["cortex_m"]
    summary.append(
        f"**Cortex-M** (QEMU -icount shift=0: instructions, not cycles; mean over "
        f"{cm['calls']} calls of each path cycling through the records both paths "
        "accept, loop and call overhead subtracted; sizes in bytes, -Os)"
    )
    summary.append("")
    rows = []
    for target, e in cm["targets"].items():
        ic, sz = e["icount"], e["size"]
        gf = ICOUNT_GOALS.get((target, "full"))
        gs = ICOUNT_GOALS.get((target, "fast"))
        in_goal = target in GOAL_TARGETS
        rows.append(
            [
                target,
                e["cpu"],
                "float (FPU)"
                if target.startswith("m4f")
                else ("float, soft" if e["variant"] == "f32" else "fixed point"),
                f"{ic['full']:,.0f}" + (f" ({goal_text(ic['full'], gf)})" if gf else ""),
                f"{ic['fast']:,.0f}" + (f" ({goal_text(ic['fast'], gs)})" if gs else ""),
                fmt_int(sz["flash"])
                + (f" ({goal_text(sz['flash'], FLASH_GOALS[target])})" if in_goal else ""),
                fmt_int(sz["static_ram"]),
                f"{fmt_int(sz['stack_full'])} / {fmt_int(sz['stack_fast'])}",
                fmt_int(sz["ram"])
                + (f" ({goal_text(sz['ram'], RAM_GOALS[target])})" if in_goal else ""),
            ]
        )
    summary += table(
        [
            "target",
            "CPU",
            "core",
            "full path insns/step",
            "fast path",
            "core flash (+libs)",
            "static RAM",
            "stack full / fast",
            "static + stack",
        ],
        rows,
        "lllrrrrrr",
    )
    summary.append("")
    rows = []
    for cpu in ("m3", "m0p"):
        q = cm["targets"].get(f"{cpu}_q31")
        f = cm["targets"].get(f"{cpu}_f32")
        if not (q and f):
            continue
        for path in ("full", "fast"):
            rows.append(
                [
                    CPU_NAME[cpu],
                    path,
                    fmt_int(q["icount"][path]),
                    fmt_int(f["icount"][path]),
                    f"{f['icount'][path] / q['icount'][path]:.2f}",
                ]
            )
        rows.append(
            [
                CPU_NAME[cpu],
                "core flash",
                fmt_int(q["size"]["flash"]),
                fmt_int(f["size"]["flash"]),
                f"{f['size']['flash'] / q['size']['flash']:.2f}",
            ]
        )
    if rows:
        summary.append(
            "Without the fixed-point variant, the same CPU runs the float core in soft float:"
        )
        summary.append("")
        summary += table(
            ["CPU", "figure", "fixed point", "float, soft float", "soft float / fixed point"],
            rows,
        )
        summary.append("")
    drive = cm.get("drive")
    if drive:
        stack = (
            f"{fmt_int(drive['stack'])}: {drive['stack_note']}"
            if drive.get("stack")
            else drive["stack_note"]
        )
        summary.append(
            f"Drive image `{drive['elf']}` (M4F, float core): flash "
            f"{fmt_int(drive['flash'])}, RAM {fmt_int(drive['ram'])} "
            f"(static; of the flash {fmt_int(drive['core_flash'])} is the core); "
            f"stack {stack}."
        )
    else:
        summary.append(f"Drive image: {cm.get('drive_note')}.")
    summary.append("")
    drives = cm.get("drives") or {}
    if drives:
        summary.append(
            "**Drive images** (the drive application, one core, the default machine, the "
            "mailbox port; instructions under QEMU -icount shift=0 from the image's own SysTick "
            "timings, the clock read's overhead subtracted; flash and static RAM from "
            "arm-none-eabi-size, stack the worst chain of direct calls from the image's main):"
        )
        summary.append("")
        names = list(drives)
        rows = [
            ["CPU, core"] + [f"{d['cpu']}, {d['variant']}" for d in drives.values()],
            ["flash / static RAM / stack from main / stack of a cycle (bytes)"]
            + [
                f"{fmt_int(d['flash'])} / {fmt_int(d['ram'])} / "
                + (fmt_int(d["stack"]) if d.get("stack") is not None else "-")
                + " / "
                + (fmt_int(d["stack_cycle"]) if d.get("stack_cycle") is not None else "-")
                for d in drives.values()
            ],
        ]
        for key, what in DRIVE_MEASURES:
            row = [what]
            for t in names:
                v = drives[t]["icount"].get(key)
                row.append(fmt_int(v) if v is not None else "-")
            rows.append(row)
        row = ["goal: whole control cycle (mean of all; at a setpoint)"]
        for t in names:
            goal = DRIVE_CYCLE_GOALS.get(t)
            ic = drives[t]["icount"]
            row.append(
                "-"
                if goal is None
                else f"{fmt_int(goal)}: {verdict(ic['cycle_mean'] <= goal)}; "
                f"{verdict(ic['cycle_status_mean'] <= goal)}"
            )
        rows.append(row)
        summary += table(["figure"] + [f"drive_{t}" for t in names], rows, "l" + "r" * len(names))
        summary.append("")
    return summary


def render_accuracy(doc: Mapping[str, Any]) -> list[str]:
    """The accuracy table."""
    summary: list[str] = []
    acc = doc["accuracy"]
    rate = doc.get("host", {}).get("rate_hz", 0.0)
    summary.append(
        f"**Accuracy** against the reference, worst over every built-in "
        f"trajectory ({rate:g} Hz, no wrench): the error as a fraction of the "
        "trajectory's own peak (q in m) / the tolerance"
    )
    summary.append("")
    head = ["variant, path"] + [g for g, _, _ in ACC_GROUPS] + ["statuses", "verdict"]
    rows = []
    for key in ("f32_full", "f32_fast", "q31_full", "q31_fast"):
        a = acc.get(key)
        if not a:
            continue
        row = [f"{a['variant']} {a['path']}"]
        for g, _, _ in ACC_GROUPS:
            v = a["groups"].get(g)
            row.append(
                "-"
                if v is None
                else f"{v['worst']:.1e} / {v['tolerance']:.0e}"
                + ("" if v["ratio"] <= 1 else " **OVER**")
            )
        row.append("agree" if a["status_mismatch"] == 0 else f"**{a['status_mismatch']} differ**")
        row.append("within" if a["passed"] else "**MISSED**")
        rows.append(row)
    summary += table(head, rows)
    summary.append("")
    return summary


def render_hil(doc: Mapping[str, Any]) -> list[str]:
    """The HIL bridge's figures, or why there are none."""
    summary: list[str] = []
    h = doc["hil"]
    if h.get("measured"):
        lat = h["latency"]
        p50 = f"{lat['p50_s'] * 1e3:.2f} ms" if lat["p50_s"] is not None else "-"
        p99 = f"{lat['p99_s'] * 1e3:.2f} ms" if lat["p99_s"] is not None else "-"
        summary.append(
            f"**HIL bridge** (`pm3r-hil run`, {h['timing']}, three {h['variant']} "
            f"drives, {h['trajectory']} at {h['rate_hz']:g} Hz of trajectory time; "
            f"the bus: {h['where']}"
            + (", far slower than native vcan would be" if h["in_vm"] else "")
            + ")"
        )
        summary.append("")
        summary += table(
            [
                "setpoints",
                "sustained setpoints/s",
                "round trip p50",
                "p99",
                "frames lost",
                "checks",
            ],
            [
                [
                    fmt_int(h["setpoints"]),
                    f"{h['setpoints_per_s']:.0f}",
                    p50,
                    p99,
                    str(h["frames_lost"]) + ("" if h["frames_lost"] == 0 else " **(must be 0)**"),
                    "passed" if h["passed"] else "**failed**",
                ]
            ],
        )
    else:
        summary.append(f"**HIL bridge**: not measured: {h['reason']}.")
    summary.append("")
    return summary


def render_can(doc: Mapping[str, Any]) -> list[str]:
    """The bus load table and the highest rate."""
    summary: list[str] = []
    can = doc["can"]
    st = can["status"]
    sd = can["status_decomp"]
    per = [f for f in st["frames"] if f["per_setpoint"]]
    cyc = [f for f in st["frames"] if f["period_s"]]
    periods = sorted({f["period_s"] for f in cyc})
    summary.append(
        f"**CAN FD bus load** ({can['nominal_bps'] / 1e6:g} Mbit/s arbitration, "
        f"{can['data_bps'] / 1e6:g} Mbit/s data, stuff bits counted; per setpoint: "
        f"{', '.join(f['name'] for f in per)}; besides, {len(cyc)} heartbeats every "
        f"{' / '.join(f'{p:g}' for p in periods)} s; payload stuffing from none to the worst "
        "case)"
    )
    summary.append("")
    rows = []
    for r, rd in zip(st["loads"], sd["loads"], strict=True):
        rows.append(
            [
                f"{r['rate_hz']:,.0f}",
                f"{100 * r['best']:.1f}% - {100 * r['worst']:.1f}%"
                + (" (over 70%)" if r["worst"] > can["limit"] else ""),
                f"{100 * rd['best']:.1f}% - {100 * rd['worst']:.1f}%",
            ]
        )
    summary += table(["setpoints/s", "load", "load with the Decomp stream"], rows)
    summary.append("")
    obs = can.get("observed")
    summary.append(
        f"Highest setpoint rate at or under 70% load with three drives: "
        f"**{st['max_rate_hz']['worst']:,.0f} Hz** with worst-case payload "
        f"stuffing ({st['max_rate_hz']['best']:,.0f} Hz with none); with the "
        f"Decomp stream {sd['max_rate_hz']['worst']:,.0f} Hz "
        f"({sd['max_rate_hz']['best']:,.0f})."
    )
    if obs:
        rate = math.floor(
            (can["limit"] - st["cyclic_load"]["worst"]) / (obs["per_setpoint_us"] * 1e-6)
        )
        summary.append(
            f"With the payloads the HIL run really sent ({fmt_int(obs['frames'])} "
            f"frames stuffed bit by bit) one setpoint takes "
            f"{obs['per_setpoint_us']:.1f} us of bus (worst case "
            f"{st['per_setpoint_us']['worst']:.1f}): {rate:,} Hz at 70%."
        )
    summary.append("")
    summary += _render_can_compact(can)
    return summary


def _render_can_compact(can: Mapping[str, Any]) -> list[str]:
    """The compact profile's bus load beside the verification profile's."""
    cp = can.get("compact")
    if not cp:
        return []
    st = can["status"]
    per = [f for f in cp["frames"] if f["per_setpoint"]]
    rows = [
        [
            f"{r['rate_hz']:,.0f}",
            f"{100 * rv['best']:.1f}% - {100 * rv['worst']:.1f}%",
            f"{100 * r['best']:.1f}% - {100 * r['worst']:.1f}%"
            + (" (over 70%)" if r["worst"] > can["limit"] else ""),
        ]
        for r, rv in zip(cp["loads"], st["loads"], strict=True)
    ]
    names = ", ".join(f"{f['name']} ({f['bytes']} B)" for f in per)
    return [
        f"**Compact profile** (SET_MODE profile COMPACT; per setpoint: "
        f"{names}; the full Status on "
        f"REQUEST_STATUS only): one setpoint takes {cp['per_setpoint_us']['best']:.1f} .. "
        f"{cp['per_setpoint_us']['worst']:.1f} us of bus (verification "
        f"{st['per_setpoint_us']['best']:.1f} .. {st['per_setpoint_us']['worst']:.1f}).",
        "",
        *table(["setpoints/s", "verification", "compact"], rows),
        "",
        f"Highest setpoint rate at or under 70% in the compact profile: "
        f"**{cp['max_rate_hz']['worst']:,.0f} Hz** with worst-case payload stuffing "
        f"({cp['max_rate_hz']['best']:,.0f} Hz with none).",
        "",
        *_render_can_quantisation(can.get("quantisation")),
    ]


def _render_can_quantisation(cost: Mapping[str, Any] | None) -> list[str]:
    """What the compact setpoint's resolutions cost against the ideal trajectory."""
    if not cost:
        return []
    rows = [
        [machine, name]
        + [f"{t[f'{q}_worst']:.2e} ({t[f'{q}_share']:.1e})" for q in ("q", "qd", "qdd", "tau")]
        for machine, doc in cost["machines"].items()
        for name, t in doc["trajectories"].items()
    ]
    return [
        f"Compact setpoint against the ideal trajectory at {cost['rate_hz']:,.0f} Hz (the "
        "reference at the setpoint as decoded minus at the ideal one; worst over the samples "
        "and motors, and in brackets as a share of the peak, q of the peak travel; the drives "
        "are checked at the decoded setpoint, docs/protocol.md):",
        "",
        *table(
            ["machine", "trajectory", "q [m]", "qd [m/s]", "qdd [m/s^2]", "tau [N*m]"],
            rows,
            "llllll",
        ),
        "",
    ]


def method_text(doc: Mapping[str, Any]) -> list[str]:
    can = doc.get("can")
    lines = ["## How each figure is measured", ""]
    lines += [
        "- **Host timing**: `tests/bench/bench_host` (built -O2 like the unit tests, against the "
        "float and fixed-point cores' host archive and `libpm3r_ref.so`). Inputs: every built-in "
        "trajectory of the default machine sampled at the rate above, keeping the steps that the "
        "reference's guard and all four core paths accept (a refused step is an early exit), in "
        "the same order for every implementation, each rounded to its own types (the reference "
        "gets the doubles). One sample is one pass over all of them, timed with CLOCK_MONOTONIC "
        "and divided by the steps; the implementations take turns sample by sample (rotating "
        "which goes first) so that other load on the machine hits them alike. Median, "
        "interquartile range and min/max of the samples.",
        "- **Instructions per step (callgrind)**: the same program under `valgrind "
        "--tool=callgrind --collect-atstart=no`; for each implementation, collection is switched "
        "on (client requests) around a run of 0 steps and around one pass over the set, each "
        "dumped; instructions per step = (Ir of the pass - Ir of the 0-step run) / steps. An "
        "uncounted pass first, so lazy symbol binding is not counted; the loop's own few "
        "instructions per step are in. These do not depend on machine load.",
        "- **Cortex-M instructions**: `tools/fw_icount.py`'s method (the firmware issue's): "
        "`vecrun icount` on each image under QEMU `-icount shift=0`, SysTick-timed loops minus "
        "the same loops around do-nothing functions, calibrated against a loop of known length. "
        "QEMU counts instructions, not cycles (no wait states, no pipeline). The M0+ images run "
        "on QEMU's micro:bit (an M0, same ARMv6-M instruction set).",
        "- **Sizes and stack**: `tools/fw_report.py`'s analysis of `sizeprobe_TARGET.elf` (the "
        "core and the startup code only): flash = the core's sections plus the libgcc/libm/libc "
        "code it pulls in; static RAM = their .data and .bss; stack = the worst call chain from "
        "each entry point, from gcc's -fcallgraph-info=su frames and, for library routines, the "
        "disassembly. The goal is on static data plus the worst stack; the caller's instance "
        f"({doc.get('host', {}).get('sizeof', {}).get('instance_f32', '?')} bytes float, "
        f"{doc.get('host', {}).get('sizeof', {}).get('instance_q31', '?')} fixed point) is "
        "extra.",
        "- **Accuracy**: the shared comparator `tests/support/vectors.h` over every step of "
        "every built-in trajectory at the host rate, per variant and path; an error is shown "
        "as a fraction of "
        "the trajectory's own peak of that quantity (q in metres; power against peak tau x peak "
        "dtheta), next to the tolerance of the firmware issue; the worst trajectory is in "
        "report.json.",
        "- **HIL**: `pm3r-hil run --lockstep` with three float drives (pm3r-drive) on the "
        "coning trajectory. Sustained rate = setpoints sent / streaming time. Round trip = from "
        "the Setpoint frame sent to the last of the three Status frames with its sequence number "
        "received, both on the host's clock, from the bridge's capture log (bus.log). Frames "
        "lost = 3 x setpoints sent - statuses received + frames not of the DBC.",
    ]
    lines.append("")
    if can:
        st = can["status"]
        lines += ["## CAN FD bus load: the formulas", ""]
        lines += [
            line.rstrip()
            for line in (bench_canload.__doc__ or "").split("    .venv/bin/python")[0].splitlines()
        ]
        lines.append("")
        lines.append(
            "Frame bits from the DBC (nominal bits at 1 Mbit/s + data bits at 5 Mbit/s; "
            "dynamic stuff bits in brackets):"
        )
        lines.append("")
        rows = []
        for fr in st["frames"]:
            b, w = fr["best"], fr["worst"]
            rows.append(
                [
                    fr["name"],
                    f"0x{fr['id']:03X}",
                    str(fr["bytes"]),
                    f"{b['nominal']} ({b['stuff_nominal']})",
                    f"{b['data']} ({b['stuff_data']}) .. {w['data']} ({w['stuff_data']})",
                    f"{fr['best_us']:.2f} .. {fr['worst_us']:.2f}",
                    "per setpoint" if fr["per_setpoint"] else f"every {fr['period_s']:g} s",
                ]
            )
        lines += table(
            ["frame", "id", "bytes", "nominal bits", "data-phase bits", "time [us]", "sent"],
            rows,
            "llrrrrl",
        )
        lines.append("")
        lines.append(
            f"One setpoint's frames take {st['per_setpoint_us']['best']:.1f} .. "
            f"{st['per_setpoint_us']['worst']:.1f} us; the heartbeats take "
            f"{100 * st['cyclic_load']['worst']:.2f}% of the bus; load(r) = r x "
            f"T_setpoint + L_heartbeats, so the highest rate at 70% is "
            f"floor((0.70 - L_heartbeats) / T_setpoint)."
        )
        lines.append("")
    return lines


def _commissioning(c: Mapping[str, Any]) -> list[str]:
    lines = [
        "FF ratio = RMS following error with the feedforward off over with it on, per axis, "
        "whole run from rest, before and after identification (tests/bench/closed_loop_sim, "
        "or the bus: the pushed drives measured without a restart; 10 kHz cycle, 1 kHz "
        f"setpoints); goal after >= {c['goal']:g} on every axis.",
        "",
    ]
    rows = [
        [
            f"{r['drives']} ({r['variant']})",
            r["plant"],
            r.get("loop", "closed_loop_sim"),
            ", ".join(f"{x:.1f}" for x in r["before"]),
            ", ".join(f"{x:.0f}" for x in r["after"]),
            verdict(r["met"]),
        ]
        for r in c["cases"]
    ]
    lines += table(["drives", "plant", "loop", "before", "after", "goal"], rows)
    lines.append("")
    pushes = dict.fromkeys((r.get("loop", "closed_loop_sim"), r["push"]) for r in c["cases"])
    lines += [f"Push ({loop}): {push}." for loop, push in pushes]
    return lines


def _identification(c: Mapping[str, Any]) -> list[str]:
    lines = [
        f"{c['how']}; identification {c['wall_s']} s wall, {c['samples']} samples, "
        f"condition number {c['condition']:.4g}.",
        "",
    ]
    rows = []
    for r in c["noise"]:
        if not r["physical"]:
            rows.append([f"{r['noise_nm']:g}", "not physical", "", "", ""])
            continue
        cells = [f"{r['noise_nm']:g}"]
        for t in IDENT_TRAJECTORIES:
            cells += [
                f"{100 * r[t]['identified']:.3f} % (unconstrained "
                f"{100 * r[t].get('unconstrained', float('nan')):.3f} %, "
                f"nominal {100 * r[t]['nominal']:.2f} %)",
                f"{r[t]['ratio']:.0f}x",
            ]
        rows.append(cells)
    lines += table(
        [
            "torque noise [N*m]",
            "coning: RMS error / peak",
            "closer",
            "random_sines: RMS error / peak",
            "closer",
        ],
        rows,
    )
    lines.append("")
    lines.append(
        "The machine file is the fit constrained to physical values; unconstrained: the "
        "base parameters' own prediction. "
        "Goal: <= 0.5 % of peak and >= 5x closer than nominal. Following error on coning "
        "(RMS from 0.1 s), identified / true machine in the drives: "
        + ", ".join(f"{v:.3f}" for v in c["following_error_ratio"])
        + " (goal <= 1.5)."
    )
    return lines


# The sections with a heading of their own.
render_commissioning: Final = _section(
    "commissioning",
    "Commissioning (pm3r-hil commission: identification in the loop)",
    _commissioning,
)
render_identification: Final = _section(
    "identification",
    "Identification (pm3r-ident, plant ident_true.json, drives default.json)",
    _identification,
)


def render_closed_loop(doc: Mapping[str, Any]) -> list[str]:
    """The closed-loop goals: ratios side by side with the goals, the gain sweep, the step."""
    c = doc["closed_loop"]
    if not c.get("measured"):
        return [f"**Closed loop**: not measured: {c['reason']}.", ""]
    where = "bus in the User-mode Linux guest" if c["in_vm"] else "native vcan"
    lines = [
        f"**Closed loop** ({c['how']}: three {c['variant']} drives on the plant, "
        f"{c['rate_hz']:g} Hz setpoints, control cycle {c['cycle_us']} us, "
        f"{c['duration_s']:g} s per run, default gains; {where}). RMS following error (rad at "
        f"the motor) with feedforward over without, per axis, over the whole run from rest (the "
        f"trajectory faded in over {FROM_REST_S:g} s); from t = {c['settle_s']:g} s on beside it:",
        "",
    ]
    rows = []
    for r in c["goals"]:
        rows.append(
            [
                r["trajectory"],
                r["plant"],
                _ratios_text(r["ratio"]),
                _ratios_text(r["ratio_settled"]),
                f"1/{1 / r['goal']:.0f}",
                verdict(r["met"]),
            ]
        )
    lines += table(
        ["trajectory", "plant", "ratio per axis", "settled", "goal", "verdict"], rows, "llllll"
    )
    lines.append("")
    sweep = [
        [
            f"{r['kp']:g}",
            ", ".join(f"{x:.2e}" for x in r["rms_off"] if x is not None),
            ", ".join(f"{x:.2e}" for x in r["rms_on"] if x is not None),
            _ratios_text(r["ratio"]),
        ]
        for r in c["kp_sweep"]
    ]
    lines += [
        f"Against the position loop gain (coning, exact plant; plot {Path(c['kp_plot']).name}):",
        "",
        *table(["Kp [1/s]", "RMS FF off [rad]", "RMS FF on [rad]", "ratio"], sweep, "rlll"),
        "",
    ]
    x = c.get("cross_check") or {}
    if x.get("measured"):
        worst = x["worst_deviation"]
        lines += [
            "Cross-check: tests/bench/closed_loop_sim (the same drive library and plant core, no "
            f"bus) on the {len(x['cases'])} goal cases: the RMS following errors, FF off and on, "
            "every axis, differ from the bus runs' by at most "
            f"{'-' if worst is None else f'{100 * worst:.3f}%'} (goal <= "
            f"{100 * x['goal']:g}%: {verdict(x['met'])}).",
            "",
        ]
    else:
        lines += [f"Cross-check with closed_loop_sim: not run ({x.get('reason', '-')}).", ""]
    for h in c["step_halving"]:
        change = ", ".join("-" if x is None else f"{100 * x:.2f}%" for x in h["change"])
        lines.append(
            f"Plant step halved ({h['substeps'][0]} to {h['substeps'][1]} RK4 sub-steps per "
            f"cycle), {h['trajectory']}: ratios move by {change} (goal < 1%: "
            f"{verdict(h['met'])})."
        )
    lines.append("")
    return lines


def _ratios_text(ratio: Sequence[float | None]) -> str:
    return ", ".join("-" if x is None else f"1/{1 / x:.0f}" if x > 0 else "0" for x in ratio)


def render_safety(doc: Mapping[str, Any]) -> list[str]:
    s = doc["safety"]
    lines = ["**Safety**", ""]
    fuzz = s.get("fuzz")
    if fuzz is None:
        lines += [
            "fuzzing: no report (run `make fuzz` or `make test-fuzz` before `make bench`)",
            "",
        ]
    else:
        rows = [
            [name, fmt_int(r["execs"]), f"{r['seconds']:.0f}", str(r["crashes"]),
             str(r["sanitizer_findings"])]
            for name, r in fuzz["harnesses"].items()
        ]  # fmt: skip
        crashes = sum(r["crashes"] for r in fuzz["harnesses"].values())
        findings = sum(r["sanitizer_findings"] for r in fuzz["harnesses"].values())
        rows.append(["all", "", "", f"{crashes} (goal 0)", f"{findings} (goal 0)"])
        head = ["harness", "executions", "s", "crashes", "sanitizer findings"]
        lines += [f"fuzzing ({fuzz['source']}):", "", *table(head, rows, "lrrrr"), ""]
    h = s.get("sanitized_hil")
    lines.append(
        "HIL under UBSan (make test-hil's sanitizer pass; ASan cannot run in the guest): "
        f"{h['tests']} tests in "
        f"{h['seconds']:.0f} s, {'passed' if h['passed'] else 'FAILED'}, "
        f"{h['sanitizer_findings']} sanitizer findings (goal 0)"
        if h
        else "HIL under UBSan: no report (make test-hil writes build/hil-test/san/)"
    )
    for g in s.get("group_stop", []):
        if g.get("group_stop") == "lockstep":
            lines.append(
                f"group stop, lockstep: the others in FAULT {g.get('periods_after_first_missed')} "
                "setpoint periods after the first one the killed drive missed"
            )
        else:
            lines.append(
                f"group stop, real time at {g.get('rate_hz')} Hz: drive clock "
                f"{g.get('drive_clock_us_after_last_status')} us after the last status; host "
                f"clock {g.get('host_s_after_kill')} s after the kill"
            )
    if not s.get("group_stop"):
        lines.append(
            "group stop: no HIL results (make test-hil writes build/hil-test/results.jsonl)"
        )
    f = s.get("faults")
    lines.append(
        f"fault scenarios survived: {f['survived']} of {f['run']}"
        if f
        else "fault scenarios: no report (make faults)"
    )
    return [*lines, ""]
