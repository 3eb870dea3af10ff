"""`make bench`: the pm3r performance figures, measured side by side in one run.

Runs, in order, and keeps every raw result under --out (build/bench):
  host      tests/bench/bench_host: time per step of the float core (full and fast path), the
            fixed-point core (both paths) and the Eigen reference on the same inputs, and the
            accuracy of the cores against the reference (host.json); the same program under
            valgrind's callgrind for instructions per step (callgrind/)
  cortex-m  the vecrun images under QEMU -icount (tools/fw_icount.py's method) for
            instructions per step, and tools/fw_report.py's sizes and stack of the core and
            the drive image
  hil       `pm3r-hil run` (lockstep, three float drives) and its capture log (hil/)
  realtime  tools/bench_realtime.py: the 1 kHz real-time run's lateness, jitter, late and
            missed setpoints, the group stop's reaction, the bus's raw capacity (realtime/)
  closed-loop  the closed-loop goals with pm3r-plant (`pm3r-hil compare`, closed-loop/): RMS
            following error with feedforward over without, per axis, on coning and
            random_sines with the exact plant (goal 1/20) and the mismatched one (1/4); the
            same against the position loop gain (20 to 200 1/s, a plot); and with the plant's
            step halved (the ratios must move by less than 1%)
  can       tools/bench_canload.py on firmware/protocol/pm3r.dbc
then writes report.json and report.md and prints the tables. Every figure comes from this run.

    .venv/bin/python tools/bench_run.py --out DIR --bench-host PROG [options]; see --help.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib
import json
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any, Final

from pm3r_hil.canlog import read_candump
from pm3r_hil.goals import CLOSED_LOOP, TOLERANCES
from pm3r_hil.runner import FROM_REST_S, from_rest

TOOLS: Final = Path(__file__).resolve().parent
TOP: Final = TOOLS.parent
if str(TOOLS) not in sys.path:
    sys.path.insert(0, str(TOOLS))

import bench_canload  # noqa: E402
import bench_realtime  # noqa: E402

IMPLS: Final = ("f32_full", "f32_fast", "q31_full", "q31_fast", "ref")
IMPL_LABEL: Final = {
    "f32_full": "float core, full path",
    "f32_fast": "float core, fast path",
    "q31_full": "fixed-point core, full path",
    "q31_fast": "fixed-point core, fast path",
    "ref": "Eigen reference (double)",
}
# tools/NAME.py (the firmware engineers' scripts, not typed): imported by name.
FW_ICOUNT: Final[ModuleType] = importlib.import_module("fw_icount")
FW_REPORT: Final[ModuleType] = importlib.import_module("fw_report")
FW_TARGETS: Final[ModuleType] = importlib.import_module("fw_targets")
# Each CPU's folder, firmware/targets/CPU/target.mk: its name, variants and goals.
TARGET_FOLDERS: Final[dict[str, Any]] = dict(FW_TARGETS.load())
# Goals of the firmware issue, as those scripts hold them: instructions per step on the
# Cortex-M targets, flash of the core and its static data plus stack.
ICOUNT_GOALS: Final[dict[tuple[str, str], float]] = {
    key: float(goal) for key, goal in FW_ICOUNT.GOALS.items()
}
FLASH_GOALS: Final[dict[str, int]] = {k: int(v) for k, v in FW_REPORT.FLASH_GOALS.items()}
RAM_GOALS: Final[dict[str, int]] = {k: int(v) for k, v in FW_REPORT.RAM_GOALS.items()}
# The targets with both size goals.
GOAL_TARGETS: Final[tuple[str, ...]] = tuple(t for t in FLASH_GOALS if t in RAM_GOALS)
CPU_NAME: Final[dict[str, str]] = {cpu: str(t.name) for cpu, t in TARGET_FOLDERS.items()}
# Instructions of one whole control cycle of each drive image (interpolation, core fast path,
# servo setpoints, status packing): TARGET_GOAL_CYCLE of its CPU's folder.
DRIVE_CYCLE_GOALS: Final[dict[str, float]] = {
    str(t.drive): float(t.goal("CYCLE"))
    for t in TARGET_FOLDERS.values()
    if t.drive is not None and t.goal("CYCLE") is not None
}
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
# Accuracy: the rows of tests/support/vectors.h, grouped as the tolerances are:
# group -> (the tolerance that applies, the unit of the error as shown).
ACC_GROUPS: Final = (
    ("q", "q", "m"),
    ("qd", "kin", "of peak qd"),
    ("qdd", "kin", "of peak qdd"),
    ("qddd", "kin", "of peak qddd"),
    ("tau", "tau", "of peak tau"),
    ("tau parts", "tau", "of peak tau"),
    ("power", "power", "of peak tau x peak dtheta"),
)
# The tolerances and the closed-loop goals come from their one table (pm3r_hil.goals).
TOLERANCE: Final = {
    v: {"q": t.q_abs_m, "kin": t.kin_rel, "tau": t.tau_rel} for v, t in TOLERANCES.items()
}
# The closed-loop goals (issue 8): RMS following error with FF over without, every axis.
CL_GOAL: Final = CLOSED_LOOP.ratio
CL_GOAL_MISMATCH: Final = CLOSED_LOOP.ratio_mismatch
CL_STEP_GOAL: Final = CLOSED_LOOP.step_change  # relative change when the step is halved
CL_TRAJECTORIES: Final = ("coning", "random_sines")
CL_KP: Final = (20.0, 35.0, 50.0, 100.0, 200.0)  # 1/s; the drives' default is 50
CL_SUBSTEPS: Final = (4, 8)  # the plant's default and its step halved
# The bus runs against closed_loop_sim's (same drive library, same plant): relative, at most.
CL_SIM_AGREEMENT: Final = 0.01
MISMATCH: Final = TOP / "host" / "params" / "mismatch.json"
DEFAULT_MACHINE: Final = TOP / "host" / "params" / "default.json"
HIL_STATUS_IDS: Final = (0x101, 0x102, 0x103)
HIL_SETPOINT_ID: Final = 0x080


class BenchError(Exception):
    """A part of the benchmark could not be run."""


def run(cmd: Sequence[str], timeout: float, **kw: Any) -> subprocess.CompletedProcess[str]:
    try:
        res = subprocess.run(
            list(cmd), capture_output=True, text=True, timeout=timeout, check=False, **kw
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BenchError(f"{Path(cmd[0]).name}: {exc}") from exc
    if res.returncode != 0:
        tail = (res.stderr.strip() or res.stdout.strip())[-1500:]
        raise BenchError(f"{' '.join(cmd[:3])} ...: exit {res.returncode}: {tail}")
    return res


# ------------------------------------------------------------------------------ host


def spread(samples: Sequence[float]) -> dict[str, float]:
    q1, med, q3 = statistics.quantiles(samples, n=4, method="inclusive")
    return {
        "median": med,
        "q1": q1,
        "q3": q3,
        "iqr": q3 - q1,
        "min": min(samples),
        "max": max(samples),
        "n": float(len(samples)),
    }


def host_timing(bench_host: Path, out: Path, rate: float, reps: int, warmup: int) -> dict[str, Any]:
    path = out / "host.json"
    run(
        [
            str(bench_host),
            "--top",
            str(TOP),
            "--rate",
            repr(rate),
            "--reps",
            str(reps),
            "--warmup",
            str(warmup),
            "--json",
            str(path),
        ],
        timeout=1800,
    )
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    samples = doc["timing"]["samples_ns_per_step"]
    stats = {impl: spread(samples[impl]) for impl in IMPLS}
    ref = stats["ref"]["median"]
    for impl in IMPLS:
        stats[impl]["vs_ref"] = stats[impl]["median"] / ref
    doc["timing"]["stats"] = stats
    return doc


def parse_callgrind_dumps(folder: Path) -> dict[str, dict[int, int]]:
    """{impl: {steps: Ir}} from callgrind's dumps, each labelled "IMPL:STEPS"."""
    found: dict[str, dict[int, int]] = {}
    for dump in sorted(folder.glob("callgrind.out.*")):
        text = dump.read_text(encoding="utf-8", errors="replace")
        label = re.search(r"^desc: Trigger: Client Request: (\w+):(\d+)\s*$", text, re.M)
        total = re.search(r"^(?:summary|totals): (\d+)", text, re.M)
        if label and total:
            found.setdefault(label.group(1), {})[int(label.group(2))] = int(total.group(1))
    return found


def host_callgrind(bench_host: Path, out: Path, rate: float, valgrind: str) -> dict[str, Any]:
    folder = out / "callgrind"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    run(
        [
            valgrind,
            "--tool=callgrind",
            "--collect-atstart=no",
            f"--callgrind-out-file={folder}/callgrind.out",
            str(bench_host),
            "--top",
            str(TOP),
            "--rate",
            repr(rate),
            "--callgrind",
        ],
        timeout=3600,
    )
    dumps = parse_callgrind_dumps(folder)
    result: dict[str, Any] = {}
    for impl in IMPLS:
        got = dumps.get(impl, {})
        counted = [s for s in got if s > 0]
        if 0 not in got or len(counted) != 1:
            raise BenchError(f"callgrind: no pair of dumps for {impl} in {folder}")
        steps = counted[0]
        result[impl] = {
            "steps": steps,
            "ir_steps": got[steps],
            "ir_zero": got[0],
            "ir_per_step": (got[steps] - got[0]) / steps,
        }
    ref = result["ref"]["ir_per_step"]
    for impl in IMPLS:
        result[impl]["vs_ref"] = result[impl]["ir_per_step"] / ref
    return result


def acc_group(name: str) -> str | None:
    """The tolerance group of one comparator row (None: not judged, the indices)."""
    if name in ("q", "qd", "qdd", "qddd", "tau"):
        return name
    if name.startswith(("tau_cause", "tau_body")):
        return "tau parts"
    if name.startswith("power"):
        return "power"
    return None


def accuracy(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Worst error per variant, path and quantity over every trajectory, as a fraction of the
    trajectory's own scale (the tolerance's units) and as a fraction of the tolerance."""
    out: dict[str, Any] = {}
    for entry in doc["accuracy"]:
        key = f"{entry['variant']}_{entry['path']}"
        agg = out.setdefault(
            key,
            {
                "variant": entry["variant"],
                "path": entry["path"],
                "status_mismatch": 0,
                "groups": {},
            },
        )
        agg["status_mismatch"] += entry["status_mismatch"]
        tol = dict(TOLERANCE[entry["variant"]])
        tol["power"] = tol["tau"] + tol["kin"]
        for row in entry["rows"]:
            group = acc_group(row["name"])
            if group is None or not row["judged"]:
                continue
            unit = next(u for g, _, u in ACC_GROUPS if g == group)
            scale = tol[next(t for g, t, _ in ACC_GROUPS if g == group)]
            bound = row["bound"]
            ratio = row["worst"] / bound if bound > 0 else (math.inf if row["worst"] else 0.0)
            g = agg["groups"].get(group)
            if g is None or ratio > g["ratio"]:
                agg["groups"][group] = {
                    "worst": ratio * scale,
                    "tolerance": scale,
                    "ratio": ratio,
                    "unit": unit,
                    "row": row["name"],
                    "trajectory": entry["trajectory"],
                    "abs": row["worst"],
                    "abs_unit": row["unit"],
                    "abs_bound": bound,
                }
    for agg in out.values():
        agg["passed"] = agg["status_mismatch"] == 0 and all(
            g["ratio"] <= 1.0 for g in agg["groups"].values()
        )
    return out


# -------------------------------------------------------------------------- cortex-m


def drive_image(spec: str) -> dict[str, Any]:
    """One drive image: sizes, stack, and its own measurements under QEMU -icount."""
    report = FW_REPORT
    elf_s, board, variant = spec.rsplit(":", 2)
    elf = Path(elf_s)
    target = elf.name[len("drive_") : -len(".elf")]
    flash, ram = report.arm_size("arm-none-eabi-size", str(elf))
    pieces = report.map_sizes(Path(f"{elf}.map"))
    entry: dict[str, Any] = {
        "elf": str(elf.relative_to(TOP)) if elf.is_relative_to(TOP) else str(elf),
        "board": board,
        "variant": variant,
        "cpu": CPU_NAME.get(target.split("_")[0], target),
        "flash": flash,
        "ram": ram,
        "core_flash": pieces["core"]["flash"],
    }
    try:
        dis = report.Disassembly("arm-none-eabi-objdump", "arm-none-eabi-nm", str(elf))
        entry["stack"] = dis.depth("pm3r_target_main")
        # What the board's cycle interrupt runs (pm3r_cortexm_cycle: poll, then tick).
        entry["stack_cycle"] = max(dis.depth("pm3r_drive_poll"), dis.depth("pm3r_drive_tick"))
    except (ValueError, OSError, KeyError, RecursionError) as exc:
        entry["stack"] = None
        entry["stack_note"] = f"not measured: {exc}"
    run = subprocess.run(
        ["bash", str(TOP / "tools" / "qemu-run.sh"), "--icount", board, str(elf), "300"],
        capture_output=True,
        text=True,
        check=False,
    )
    if run.returncode != 0:
        raise BenchError(f"drive image {target} failed under QEMU (status {run.returncode})")
    measures: dict[str, int] = {}
    # Semihosted console output reaches QEMU's standard output or error, by version.
    for line in (run.stdout + "\n" + run.stderr).splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "measure":
            measures[parts[1]] = int(parts[2])
    if "cycle_mean" not in measures:
        raise BenchError(f"drive image {target} printed no measurements")
    entry["icount"] = measures
    return {"target": target, **entry}


def drive_images(drive_runs: Sequence[str]) -> dict[str, Any]:
    """Every drive image given, by target."""
    drives: dict[str, Any] = {}
    for spec in drive_runs:
        d = drive_image(spec)
        drives[d.pop("target")] = d
    return drives


def cortex_m(
    fw_build: Path, vecruns: Sequence[str], vectors: Path, calls: int, drive_elf: Path | None
) -> dict[str, Any]:
    icount, report = FW_ICOUNT, FW_REPORT
    targets: dict[str, Any] = {}
    for spec in vecruns:
        elf, board, variant = spec.rsplit(":", 2)
        target = Path(elf).name[len("vecrun_") : -len(".elf")]
        cpu = target.split("_")[0]
        entry: dict[str, Any] = {"board": board, "variant": variant, "cpu": CPU_NAME.get(cpu, cpu)}
        params = vectors.absolute() / f"{variant}.params"
        inputs = vectors.absolute() / f"{variant}_all.inputs"
        try:
            image = icount.Image(Path(elf).absolute(), board, params, inputs)
            r = icount.run_one(image, calls, 600)
        except RuntimeError as exc:
            raise BenchError(f"icount {target}: {exc}") from exc
        entry["icount"] = {
            k: r[k]
            for k in (
                "full",
                "fast",
                "overhead",
                "per_tick",
                "records",
                "of",
                "calls",
                "resolution",
            )
        }
        probe = fw_build / f"sizeprobe_{target}.elf"
        sizes = report.map_sizes(Path(f"{probe}.map"))
        pieces = ("core", "libgcc", "libm", "libc")
        stacks = {
            func: depth
            for func, depth, _ in report.stack_report(
                fw_build / target, probe, "arm-none-eabi-objdump", "arm-none-eabi-nm"
            )
        }
        full = max(d for f, d in stacks.items() if f.startswith("pm3r_ff_step_full"))
        fast = max(
            d
            for f, d in stacks.items()
            if f.startswith("pm3r_ff_step") and not f.startswith("pm3r_ff_step_full")
        )
        static = sum(sizes[p]["ram"] for p in pieces)
        flash = sum(sizes[p]["flash"] for p in pieces)
        entry["size"] = {
            "core_flash": sizes["core"]["flash"],
            "lib_flash": {p: sizes[p]["flash"] for p in pieces[1:]},
            "flash": flash,
            "static_ram": static,
            "stack_full": full,
            "stack_fast": fast,
            "stack_worst": max(stacks.values()),
            "ram": static + max(stacks.values()),
        }
        targets[target] = entry
    result: dict[str, Any] = {"targets": targets, "calls": calls}
    if drive_elf is not None and drive_elf.is_file():
        flash, ram = report.arm_size("arm-none-eabi-size", str(drive_elf))
        pieces_all = report.map_sizes(Path(f"{drive_elf}.map"))
        drive: dict[str, Any] = {
            "elf": str(drive_elf.relative_to(TOP))
            if drive_elf.is_relative_to(TOP)
            else str(drive_elf),
            "flash": flash,
            "ram": ram,
            "core_flash": pieces_all["core"]["flash"],
        }
        try:
            dis = report.Disassembly("arm-none-eabi-objdump", "arm-none-eabi-nm", str(drive_elf))
            depth = dis.depth("pm3r_target_main")
            drive["stack"] = depth
            drive["stack_note"] = (
                "the worst chain of direct calls from pm3r_target_main, read off the "
                "disassembly; calls through function pointers are not followed"
            )
        except (ValueError, OSError, KeyError, RecursionError) as exc:
            drive["stack"] = None
            drive["stack_note"] = f"not measured: {exc}"
        result["drive"] = drive
    else:
        result["drive"] = None
        result["drive_note"] = (
            "not built in this tree (firmware/app.mk's drive image "
            "build/fw/drive_m4f_f32.elf is not there)"
        )
    return result


# ------------------------------------------------------------------------------- hil


def candump_frames(path: Path) -> list[tuple[float, int, bytes]]:
    """The CAN FD frames of a candump log (pm3r_hil.canlog's reader): time, id, data."""
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in read_candump(path) if m.is_fd]


def percentile(values: Sequence[float], p: float) -> float:
    """Nearest-rank percentile (p in [0, 100])."""
    s = sorted(values)
    rank = max(1, math.ceil(p / 100.0 * len(s)))
    return s[rank - 1]


def latency_from_log(path: Path) -> dict[str, Any]:
    """Round trip per setpoint: from the Setpoint frame sent to the last of the three Status
    frames echoing its seq received, host clock, from the capture log."""
    sent: dict[int, float] = {}
    last: dict[int, float] = {}
    seen: dict[int, set[int]] = {}
    for t, ident, data in candump_frames(path):
        if len(data) < 2:
            continue
        seq = int.from_bytes(data[:2], "little")
        if ident == HIL_SETPOINT_ID:
            sent[seq] = t
        elif ident in HIL_STATUS_IDS and seq in sent:
            seen.setdefault(seq, set()).add(ident)
            last[seq] = max(t, last.get(seq, t))
    rtt = [last[s] - sent[s] for s in sent if len(seen.get(s, ())) == len(HIL_STATUS_IDS)]
    statuses = sum(len(v) for v in seen.values())
    return {
        "setpoints_logged": len(sent),
        "statuses_matched": statuses,
        "statuses_missing": len(HIL_STATUS_IDS) * len(sent) - statuses,
        "p50_s": percentile(rtt, 50) if rtt else None,
        "p99_s": percentile(rtt, 99) if rtt else None,
        "max_s": max(rtt) if rtt else None,
        "count": len(rtt),
    }


def hil(out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """`pm3r-hil run` in lockstep with three float drives, and its figures."""
    hil_cli: Path = args.hil_cli
    drive: Path | None = args.drive
    duration, rate, bus = float(args.hil_duration), float(args.hil_rate), str(args.hil_bus)
    folder = out / "hil"
    if drive is None or not drive.is_file():
        return {
            "measured": False,
            "reason": f"pm3r-drive is not built in this tree ({drive or 'no drive target'})",
        }
    if not hil_cli.is_file():
        return {"measured": False, "reason": f"{hil_cli} is not there"}
    shutil.rmtree(folder, ignore_errors=True)
    cmd = [
        str(hil_cli),
        "run",
        "--lockstep",
        "--variant",
        "f32",
        "--trajectory",
        "coning",
        "--rate",
        repr(rate),
        "--duration",
        repr(duration),
        "--drive",
        str(drive),
        "--bus",
        bus,
        "--out",
        str(folder),
        "--no-plots",
        "--quiet",
    ]
    env = dict(os.environ)
    env.setdefault("MPLCONFIGDIR", str(out / "mplconfig"))
    started = time.monotonic()
    try:
        res = subprocess.run(
            cmd, capture_output=True, text=True, timeout=1800, check=False, env=env
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"measured": False, "reason": f"pm3r-hil run did not finish: {exc}"}
    wall = time.monotonic() - started
    (out / "hil.log").write_text(res.stdout + res.stderr, encoding="utf-8")
    report_path = folder / "report.json"
    if not report_path.is_file():
        tail = (res.stderr.strip() or res.stdout.strip())[-800:]
        return {
            "measured": False,
            "reason": f"pm3r-hil run exit {res.returncode}: {tail}",
            "command": cmd,
        }
    doc: dict[str, Any] = json.loads(report_path.read_text(encoding="utf-8"))
    sent = int(doc["setpoints"]["sent"])
    stream = float(doc["timing_s"]["stream"])
    counters: dict[str, int] = {}
    for node in doc["drives"].values():
        start, end = node.get("counters_start") or {}, node.get("counters_end") or {}
        for k, v in end.items():
            if k != "setpoints":
                counters[k] = counters.get(k, 0) + int(v) - int(start.get(k, 0))
    log = folder / doc["files"]["capture_log"]
    lat = latency_from_log(log)
    reported = doc.get("latency_s")
    if isinstance(reported, dict) and {"p50", "p99"} <= set(reported):
        # the bridge's own figures, when it gives them, over the log's
        lat.update(p50_s=reported["p50"], p99_s=reported["p99"], source="report.json")
        if "max" in reported and "count" in reported:
            lat.update(max_s=reported["max"], count=reported["count"])
    else:
        lat["source"] = "capture log"
    # the bridge reports frames_lost and in_vm itself (hil/README.md); the capture log and
    # its output are the fallback for reports written before it did
    lost_reported = doc.get("frames_lost")
    statuses = sum(int(n["statuses"]) for n in doc["drives"].values())
    lost = (
        int(lost_reported)
        if lost_reported is not None
        else len(HIL_STATUS_IDS) * sent - statuses + len(doc["bad_frames"])
    )
    # where the bus was: report.json's in_vm when the bridge writes it, else what it printed
    said = doc.get("in_vm")
    in_vm = bool(said) if said is not None else "bus in the guest" in res.stdout + res.stderr
    return {
        "measured": True,
        "where": "User-mode Linux guest (vcan inside)" if in_vm else "native vcan",
        "in_vm": in_vm,
        "where_from": "report.json" if said is not None else "pm3r-hil run's output",
        "passed": bool(doc["passed"]),
        "exit": res.returncode,
        "trajectory": doc["config"]["trajectory"],
        "rate_hz": doc["config"]["rate_hz"],
        "timing": doc["config"]["timing"],
        "variant": doc["config"]["variant"],
        "setpoints": sent,
        "planned": int(doc["setpoints"]["planned"]),
        "stream_s": stream,
        "setpoints_per_s": sent / stream if stream > 0 else None,
        "latency": lat,
        "statuses": statuses,
        "frames_lost": lost,
        "timeout_at": doc["setpoints"]["timeout_at"],
        "counter_deltas": counters,
        "wall_s": wall,
        "report": str(report_path),
        "capture_log": str(log),
    }


# ----------------------------------------------------------------------- closed loop


def _compare(
    out: Path, args: argparse.Namespace, name: str, extra: Sequence[str]
) -> dict[str, Any]:
    """One `pm3r-hil compare` (no open-loop run, no plots) into out/closed-loop/NAME; its
    compare.json. BenchError if it left none."""
    folder = out / "closed-loop" / name
    shutil.rmtree(folder, ignore_errors=True)
    cmd = [
        str(args.hil_cli),
        "compare",
        "--no-open-loop",
        "--no-plots",
        "--quiet",
        "--rate",
        repr(float(args.hil_rate)),
        "--duration",
        repr(float(args.cl_duration)),
        "--cycle-rate",
        repr(float(args.cl_cycle_rate)),
        "--bus",
        str(args.hil_bus),
        "--drive",
        str(args.drive),
        "--out",
        str(folder),
        *extra,
    ]
    if args.plant is not None:
        cmd += ["--plant", str(args.plant)]
    env = dict(os.environ)
    env.setdefault("MPLCONFIGDIR", str(out / "mplconfig"))
    try:
        res = subprocess.run(
            cmd, capture_output=True, text=True, timeout=7200, check=False, env=env
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BenchError(f"pm3r-hil compare ({name}) did not finish: {exc}") from exc
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "compare.log").write_text(res.stdout + res.stderr, encoding="utf-8")
    path = folder / "compare.json"
    if not path.is_file():
        tail = (res.stderr.strip() or res.stdout.strip())[-800:]
        raise BenchError(f"pm3r-hil compare ({name}) exit {res.returncode}: {tail}")
    doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    doc["exit"] = res.returncode
    return doc


def _case_row(case: Mapping[str, Any]) -> dict[str, Any]:
    def rms(side: str) -> list[float | None]:
        doc = case.get(side) or {}
        return list((doc.get("following_error_rad") or {}).get("rms") or [None] * 3)

    return {
        "trajectory": case["trajectory"],
        "plant": Path(case["plant_params"]).name if case.get("plant_params") else "default.json",
        "kp": case.get("kp"),
        "substeps": case.get("substeps"),
        "rms_off": rms("off"),
        "rms_on": rms("on"),
        "ratio": case["ratio"],
        "ratio_settled": case.get("ratio_settled") or [None] * 3,
        "checks_passed": bool(case["passed"]),
    }


def _ratio(off: Sequence[float | None], on: Sequence[float | None]) -> list[float | None]:
    return [
        b / a if a is not None and b is not None and a > 0 else None
        for a, b in zip(off, on, strict=True)
    ]


def _sim_run(args: argparse.Namespace, folder: Path, name: str, opts: Sequence[str]) -> Any:
    cmd = [str(args.cl_sim), "--params", str(DEFAULT_MACHINE), "--rate", repr(args.hil_rate)]
    cmd += ["--duration", repr(float(args.cl_duration)), "--cycle-rate", repr(args.cl_cycle_rate)]
    cmd += [*opts, "--series", str(folder / f"{name}.csv")]
    res = run(cmd, timeout=1800)
    (folder / f"{name}.json").write_text(res.stdout, encoding="utf-8")
    try:
        doc = json.loads(res.stdout)
    except ValueError as exc:
        raise BenchError(
            f"closed_loop_sim {' '.join(opts)}: exit {res.returncode}: {res.stderr.strip()[-400:]}"
        ) from exc
    doc["exit"] = res.returncode
    return doc


def _sim_cases(
    out: Path, args: argparse.Namespace, name: str, cases: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """compare.json's shape, from tests/bench/closed_loop_sim: each case with FF off and on."""
    folder = out / "closed-loop" / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    rows = []
    for k, case in enumerate(cases):
        opts: list[str] = ["--trajectory", case["trajectory"]]
        if case.get("plant_params"):
            opts += ["--plant-params", str(case["plant_params"])]
        if case.get("kp") is not None:
            opts += ["--kp", f"{case['kp']:g}"]
        if case.get("substeps") is not None:
            opts += ["--substeps", str(case["substeps"])]
        docs = {
            ff: _sim_run(args, folder, f"{k}-ff-{ff}", [*opts, "--ff", ff]) for ff in ("off", "on")
        }

        def rms(doc: Mapping[str, Any], key: str) -> list[float | None]:
            return list(doc[key]["rms"])

        settled = {
            f"{ff}_settled": {"following_error_rad": d["following_error_settled_rad"]}
            for ff, d in docs.items()
        }
        rows.append(
            {
                **case,
                **docs,
                **settled,
                # The headline: the whole run, from rest.
                "ratio": _ratio(
                    rms(docs["off"], "following_error_rad"), rms(docs["on"], "following_error_rad")
                ),
                "ratio_settled": _ratio(
                    rms(docs["off"], "following_error_settled_rad"),
                    rms(docs["on"], "following_error_settled_rad"),
                ),
                "passed": all(d["exit"] == 0 for d in docs.values()),
            }
        )
    any_doc = rows[0]["on"] if rows else {}
    return {
        "in_vm": False,
        "cycle_us": any_doc.get("cycle_us"),
        "rate_hz": any_doc.get("rate_hz"),
        "duration_s": any_doc.get("duration_s"),
        "variant": any_doc.get("variant"),
        "settle_s": any_doc.get("settle_s"),
        "cases": rows,
    }


def _case_key(case: Mapping[str, Any]) -> tuple[str, str, float | None, int | None]:
    plant = Path(case["plant_params"]).name if case.get("plant_params") else DEFAULT_MACHINE.name
    kp, substeps = case.get("kp"), case.get("substeps")
    # closed_loop_sim's cases name the trajectory from_rest:S:NAME, compare's cases NAME (compare
    # starts from rest by itself).
    name = str(case["trajectory"])
    if name.startswith("from_rest:"):
        name = name.split(":", 2)[2]
    return (
        name,
        plant,
        float(kp) if kp is not None else None,
        int(substeps) if substeps is not None else None,
    )


def cross_check(bus: Mapping[str, Any], sim: Mapping[str, Any]) -> dict[str, Any]:
    """The bus runs' RMS following errors (FF off and on, every axis, from the settle time on)
    against closed_loop_sim's of the same cases: the same drive library and plant core without
    the bus, so in lockstep they must agree to CL_SIM_AGREEMENT (relative)."""
    sim_by = {_case_key(c): _case_row(c) for c in sim["cases"]}
    rows = []
    for case in bus["cases"]:
        b, key = _case_row(case), _case_key(case)
        s = sim_by.get(key)
        if s is None:
            continue
        pairs = [
            (x, y) for side in ("rms_off", "rms_on") for x, y in zip(b[side], s[side], strict=True)
        ]
        dev = [abs(x - y) / abs(y) if x is not None and y else None for x, y in pairs]
        worst = max((d for d in dev if d is not None), default=None)
        rows.append(
            {
                "trajectory": key[0],
                "plant": key[1],
                "worst_deviation": worst,
                "met": worst is not None and None not in dev and worst <= CL_SIM_AGREEMENT,
            }
        )
    worst_all = max(
        (r["worst_deviation"] for r in rows if r["worst_deviation"] is not None), default=None
    )
    return {
        "goal": CL_SIM_AGREEMENT,
        "cases": rows,
        "worst_deviation": worst_all,
        "met": bool(rows) and all(r["met"] for r in rows),
    }


def closed_loop(out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The closed-loop goals over the bus: `pm3r-hil compare` (the drives and pm3r-plant over
    vcan, native or in the guest, at the 10 kHz control cycle in lockstep; three calls, one
    guest boot each). With --cl-sim, tests/bench/closed_loop_sim runs the goal cases again
    without the bus, as the cross-check the bus runs must agree with."""
    if args.drive is None or not Path(args.drive).is_file():
        return {"measured": False, "reason": "pm3r-drive is not built in this tree"}
    if not Path(args.hil_cli).is_file():
        return {"measured": False, "reason": f"{args.hil_cli} is not there"}
    # Every closed-loop run starts from rest at home: the trajectory faded in (from_rest; compare
    # does so by default).
    goal_cases = [
        {"trajectory": from_rest(t), "plant_params": str(p), "kp": None, "substeps": None}
        for t in CL_TRAJECTORIES
        for p in (DEFAULT_MACHINE, MISMATCH)
    ]
    how = "pm3r-hil compare (the drives and pm3r-plant over vcan)"
    traj = [a for t in CL_TRAJECTORIES for a in ("--trajectory", t)]
    goals = _compare(
        out,
        args,
        "goals",
        [*traj, "--plant-params", str(DEFAULT_MACHINE), "--plant-params", str(MISMATCH)],
    )
    kp = _compare(
        out, args, "kp", ["--trajectory", "coning", *[a for k in CL_KP for a in ("--kp", f"{k:g}")]]
    )
    step = _compare(
        out, args, "step", [*traj, *[a for n in CL_SUBSTEPS for a in ("--substeps", str(n))]]
    )
    check: dict[str, Any] = {"measured": False, "reason": "no --cl-sim"}
    if args.cl_sim is not None and Path(args.cl_sim).is_file():
        check = {"measured": True, **cross_check(goals, _sim_cases(out, args, "sim", goal_cases))}
    rows = [_case_row(c) for c in goals["cases"]]
    for r in rows:
        goal = CL_GOAL_MISMATCH if r["plant"] == MISMATCH.name else CL_GOAL
        r["goal"] = goal
        r["met"] = all(x is not None and x <= goal for x in r["ratio"])
    sweep = [_case_row(c) for c in kp["cases"]]
    halving = []
    by_traj: dict[str, dict[int, dict[str, Any]]] = {}
    for c in step["cases"]:
        row = _case_row(c)
        by_traj.setdefault(row["trajectory"], {})[int(row["substeps"])] = row
    for name, rs in by_traj.items():
        a, b = rs.get(CL_SUBSTEPS[0]), rs.get(CL_SUBSTEPS[1])
        if a is None or b is None:
            continue
        change = [
            abs(y - x) / x if x is not None and y is not None and x > 0 else None
            for x, y in zip(a["ratio"], b["ratio"], strict=True)
        ]
        halving.append(
            {
                "trajectory": name,
                "substeps": list(CL_SUBSTEPS),
                "ratio": [a["ratio"], b["ratio"]],
                "change": change,
                "met": all(x is not None and x < CL_STEP_GOAL for x in change),
            }
        )
    plot = out / "closed-loop" / "kp.png"
    _sweep_plot(sweep, plot)
    return {
        "measured": True,
        "how": how,
        "settle_s": goals.get("settle_s"),
        "in_vm": bool(goals.get("in_vm")),
        "cycle_us": goals["cycle_us"],
        "rate_hz": goals["rate_hz"],
        "duration_s": goals["duration_s"],
        "variant": goals["variant"],
        "goals": rows,
        "kp_sweep": sweep,
        "step_halving": halving,
        "kp_plot": str(plot),
        "cross_check": check,
        "checks_passed": all(bool(c["passed"]) for d in (goals, kp, step) for c in d["cases"]),
    }


def _sweep_plot(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    from pm3r_hil.plots import GainPoint, write_gain_sweep_plot  # noqa: PLC0415

    points = []
    for r in rows:
        if r["kp"] is None or None in r["rms_off"] or None in r["rms_on"]:
            continue
        points.append(GainPoint(float(r["kp"]), tuple(r["rms_off"]), tuple(r["rms_on"])))
    if points:
        write_gain_sweep_plot(points, path, "coning")


def _ratios_text(ratio: Sequence[float | None]) -> str:
    return ", ".join("-" if x is None else f"1/{1 / x:.0f}" if x > 0 else "0" for x in ratio)


IDENT_TRUE: Final = TOP / "host" / "params" / "ident_true.json"
IDENT_NOISE: Final = (0.0, 1e-4, 1e-3)  # N*m, Gaussian torque noise added to the logged torques
IDENT_TRAJECTORIES: Final = ("coning", "random_sines")  # not the excitation


def identification(out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """pm3r-ident end to end on the host-side closed loop (closed_loop_sim: a 5 s excitation at
    the 10 kHz cycle is 50,000 lockstep cycles, far beyond what the VM carries in bench time):
    the drives on default.json, the plant on ident_true.json (masses, inertias, friction up to
    20 % off). Then the identified model's torque prediction on trajectories other than the
    excitation, against the plant's torques (the true machine's), for noise added to the
    logged torques; and the RMS following error on coning with the identified machine in the
    drives over that with the true one."""
    if args.cl_sim is None or not Path(args.cl_sim).is_file():
        return {"measured": False, "reason": "closed_loop_sim is not built"}
    # pm3r-ident's excitation comes from pm3r-ref: the bench is given it (make bench builds it
    # first), so that no run depends on one left in the tree by an earlier make target.
    if args.ref_cli is None or not Path(args.ref_cli).is_file():
        return {"measured": False, "reason": "pm3r-ref is not built (--ref-cli)"}
    from pm3r_hil import ident  # noqa: PLC0415
    from pm3r_hil.reference import Reference  # noqa: PLC0415

    folder = out / "ident"
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "pm3r_hil.ident", "--params", str(DEFAULT_MACHINE)]
    cmd += ["--plant-params", str(IDENT_TRUE), "--out", str(folder / "identified.json")]
    cmd += [
        "--report",
        str(folder / "report.json"),
        "--work",
        str(folder),
        "--sim",
        str(args.cl_sim),
    ]
    res = run(cmd, timeout=1800, env={**os.environ, "PM3R_REF_CLI": str(args.ref_cli)})
    wall = time.monotonic() - t0
    if res.returncode != 0:
        raise BenchError(f"pm3r-ident: exit {res.returncode}: {res.stderr.strip()[-400:]}")
    ref = Reference()
    truth, nominal = ref.load_params(IDENT_TRUE), ref.load_params(DEFAULT_MACHINE)
    states = {t: ident.trajectory_states(ref, t)[::2] for t in IDENT_TRAJECTORIES}
    noise_rows = []
    for sigma in IDENT_NOISE:
        path = folder / f"identified-noise-{sigma:g}.json"
        result = ident.fit_log(ref, DEFAULT_MACHINE, folder / "run", path, torque_noise=sigma)
        if result.machine is None:
            noise_rows.append({"noise_nm": sigma, "physical": False})
            continue
        row: dict[str, Any] = {
            "noise_nm": sigma,
            "physical": True,
            "condition": result.fit.condition,
        }
        for t, st in states.items():
            e_id = ident.prediction_error(ref, truth, result.machine, st)
            e_nom = ident.prediction_error(ref, truth, nominal, st)
            e_unc = ident.base_prediction_error(ref, truth, nominal, result.fit, st)
            row[t] = {
                "identified": e_id,
                "unconstrained": e_unc,
                "nominal": e_nom,
                "ratio": e_nom / e_id,
            }
        noise_rows.append(row)
    fe: dict[str, Any] = {}
    for name, machine in (
        ("identified", folder / "identified.json"),
        ("true", IDENT_TRUE),
        ("nominal", DEFAULT_MACHINE),
    ):
        r = run(
            [
                str(args.cl_sim),
                "--params",
                str(machine),
                "--plant-params",
                str(IDENT_TRUE),
                "--trajectory",
                "coning",
                "--cycle-rate",
                repr(args.cl_cycle_rate),
            ],
            timeout=1800,
        )
        try:
            fe[name] = json.loads(r.stdout)["following_error_settled_rad"]["rms"]
        except (ValueError, KeyError) as exc:
            raise BenchError(f"closed_loop_sim ({name}): exit {r.returncode}") from exc
    ratio = [a / b for a, b in zip(fe["identified"], fe["true"], strict=True)]
    doc = json.loads((folder / "report.json").read_text(encoding="utf-8"))
    return {
        "measured": True,
        "how": "tests/bench/closed_loop_sim, 5 s excitation, 10 kHz cycle",
        "wall_s": round(wall, 1),
        "condition": doc["condition_number"],
        "samples": doc["samples"],
        "noise": noise_rows,
        "following_error_rms": fe,
        "following_error_ratio": ratio,
    }


# FF off / FF on after identification, every axis (the table's FF on / FF off inverted).
COMMISSION_GOAL: Final = 1.0 / CLOSED_LOOP.ratio_identified


def commissioning(out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """`pm3r-hil commission` on closed_loop_sim, in full (--cl-duration measuring runs from rest,
    1 s in make bench, the 5 s excitation at the 10 kHz cycle): the FF on/off ratio before
    identification, after it with the identified machine in the drives. Plants: mismatch.json
    (drives default.json, f32) and one the tests do not tune to (tools/gen_mismatch.py on
    asymmetric.json, spread 0.15,0.5; q31 drives); and over the bus (pm3r-hil commission in
    one User-mode Linux guest, or native vcan: every step on the same three drive processes,
    the push to them running) on mismatch.json, when pm3r-drive and pm3r-plant are built."""
    if args.cl_sim is None or not Path(args.cl_sim).is_file():
        return {"measured": False, "reason": "closed_loop_sim is not built"}
    folder = out / "commission"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    other = folder / "asymmetric-mismatch.json"
    gen = [sys.executable, str(TOOLS / "gen_mismatch.py"), "--base"]
    gen += [str(TOP / "host/params/asymmetric.json"), "--spread", "0.15,0.5", "--out", str(other)]
    if run(gen, timeout=60).returncode != 0:
        raise BenchError("gen_mismatch.py failed")
    rows = []
    cases = [
        (DEFAULT_MACHINE, MISMATCH, "f32", ["--sim", str(args.cl_sim)]),
        (TOP / "host/params/asymmetric.json", other, "q31", ["--sim", str(args.cl_sim)]),
    ]
    if args.drive is not None and args.drive.is_file() and args.plant is not None:
        cases.append((DEFAULT_MACHINE, MISMATCH, "f32", ["--bus", str(args.hil_bus)]))
    for nominal, plant, variant, loop in cases:
        case = folder / f"{plant.stem}-{'sim' if '--sim' in loop else 'bus'}"
        cmd = [sys.executable, "-m", "pm3r_hil", "commission", "--params", str(nominal)]
        cmd += ["--plant-params", str(plant), "--out", str(case), *loop]
        cmd += ["--duration", repr(float(args.cl_duration)), "--rate", repr(args.hil_rate)]
        cmd += ["--cycle-rate", repr(args.cl_cycle_rate), "--variant", variant]
        t0 = time.monotonic()
        res = run(cmd, timeout=3600)
        try:
            rep = json.loads((case / "report.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BenchError(
                f"pm3r-hil commission: exit {res.returncode}: {res.stderr[-400:]}"
            ) from exc
        rows.append(
            {
                "drives": nominal.name,
                "plant": plant.name,
                "variant": variant,
                "loop": rep["loop"],
                "trajectory": rep["trajectory"],
                "before": rep["before"]["ff_ratio"],
                "after": rep["after"]["ff_ratio"],
                "push": rep["push"]["method"],
                "met": bool(rep["goal_met"]),
                "wall_s": round(time.monotonic() - t0, 1),
            }
        )
    return {"measured": True, "goal": COMMISSION_GOAL, "cases": rows}


def render_commissioning(doc: Mapping[str, Any]) -> list[str]:
    c = doc["commissioning"]
    lines = ["", "## Commissioning (pm3r-hil commission: identification in the loop)", ""]
    if not c.get("measured"):
        return [*lines, f"not measured: {c.get('reason')}"]
    lines.append(
        "FF ratio = RMS following error with the feedforward off over with it on, per axis, "
        "whole run from rest, before and after identification (tests/bench/closed_loop_sim, "
        "or the bus: the pushed drives measured without a restart; 10 kHz cycle, 1 kHz "
        f"setpoints); goal after >= {c['goal']:g} on every axis."
    )
    lines.append("")
    rows = [
        [
            f"{r['drives']} ({r['variant']})",
            r["plant"],
            r.get("loop", "closed_loop_sim"),
            ", ".join(f"{x:.1f}" for x in r["before"]),
            ", ".join(f"{x:.0f}" for x in r["after"]),
            "met" if r["met"] else "**MISSED**",
        ]
        for r in c["cases"]
    ]
    lines += table(["drives", "plant", "loop", "before", "after", "goal"], rows)
    lines.append("")
    pushes = dict.fromkeys((r.get("loop", "closed_loop_sim"), r["push"]) for r in c["cases"])
    lines += [f"Push ({loop}): {push}." for loop, push in pushes]
    return lines


def render_identification(doc: Mapping[str, Any]) -> list[str]:
    c = doc["identification"]
    lines = ["", "## Identification (pm3r-ident, plant ident_true.json, drives default.json)", ""]
    if not c.get("measured"):
        return [*lines, f"not measured: {c.get('reason')}"]
    lines.append(
        f"{c['how']}; identification {c['wall_s']} s wall, {c['samples']} samples, "
        f"condition number {c['condition']:.4g}."
    )
    lines.append("")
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
                "met" if r["met"] else "**MISSED**",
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
            f"{100 * x['goal']:g}%: {'met' if x['met'] else '**MISSED**'}).",
            "",
        ]
    else:
        lines += [f"Cross-check with closed_loop_sim: not run ({x.get('reason', '-')}).", ""]
    for h in c["step_halving"]:
        change = ", ".join("-" if x is None else f"{100 * x:.2f}%" for x in h["change"])
        lines.append(
            f"Plant step halved ({h['substeps'][0]} to {h['substeps'][1]} RK4 sub-steps per "
            f"cycle), {h['trajectory']}: ratios move by {change} (goal < 1%: "
            f"{'met' if h['met'] else '**MISSED**'})."
        )
    lines.append("")
    return lines


def observed_bus_bits(log: Path) -> dict[str, Any] | None:
    """The payloads really sent in the HIL run, stuffed exactly: the mean time of one
    setpoint's frames (Setpoint + 3 Status) at 1 / 5 Mbit/s."""
    if not log.is_file():
        return None
    per_id: dict[int, list[float]] = {}
    for _, ident, data in candump_frames(log):
        if ident == HIL_SETPOINT_ID or ident in HIL_STATUS_IDS:
            per_id.setdefault(ident, []).append(
                bench_canload.frame_bits_exact(ident, data).seconds()
            )
    if set(per_id) != {HIL_SETPOINT_ID, *HIL_STATUS_IDS}:
        return None
    per_setpoint = sum(statistics.fmean(v) for v in per_id.values())
    return {"per_setpoint_us": per_setpoint * 1e6, "frames": sum(len(v) for v in per_id.values())}


# ---------------------------------------------------------------------------- report


def fmt_int(x: float) -> str:
    return f"{x:,.0f}"


def goal_text(value: float, goal: float | None) -> str:
    if goal is None:
        return ""
    return f"{fmt_int(goal)}: {'met' if value <= goal else '**MISSED**'}"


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
                "met" if r["met"] else "**MISSED**",
            ]
        )
    x = c.get("cross_check") or {}
    if x.get("measured"):
        worst_x = x["worst_deviation"]
        rows.append(
            [
                "closed loop: the bus runs and closed_loop_sim agree to 1%",
                "-" if worst_x is None else f"{100 * worst_x:.3f}%",
                "met" if x["met"] else "**MISSED**",
            ]
        )
    for hv in c["step_halving"]:
        worst = max((x for x in hv["change"] if x is not None), default=math.nan)
        rows.append(
            [
                f"closed loop, {hv['trajectory']}: plant step halved moves the ratios < 1%",
                f"{100 * worst:.2f}%",
                "met" if hv["met"] else "**MISSED**",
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
                "met" if a["passed"] else "**MISSED**",
            ]
        )
    h = doc.get("hil") or {}
    if h.get("measured"):
        lost = h["frames_lost"]
        rows.append(["HIL: no frame lost", str(lost), "met" if lost == 0 else "**MISSED**"])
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
            mark = (
                "" if goal is None else f" (goal {fmt_int(goal)}: {'met' if met else '**MISSED**'})"
            )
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
                else f"{fmt_int(goal)}: {'met' if ic['cycle_mean'] <= goal else '**MISSED**'}; "
                f"{'met' if ic['cycle_status_mean'] <= goal else '**MISSED**'}"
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


def can_analysis(args: argparse.Namespace) -> dict[str, Any]:
    """bench_canload's bus load of the DBC and, where the reference library is known
    (PM3R_REF_LIB, as make bench sets it), the compact setpoint's quantisation cost on the
    default and the asymmetric machine: at the design rate (2.5 kHz), or at 100 Hz where the
    run samples more coarsely than 1 kHz (the smoke test), to stay quick there (a compact
    stream's steps must be under 32.768 ms, so not at the smoke test's 20 Hz)."""
    can = bench_canload.analyse(bench_canload.DEFAULT_DBC)
    lib = os.environ.get("PM3R_REF_LIB")
    if lib:
        rate = bench_canload.GOAL_RATE_HZ if args.rate >= 1000.0 else 100.0
        machines = [TOP / "host/params/default.json", TOP / "host/params/asymmetric.json"]
        can["quantisation"] = bench_canload.quantisation_cost(
            bench_canload.DEFAULT_DBC, Path(lib), machines, rate
        )
    return can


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


# ------------------------------------------------------------------------------ main


def git_meta() -> tuple[str, str]:
    def git(*args: str) -> str:
        res = subprocess.run(
            ["git", "-C", str(TOP), *args], capture_output=True, text=True, check=False
        )
        return res.stdout.strip() if res.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git(
        "status",
        "--porcelain",
        "--",
        "firmware/src/core",
        "firmware/include",
        "host/src",
        "host/include",
    )
    return commit, ", ".join(line[3:] for line in dirty.splitlines())


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder (build/bench)")
    ap.add_argument("--bench-host", type=Path, required=True, help="tests/bench/bench_host")
    ap.add_argument("--rate", type=float, default=1000.0, help="trajectory sampling, Hz")
    ap.add_argument("--reps", type=int, default=31)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--valgrind", default="valgrind")
    ap.add_argument(
        "--callgrind-rate",
        type=float,
        default=None,
        help="sampling rate under callgrind (default: --rate)",
    )
    ap.add_argument("--fw-build", type=Path, default=TOP / "build" / "fw")
    ap.add_argument("--vectors", type=Path, default=None, help="vecrun's vector files")
    ap.add_argument("--vecrun", action="append", default=[], metavar="ELF:BOARD:VARIANT")
    ap.add_argument("--icount-calls", type=int, default=2000)
    ap.add_argument("--drive-elf", type=Path, default=None)
    ap.add_argument(
        "--drive-run",
        action="append",
        default=[],
        metavar="ELF:BOARD:VARIANT",
        help="a drive image to measure (firmware/app.mk's DRIVE_RUNS)",
    )
    ap.add_argument("--hil-cli", type=Path, default=TOP / ".venv" / "bin" / "pm3r-hil")
    ap.add_argument("--drive", type=Path, default=None, help="pm3r-drive; none: HIL not run")
    ap.add_argument("--hil-duration", type=float, default=2.0, help="s of trajectory")
    ap.add_argument("--hil-rate", type=float, default=1000.0, help="setpoints per s of trajectory")
    ap.add_argument("--hil-bus", choices=("auto", "native", "vm"), default="auto")
    ap.add_argument("--rt-rate", type=float, default=1000.0, help="real time: setpoints per s")
    ap.add_argument("--rt-duration", type=float, default=2.0, help="real time: s of stream")
    ap.add_argument("--plant", type=Path, default=None, help="pm3r-plant (closed loop)")
    ap.add_argument("--ref-cli", type=Path, default=None, help="pm3r-ref (identification)")
    ap.add_argument("--cl-duration", type=float, default=1.0, help="closed loop: s per run")
    ap.add_argument("--cl-cycle-rate", type=float, default=10000.0, help="closed loop: Hz")
    ap.add_argument(
        "--cl-sim", type=Path, default=None, help="tests/bench/closed_loop_sim (closed loop)"
    )
    ap.add_argument(
        "--skip",
        action="append",
        default=[],
        metavar="PART=REASON",
        help="leave a part (host, callgrind, cortex-m, hil, realtime, closed-loop) out, saying why",
    )
    return ap.parse_args(argv)


# Lines of a harness's log that are a sanitizer's finding (libFuzzer runs them under both).
SANITIZER_MARKS: Final = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:")


def _fuzz_part(build: Path) -> dict[str, Any] | None:
    """Executions and crashes per harness, and sanitizer findings in their logs, from the last
    `make fuzz` (build/fuzz) or, failing that, `make test-fuzz` (build/fuzz/test)."""
    for folder, source in (
        (build / "fuzz", "make fuzz"),
        (build / "fuzz" / "test", "make test-fuzz"),
    ):
        report = folder / "report.json"
        if not report.is_file():
            continue
        harnesses = json.loads(report.read_text())
        rows = {}
        for name, r in sorted(harnesses.items()):
            log = folder / f"{name}.log"
            text = log.read_text(errors="replace") if log.is_file() else ""
            findings = sum(text.count(m) for m in SANITIZER_MARKS)
            rows[name] = {
                "execs": int(r["execs"]),
                "seconds": float(r["seconds"]),
                "crashes": int(r["crashes"]),
                "sanitizer_findings": findings,
            }
        return {"source": source, "report": str(report), "harnesses": rows}
    return None


def safety(build: Path) -> dict[str, Any]:
    """The safety figures from what the other runs left in build/: fuzzing (goal 0 crashes, 0
    sanitizer findings), the group stop's reaction in the HIL suite, the fault scenarios."""
    doc: dict[str, Any] = {"fuzz": _fuzz_part(build), "group_stop": [], "faults": None}
    doc["sanitized_hil"] = None
    san = build / "hil-test" / "san" / "sanitizer.json"  # tests/hil/passes.py
    if san.is_file():
        s = json.loads(san.read_text())
        doc["sanitized_hil"] = {
            "tests": len(s.get("tests", [])),
            "seconds": float(s.get("seconds", 0.0)),
            "passed": s.get("pytest_status") == 0,
            "sanitizer_findings": int(s.get("sanitizer_findings", 0)),
            "report": str(san),
        }
    results = build / "hil-test" / "results.jsonl"
    if results.is_file():
        for line in results.read_text().splitlines():
            item = json.loads(line) if line.strip() else {}
            if isinstance(item, dict) and "group_stop" in item:
                doc["group_stop"].append(item)
    faults = build / "faults" / "report.json"
    if faults.is_file():
        f = json.loads(faults.read_text())
        scenarios = f.get("scenarios", []) if isinstance(f, dict) else []
        passed = sum(1 for x in scenarios if str(x.get("verdict", "")).upper() == "PASS")
        doc["faults"] = {"run": len(scenarios), "survived": passed, "report": str(faults)}
    return doc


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


def collect(args: argparse.Namespace) -> dict[str, Any]:
    """Runs every part that is not skipped; the document of report.json."""
    skip = dict(s.split("=", 1) if "=" in s else (s, "skipped") for s in args.skip)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    commit, dirty = git_meta()
    load = os.getloadavg()
    doc: dict[str, Any] = {
        "format": 1,
        "meta": {
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "commit": commit,
            "dirty": dirty,
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "load_start": f"{load[0]:.2f}",
            "python": platform.python_version(),
            "kernel": platform.release(),
        },
    }
    problems: list[str] = []

    def part(name: str, fn: Any, *a: Any) -> Any:
        if name in skip:
            doc.setdefault("skipped", {})[name] = skip[name]
            print(f"bench: {name}: skipped ({skip[name]})", file=sys.stderr)
            return None
        t0 = time.monotonic()
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        try:
            value = fn(*a)
        except BenchError as exc:
            problems.append(f"{name}: {exc}")
            print(f"bench: {name}: FAILED: {exc}", file=sys.stderr)
            return None
        doc.setdefault("seconds", {})[name] = round(time.monotonic() - t0, 1)
        return value

    host_doc = part("host", host_timing, args.bench_host, out, args.rate, args.reps, args.warmup)
    if host_doc is not None:
        doc["meta"]["compiler"] = host_doc.get("compiler", "")
        doc["accuracy"] = accuracy(host_doc)
        doc["host"] = {k: v for k, v in host_doc.items() if k != "accuracy"}
        doc["accuracy_raw"] = host_doc["accuracy"]
    doc["callgrind"] = part(
        "callgrind",
        host_callgrind,
        args.bench_host,
        out,
        args.callgrind_rate or args.rate,
        args.valgrind,
    )
    if args.vecrun:
        vectors = args.vectors or out / "vectors"
        doc["cortex_m"] = part(
            "cortex-m",
            cortex_m,
            args.fw_build,
            args.vecrun,
            vectors,
            args.icount_calls,
            args.drive_elf,
        )
        if doc["cortex_m"] is not None and args.drive_run:
            doc["cortex_m"]["drives"] = part("drive images", drive_images, args.drive_run)
    elif "cortex-m" not in skip:
        problems.append("cortex-m: no --vecrun image given")
    if "hil" in skip:
        doc["hil"] = {"measured": False, "reason": skip["hil"]}
    else:
        doc["hil"] = part("hil", hil, out, args)
    for key, name, fn in (
        ("realtime", "realtime", bench_realtime.collect),
        ("closed_loop", "closed-loop", closed_loop),
        ("identification", "identification", identification),
        ("commissioning", "commissioning", commissioning),
    ):
        doc[key] = (
            {"measured": False, "reason": skip[name]} if name in skip else part(name, fn, out, args)
        )
    can = part("can", can_analysis, args)
    if can is not None:
        hil_doc = doc.get("hil") or {}
        if hil_doc.get("measured"):
            can["observed"] = observed_bus_bits(Path(hil_doc["capture_log"]))
        doc["can"] = can
    doc["safety"] = part("safety", safety, TOP / "build")
    doc["meta"]["seconds"] = round(time.monotonic() - started, 1)
    doc["meta"]["load_end"] = f"{os.getloadavg()[0]:.2f}"
    doc["problems"] = problems
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    out: Path = args.out
    doc = collect(args)
    problems: list[str] = doc["problems"]
    summary, details = render(doc)
    md = ["# pm3r benchmarks (`make bench`)", "", *summary]
    if problems:
        md += ["## Parts that failed", "", *[f"- {p}" for p in problems], ""]
    md += details
    md.append(
        f"Everything above was measured in this run ({doc['meta']['seconds']:.0f} s; "
        f"load average {doc['meta']['load_start']} at the start, "
        f"{doc['meta']['load_end']} at the end). Raw results: report.json, host.json, "
        "callgrind/, hil/."
    )
    (out / "report.json").write_text(
        json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8"
    )
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    print("\n".join(summary))
    for p in problems:
        print(f"FAILED: {p}")
    print(f"report: {out / 'report.md'} and report.json ({doc['meta']['seconds']:.0f} s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
