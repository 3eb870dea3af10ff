"""`make bench`'s collectors: each part runs its programs and reads what they wrote into a piece
of report.json's document; `collect` runs every part that is not skipped. The parts (the
module docstring of tools/bench_run.py says what each measures):

  host, callgrind  tests/bench/bench_host, timed and under valgrind's callgrind
  cortex-m         the vecrun images under QEMU -icount, the sizes and stacks, the drive images
  hil              `pm3r-hil run --lockstep` and its capture log
  realtime         tools/bench_realtime.py
  closed-loop      `pm3r-hil compare` over the bus, cross-checked with closed_loop_sim
  identification   pm3r-ident on closed_loop_sim
  commissioning    `pm3r-hil commission` on closed_loop_sim
  can              tools/bench_canload.py on the DBC
  safety           what the fuzzers, the HIL suite and make faults left in build/
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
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
from typing import Any, Final

import bench_canload
import bench_realtime

from bench import goals
from bench.common import (
    CPU_NAME,
    DEFAULT_MACHINE,
    FW_ICOUNT,
    FW_REPORT,
    IDENT_TRAJECTORIES,
    IMPLS,
    MISMATCH,
    PARAMS,
    TOOLS,
    TOP,
    BenchError,
    exit_text,
    pm3r_hil,
    run,
    run_logged,
)
from pm3r_hil.can.candump import read_candump
from pm3r_hil.can.protocol import NODES, Protocol
from pm3r_hil.check.report import percentile
from pm3r_hil.run.records import from_rest

# The frames of one setpoint in the verification profile, from the DBC.
_PROTOCOL: Final = Protocol()
HIL_SETPOINT_ID: Final = _PROTOCOL.setpoint.frame_id
HIL_STATUS_IDS: Final = tuple(_PROTOCOL.status[n].frame_id for n in NODES)
CL_TRAJECTORIES: Final = ("coning", "random_sines")
CL_KP: Final = (20.0, 35.0, 50.0, 100.0, 200.0)  # 1/s; the drives' default is 50
CL_SUBSTEPS: Final = (4, 8)  # the plant's default and its step halved
IDENT_TRUE: Final = PARAMS / "ident_true.json"
IDENT_NOISE: Final = (0.0, 1e-4, 1e-3)  # N*m, Gaussian torque noise added to the logged torques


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
    res = subprocess.run(
        ["bash", str(TOOLS / "qemu-run.sh"), "--icount", board, str(elf), "300"],
        capture_output=True,
        text=True,
        check=False,
    )
    if res.returncode != 0:
        raise BenchError(f"drive image {target} failed under QEMU (status {res.returncode})")
    measures: dict[str, int] = {}
    # Semihosted console output reaches QEMU's standard output or error, by version.
    for line in (res.stdout + "\n" + res.stderr).splitlines():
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
    """The CAN FD frames of a candump log (pm3r_hil.can.candump's reader): time, id, data."""
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in read_candump(path) if m.is_fd]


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
    folder = out / "hil"
    if drive is None or not drive.is_file():
        return {
            "measured": False,
            "reason": f"pm3r-drive is not built in this tree ({drive or 'no drive target'})",
        }
    if not hil_cli.is_file():
        return {"measured": False, "reason": f"{hil_cli} is not there"}
    shutil.rmtree(folder, ignore_errors=True)
    options = ("--lockstep", "--variant", "f32", "--trajectory", "coning")
    cmd = pm3r_hil(args, "run", folder, (args.hil_rate, args.hil_duration), *options)
    started = time.monotonic()
    try:
        res = run_logged(cmd, "pm3r-hil run", out / "hil.log", out, timeout=1800)
    except BenchError as exc:
        return {"measured": False, "reason": str(exc)}
    wall = time.monotonic() - started
    report_path = folder / "report.json"
    if not report_path.is_file():
        return {"measured": False, "reason": exit_text("pm3r-hil run", res), "command": cmd}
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
    options = ["--no-open-loop", "--cycle-rate", repr(float(args.cl_cycle_rate)), *extra]
    if args.plant is not None:
        options += ["--plant", str(args.plant)]
    cmd = pm3r_hil(args, "compare", folder, (args.hil_rate, args.cl_duration), *options)
    what = f"pm3r-hil compare ({name})"
    res = run_logged(cmd, what, folder / "compare.log", out, timeout=7200)
    path = folder / "compare.json"
    if not path.is_file():
        raise BenchError(exit_text(what, res))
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
        return json.loads(res.stdout)
    except ValueError as exc:
        raise BenchError(
            f"closed_loop_sim {' '.join(opts)}: no JSON: {res.stderr.strip()[-400:]}"
        ) from exc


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
                # Both runs exited 0: run() raises otherwise.
                "passed": True,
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
    the bus, so in lockstep they must agree to goals.CL_SIM_AGREEMENT (relative)."""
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
                "met": goals.sim_agrees(dev),
            }
        )
    worst_all = max(
        (r["worst_deviation"] for r in rows if r["worst_deviation"] is not None), default=None
    )
    return {
        "goal": goals.CL_SIM_AGREEMENT,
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
    runs = _compare(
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
        check = {"measured": True, **cross_check(runs, _sim_cases(out, args, "sim", goal_cases))}
    rows = [_case_row(c) for c in runs["cases"]]
    for r in rows:
        r["goal"] = goals.ff_ratio_goal(r["plant"])
        r["met"] = goals.ff_ratio_met(r["ratio"], r["goal"])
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
                "met": goals.step_change_met(change),
            }
        )
    plot = out / "closed-loop" / "kp.png"
    _sweep_plot(sweep, plot)
    return {
        "measured": True,
        "how": how,
        "settle_s": runs.get("settle_s"),
        "in_vm": bool(runs.get("in_vm")),
        "cycle_us": runs["cycle_us"],
        "rate_hz": runs["rate_hz"],
        "duration_s": runs["duration_s"],
        "variant": runs["variant"],
        "goals": rows,
        "kp_sweep": sweep,
        "step_halving": halving,
        "kp_plot": str(plot),
        "cross_check": check,
        "checks_passed": all(bool(c["passed"]) for d in (runs, kp, step) for c in d["cases"]),
    }


def _sweep_plot(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    from pm3r_hil.check.plots import GainPoint, write_gain_sweep_plot  # noqa: PLC0415

    points = []
    for r in rows:
        if r["kp"] is None or None in r["rms_off"] or None in r["rms_on"]:
            continue
        points.append(GainPoint(float(r["kp"]), tuple(r["rms_off"]), tuple(r["rms_on"])))
    if points:
        write_gain_sweep_plot(points, path, "coning")


# ---------------------------------------------------------------------- identification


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
    from pm3r_hil.ident import identify  # noqa: PLC0415
    from pm3r_hil.model.reference import Reference  # noqa: PLC0415

    folder = out / "ident"
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "pm3r_hil.ident.identify", "--params", str(DEFAULT_MACHINE)]
    cmd += ["--plant-params", str(IDENT_TRUE), "--out", str(folder / "identified.json")]
    cmd += [
        "--report",
        str(folder / "report.json"),
        "--work",
        str(folder),
        "--sim",
        str(args.cl_sim),
    ]
    run(cmd, timeout=1800, env={**os.environ, "PM3R_REF_CLI": str(args.ref_cli)})
    wall = time.monotonic() - t0
    ref = Reference()
    truth, nominal = ref.load_params(IDENT_TRUE), ref.load_params(DEFAULT_MACHINE)
    states = {t: identify.trajectory_states(ref, t)[::2] for t in IDENT_TRAJECTORIES}
    noise_rows = []
    for sigma in IDENT_NOISE:
        path = folder / f"identified-noise-{sigma:g}.json"
        result = identify.fit_log(ref, DEFAULT_MACHINE, folder / "run", path, torque_noise=sigma)
        if result.machine is None:
            noise_rows.append({"noise_nm": sigma, "physical": False})
            continue
        row: dict[str, Any] = {
            "noise_nm": sigma,
            "physical": True,
            "condition": result.fit.condition,
        }
        for t, st in states.items():
            e_id = identify.prediction_error(ref, truth, result.machine, st)
            e_nom = identify.prediction_error(ref, truth, nominal, st)
            e_unc = identify.base_prediction_error(ref, truth, nominal, result.fit, st)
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
            raise BenchError(f"closed_loop_sim ({name}): no following error: {exc}") from exc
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


# ----------------------------------------------------------------------- commissioning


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
    gen += [str(PARAMS / "asymmetric.json"), "--spread", "0.15,0.5", "--out", str(other)]
    run(gen, timeout=60)
    rows = []
    cases = [
        (DEFAULT_MACHINE, MISMATCH, "f32", ["--sim", str(args.cl_sim)]),
        (PARAMS / "asymmetric.json", other, "q31", ["--sim", str(args.cl_sim)]),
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
            raise BenchError(f"pm3r-hil commission: no report: {exc}: {res.stderr[-400:]}") from exc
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
    return {"measured": True, "goal": goals.COMMISSION_GOAL, "cases": rows}


# ------------------------------------------------------------------------------- can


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
        machines = [DEFAULT_MACHINE, PARAMS / "asymmetric.json"]
        can["quantisation"] = bench_canload.quantisation_cost(
            bench_canload.DEFAULT_DBC, Path(lib), machines, rate
        )
    return can


# ------------------------------------------------------------------------------ meta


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


# ---------------------------------------------------------------------------- safety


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


# --------------------------------------------------------------------------- collect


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
        doc["accuracy"] = goals.accuracy(host_doc)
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
