"""`make bench`'s real-time section (tools/bench/collect.py and render.py call its collect and
render; a part of its own, as the command that measures the bus's raw capacity inside the guest
is this file).

  run       `pm3r-hil run --realtime --rate 1000 --duration 2` (canplayer streams, candump
            records, kernel time stamps: docs/protocol.md "Real time, end to end") and its
            report.json's realtime_s: setpoint departure lateness against the schedule, the
            arrival jitter, each drive's status lateness, setpoints late or missed (goal 0),
            the recorder's drops
  group stop  the HIL suite's real-time group stop at 1 kHz (tests/hil/test_group_stop.py
            writes it to build/hil-test/results.jsonl when make test-hil runs): how long past
            the killed drive's last status the others stopped, on their clocks
  capacity  where the bus is (natively or in the guest, `pm3r-hil vm --native-if-possible`):
            CAN FD frames per second between C programs (cangen into candump) and through
            python-can (one process sending on one socket and receiving on another)

    python3 tools/bench_realtime.py capacity --channel vcan2 [--frames N]   (prints JSON)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final

from bench.common import TOP, exit_text, pm3r_hil, run_logged

RESULTS: Final = TOP / "build" / "hil-test" / "results.jsonl"
CAPACITY_FRAMES: Final = 20000
CAPACITY_CHANNEL: Final = "vcan2"


# --------------------------------------------------------------------------- capacity


def capacity_c(channel: str, frames: int) -> dict[str, Any]:
    """cangen sending 64-byte CAN FD frames back to back, candump receiving (8 MiB buffer):
    frames/s that arrived, and how many of the sent did not."""
    with tempfile.TemporaryDirectory() as work:
        dump = Path(work) / "dump.log"
        with dump.open("w") as out:
            rec = subprocess.Popen(
                ["candump", "-L", "-r", str(8 * 1024 * 1024), channel], stdout=out
            )
        try:
            time.sleep(0.3)
            t0 = time.monotonic()
            subprocess.run(
                ["cangen", channel, "-g", "0", "-I", "123", "-L", "64", "-f", "-n", str(frames)],
                check=True,
                timeout=120,
            )
            sent_s = time.monotonic() - t0
            time.sleep(0.5)
        finally:
            rec.send_signal(2)
            rec.wait(timeout=10)
        stamps = [
            float(line[1 : line.index(")")])
            for line in dump.read_text(encoding="ascii", errors="replace").splitlines()
            if line.startswith("(")
        ]
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    return {
        "sent": frames,
        "received": len(stamps),
        "send_s": sent_s,
        "frames_per_s": (len(stamps) - 1) / span if span > 0 else None,
    }


def capacity_python(channel: str, frames: int) -> dict[str, Any]:
    """python-can: one process sends a CAN FD frame on one socket and takes it from a second,
    frame by frame (the bridge's send and receive loop): frames/s."""
    import can  # noqa: PLC0415  (inside the guest only)

    msg = can.Message(arbitration_id=0x123, data=bytes(64), is_fd=True, is_extended_id=False)
    with (
        can.Bus(interface="socketcan", channel=channel, fd=True) as tx,
        can.Bus(interface="socketcan", channel=channel, fd=True) as rx,
    ):
        got = 0
        t0 = time.monotonic()
        for _ in range(frames):
            tx.send(msg)
            if rx.recv(timeout=1.0) is not None:
                got += 1
        span = time.monotonic() - t0
    return {"sent": frames, "received": got, "frames_per_s": got / span if span > 0 else None}


def capacity_here(channel: str, frames: int) -> dict[str, Any]:
    return {
        "c": capacity_c(channel, frames),
        "python_can": capacity_python(channel, max(1, frames // 4)),
    }


# --------------------------------------------------------------------------- collect


def _run(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    folder = out / "realtime"
    stream = (args.rt_rate, args.rt_duration)
    cmd = pm3r_hil(args, "run", folder, stream, "--realtime", "--trajectory", "coning")
    res = run_logged(cmd, "pm3r-hil run --realtime", out / "realtime.log", out, timeout=1800)
    report = folder / "report.json"
    if not report.is_file():
        return {"measured": False, "reason": exit_text("pm3r-hil run", res)}
    doc: dict[str, Any] = json.loads(report.read_text(encoding="utf-8"))
    return {
        "measured": doc.get("realtime_s") is not None,
        "reason": "no real-time figures in report.json",
        "passed": bool(doc["passed"]),
        "in_vm": bool(doc.get("in_vm")),
        "timing": doc["config"].get("realtime"),
        "figures": doc.get("realtime_s"),
        "setpoints": doc["setpoints"]["sent"],
        "report": str(report),
    }


def _group_stop(path: Path) -> dict[str, Any] | None:
    """The newest real-time 1 kHz group stop the HIL suite wrote, if any."""
    if not path.is_file():
        return None
    found = None
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and row.get("group_stop") == "realtime_1khz":
            found = row
    return found


def _capacity(args: argparse.Namespace) -> dict[str, Any]:
    py = sys.executable
    inner = [py, str(Path(__file__).resolve()), "capacity", "--channel", CAPACITY_CHANNEL]
    # The guest has the interfaces it is given (vcan0 and vcan1 by default): this one.
    vm = [py, "-m", "pm3r_hil", "vm", "--native-if-possible", "--channel", CAPACITY_CHANNEL]
    cmd = [*vm, "--timeout", "600", "--", *inner]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900, check=False)
    for line in reversed(res.stdout.splitlines()):
        if line.startswith("{"):
            value: dict[str, Any] = json.loads(line)
            return value
    tail = (res.stderr.strip() or res.stdout.strip())[-600:]
    return {"error": f"exit {res.returncode}: {tail}"}


def collect(out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The section's document: the run, the group stop, the capacity."""
    if args.drive is None or not Path(args.drive).is_file():
        return {"measured": False, "reason": f"pm3r-drive is not built ({args.drive})"}
    doc = _run(args, out)
    doc["group_stop"] = _group_stop(RESULTS)
    doc["capacity"] = _capacity(args)
    doc["load"] = f"{os.getloadavg()[0]:.2f}"
    return doc


# --------------------------------------------------------------------------- render


def _ms(stats: Mapping[str, Any] | None) -> list[str]:
    if not stats:
        return ["-", "-", "-"]
    return [f"{stats[k] * 1e3:.2f}" for k in ("p50", "p99", "max")]


def _goal0(n: int) -> str:
    return str(n) if n == 0 else f"{n} **(goal 0)**"


def render(doc: Mapping[str, Any]) -> list[str]:
    """Markdown lines of the section."""
    rt = doc.get("realtime")
    if not rt:
        return []
    if not rt.get("measured"):
        return [f"**Real time**: not measured: {rt.get('reason')}.", ""]
    f = rt["figures"]
    t = rt.get("timing") or {}
    lines = [
        f"**Real time** (`pm3r-hil run --realtime`, {t.get('rate_hz', 0):g} Hz, drives' cycle "
        f"{t.get('cycle_us', '?')} us, lead {t.get('lead_ms', '?')} ms, host allowed "
        f"{t.get('jitter_ms', '?')} ms late; the bus "
        + ("in the guest" if rt.get("in_vm") else "where pm3r-hil found it")
        + f"; load {rt.get('load')}; canplayer streams, candump records with the kernel's "
        f"time stamps; checks {'passed' if rt.get('passed') else '**failed**'})",
        "",
        "| figure (ms) | p50 | p99 | max |",
        "| --- | ---: | ---: | ---: |",
        "| setpoint departure lateness | " + " | ".join(_ms(f["departure_late"])) + " |",
        "| arrival jitter (step less the period) | " + " | ".join(_ms(f["arrival_jitter"])) + " |",
    ]
    for node, stats in sorted(f.get("status_late", {}).items()):
        lines.append(f"| drive {node} status lateness | " + " | ".join(_ms(stats)) + " |")
    lines += [
        "",
        f"Setpoints late (more than lead - T = {f['late_allowed'] * 1e3:.0f} ms): "
        f"{_goal0(int(f['late']))}; missed (not answered by every drive): "
        f"{_goal0(int(f['missed']))} of {rt.get('setpoints')}; recorder drops: "
        f"{_goal0(int(f['record_drops']))}.",
    ]
    gs = rt.get("group_stop")
    if gs:
        lines.append(
            f"Group stop at 1 kHz (the HIL suite's run, {gs.get('periods')} periods allowed): "
            f"the others stopped {gs.get('drive_clock_us_after_last_status')} us after the "
            "killed drive's last status, on their clocks."
        )
    else:
        lines.append("Group stop at 1 kHz: no HIL suite result in build/hil-test (make test-hil).")
    cap = rt.get("capacity") or {}
    c, p = cap.get("c") or {}, cap.get("python_can") or {}
    if c or p:
        lines.append(
            "Raw capacity where the bus is: C programs (cangen into candump) "
            f"{(c.get('frames_per_s') or 0):,.0f} CAN FD frames/s ({c.get('received')} of "
            f"{c.get('sent')} arrived); python-can's send and receive loop "
            f"{(p.get('frames_per_s') or 0):,.0f} frames/s."
        )
    else:
        lines.append(f"Raw capacity: not measured ({cap.get('error', 'no result')}).")
    lines.append("")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_realtime.py")
    sub = ap.add_subparsers(dest="what", required=True)
    cp = sub.add_parser("capacity", help="raw CAN FD capacity here (JSON on stdout)")
    cp.add_argument("--channel", default=CAPACITY_CHANNEL)
    cp.add_argument("--frames", type=int, default=CAPACITY_FRAMES)
    args = ap.parse_args(argv)
    print(json.dumps(capacity_here(args.channel, args.frames)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
