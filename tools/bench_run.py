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
The parts are tools/bench/ (collect.py runs them, goals.py judges, render.py writes Markdown).

    .venv/bin/python tools/bench_run.py --out DIR --bench-host PROG [options]; see --help.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

TOOLS = Path(__file__).resolve().parent
if str(TOOLS) not in sys.path:
    sys.path.insert(0, str(TOOLS))

from bench.collect import collect  # noqa: E402
from bench.common import TOP  # noqa: E402
from bench.render import render  # noqa: E402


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
