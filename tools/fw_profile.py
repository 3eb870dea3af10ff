#!/usr/bin/env python3
"""Where a Cortex-M image's instructions go: a per-function (or per-line) histogram under QEMU.

QEMU runs the image one instruction per translation block (-singlestep) and logs every block it
executes (-d exec,nochain); each logged PC is one instruction. The PCs are mapped to the
image's functions (its symbol table) or, with --lines, to the innermost source line that is not
one of the cores' small arithmetic helpers (addr2line -i), so that an inlined helper's
instructions count where it is used.

    tools/fw_profile.py vecrun ELF BOARD VARIANT [--vectors DIR] [--lines full|fast]
        the core's two paths, per call: `vecrun icount` run twice with different call counts
        and subtracted, so that only the timed calls count (the calibration loop, I/O and the
        null loops cancel); an instruction belongs to the path whose entry point was entered
        last;
    tools/fw_profile.py image ELF BOARD
        a whole run of an image (a drive image's self-test), per function.

The counts are QEMU's instructions, those of `make firmware-icount`; a log of some millions of
lines goes through a pipe, never to disk. Not part of any test: a tool for measuring.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

TOP = Path(__file__).resolve().parent.parent
PC = re.compile(r"\[[0-9a-f]+/([0-9a-f]+)/")
# The cores' arithmetic helpers, attributed to the line that uses them (--lines).
HELPER = re.compile(
    r"pm3r_(dot3|cross|madd3|scale3|add3|axpy3|mat3|abs_bits|bits|sign_bit|"
    r"mul64|umul64|mulq|narrow|shr_chk|rnd|asr64|recip_q_chk)"
)


# (path or None, pc) -> instructions
Counts = collections.Counter[tuple[str | None, int]]


class Symbols:
    """The image's functions, by address."""

    def __init__(self, elf: str) -> None:
        out = subprocess.run(
            ["arm-none-eabi-nm", "-n", "-S", elf], capture_output=True, text=True, check=True
        ).stdout
        self.syms: list[tuple[int, int, str]] = []
        for line in out.splitlines():
            p = line.split()
            if len(p) == 4 and p[2] in "tTwW":
                self.syms.append((int(p[0], 16), int(p[1], 16), p[3]))
        self.syms.sort()
        self.starts = [s[0] for s in self.syms]

    def name(self, pc: int) -> str:
        i = bisect.bisect_right(self.starts, pc) - 1
        if i >= 0 and pc < self.syms[i][0] + max(self.syms[i][1], 2):
            return self.syms[i][2]
        return "?"

    def entries(self) -> dict[int, str]:
        """Entry address -> path, for the core's two step functions."""
        out: dict[int, str] = {}
        for addr, _, name in self.syms:
            if name.startswith("pm3r_ff_step_full_"):
                out[addr & ~1] = "full"
            elif name.startswith("pm3r_ff_step_"):
                out[addr & ~1] = "fast"
        return out


def trace(
    elf: str, board: str, args: Sequence[str], entries: Mapping[int, str] | None = None
) -> Counts:
    """Counter of (path, pc) over one run; path None without entries."""
    fifo = Path(tempfile.mkdtemp(prefix="fw_profile.")) / "log"
    os.mkfifo(fifo)
    sh = ",".join(["enable=on,target=native", f"arg={Path(elf).stem}"] + [f"arg={a}" for a in args])
    # -icount: the image's own SysTick timings stay those of make firmware-icount; its console
    # output (semihosted) is not wanted here.
    cmd = ["qemu-system-arm", "-M", board, "-nographic", "-monitor", "none", "-serial", "none"]
    cmd += ["-icount", "shift=0", "-singlestep", "-d", "exec,nochain", "-D", str(fifo)]
    cmd += ["-semihosting-config", sh, "-kernel", elf]
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    counts: Counts = collections.Counter()
    path: str | None = None
    try:
        with fifo.open() as log:
            for line in log:
                m = PC.search(line)
                if not m:
                    continue
                pc = int(m.group(1), 16)
                if entries is not None and pc in entries:
                    path = entries[pc]
                counts[(path, pc)] += 1
    finally:
        proc.wait()
        fifo.unlink()
        fifo.parent.rmdir()
    return counts


def line_labels(elf: str, pcs: Sequence[int]) -> dict[int, str]:
    """pc -> 'function @ file:line' of the innermost frame that is not a helper."""
    out = subprocess.run(
        ["arm-none-eabi-addr2line", "-a", "-f", "-i", "-e", elf] + [hex(p) for p in pcs],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    frames: dict[int, list[str]] = {}
    cur = -1
    for line in out.splitlines():
        if line.startswith("0x"):
            cur = int(line, 16)
            frames[cur] = []
        else:
            frames[cur].append(line)
    labels: dict[int, str] = {}
    for pc, f in frames.items():
        labels[pc] = "?"
        for i in range(0, len(f) - 1, 2):
            if not HELPER.match(f[i]):
                labels[pc] = f"{f[i]} @ {Path(f[i + 1]).name.split(' ')[0]}"
                break
    return labels


def show(agg: Mapping[str, int], per: int, minimum: float) -> None:
    """The counts divided by per (calls), largest first, from minimum up."""
    digits = 1 if per > 1 else 0
    print(f"  {sum(agg.values()) / per:12.{digits}f}  total")
    for key, v in sorted(agg.items(), key=lambda kv: -kv[1]):
        if abs(v) / per >= minimum:
            print(f"  {v / per:12.{digits}f}  {key}")


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    v = sub.add_parser("vecrun", help="the core's paths, per call")
    v.add_argument("elf")
    v.add_argument("board")
    v.add_argument("variant", choices=("f32", "q31"))
    v.add_argument(
        "--vectors",
        type=Path,
        default=TOP / "build" / "qemu",
        help="folder of VARIANT.params and VARIANT_all.inputs (make firmware-icount)",
    )
    v.add_argument("--calls", type=int, nargs=2, default=(20, 60), metavar=("N1", "N2"))
    v.add_argument("--lines", choices=("full", "fast"), help="per source line, for one path")
    v.add_argument("--min", type=float, default=2.0, help="least count shown, per call")
    i = sub.add_parser("image", help="a whole run of an image, per function")
    i.add_argument("elf")
    i.add_argument("board")
    i.add_argument("--min", type=float, default=0.001, help="least share shown")
    args = ap.parse_args()
    syms = Symbols(args.elf)
    if args.mode == "image":
        agg: collections.Counter[str] = collections.Counter()
        for (_, pc), n in trace(args.elf, args.board, []).items():
            agg[syms.name(pc)] += n
        total = sum(agg.values())
        show(agg, 1, args.min * total)
        return 0
    params = args.vectors / f"{args.variant}.params"
    inputs = args.vectors / f"{args.variant}_all.inputs"
    if not (params.exists() and inputs.exists()):
        print(
            f"fw_profile: no {params} or {inputs} (run make firmware-icount first)",
            file=sys.stderr,
        )
        return 2
    n1, n2 = args.calls
    runs = [
        trace(args.elf, args.board, ["icount", str(params), str(inputs), str(n)], syms.entries())
        for n in (n1, n2)
    ]
    diff: Counts = collections.Counter()
    for key in set(runs[0]) | set(runs[1]):
        diff[key] = runs[1][key] - runs[0][key]
    labels = line_labels(args.elf, sorted({pc for _, pc in diff})) if args.lines else {}
    for path in (args.lines,) if args.lines else ("full", "fast"):
        per_path: collections.Counter[str] = collections.Counter()
        for (p, pc), n in diff.items():
            if p == path:
                per_path[labels[pc] if args.lines else syms.name(pc)] += n
        print(f"{path} path, instructions per call (the loop's own few included):")
        show(per_path, n2 - n1, args.min)
    return 0


if __name__ == "__main__":
    sys.exit(main())
