#!/usr/bin/env python3
"""Instructions per step of the pm3r core on each Cortex-M image, under QEMU -icount shift=0.

Runs `vecrun icount PARAMS INPUTS CALLS` on every image given, which times CALLS calls of the
full path and of the fast path (and the same loops around do-nothing functions) with SysTick,
and a loop of a known number of instructions. Here:
    instructions per tick = spin_instructions / spin_ticks      (40 on mps2: 25 MHz, 1 ns/insn)
    instructions per step = (ticks - null_ticks) * instructions per tick / CALLS
so the loop, the argument set-up, the call and the return are not counted. These are
instruction counts from QEMU's model, not cycles of a real chip (no wait states, no pipeline).

    tools/fw_icount.py --vectors DIR [--calls N] ELF:BOARD:VARIANT ...
with DIR/VARIANT.params and DIR/VARIANT_all.inputs (every built-in trajectory of the reference
in turn: `test_qemu --write VARIANT` writes them).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import fw_targets

# Goals per step: (target, path) -> instructions, from each CPU's firmware/targets/CPU/target.mk
# (TARGET_GOALS full and fast, for its first variant); flash and RAM are in fw_report.
GOALS = {
    (t.shipped, path): int(g)
    for t in fw_targets.load().values()
    for path, g in (("full", t.goal("FULL")), ("fast", t.goal("FAST")))
    if g is not None
}
TOP = Path(__file__).resolve().parents[1]
TICK = {t.machine: fw_targets.instructions_per_tick(t.machine) for t in fw_targets.load().values()}


@dataclass(frozen=True)
class Image:
    """One vecrun image and what it runs on: its ELF, the QEMU board, the vector files."""

    elf: Path
    board: str
    params: Path
    inputs: Path


def run_one(image: Image, calls: int, timeout: int) -> dict[str, float]:
    """The image's instructions per step (full and fast path), per tick and the records."""
    cmd = [TOP / "tools" / "qemu-run.sh", "--icount", image.board, image.elf, str(timeout)]
    cmd += ["icount", image.params, image.inputs, str(calls)]
    res = subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, check=False, cwd=image.params.parent
    )
    name = image.elf.name
    if res.returncode != 0:
        why = res.stderr.strip() or res.stdout.strip()
        raise RuntimeError(f"{name}: exit {res.returncode}: {why}")
    m = re.search(r"^icount (.*)$", res.stdout, re.MULTILINE)
    if not m:
        raise RuntimeError(f"{name}: no icount line in {res.stdout!r}")
    fields = dict(kv.split("=", 1) for kv in m.group(1).split())
    num = {k: int(v) for k, v in fields.items() if k != "variant"}
    per_tick = num["spin_instructions"] / num["spin_ticks"]
    expected = TICK.get(image.board)
    if expected is not None and abs(per_tick - expected) > 1e-3 * expected:
        raise RuntimeError(
            f"{name}: {per_tick:.4f} instructions per tick, expected {expected} on {image.board}"
        )
    full = (num["full_ticks"] - num["null_full_ticks"]) * per_tick / num["calls"]
    fast = (num["fast_ticks"] - num["null_fast_ticks"]) * per_tick / num["calls"]
    overhead = num["null_full_ticks"] * per_tick / num["calls"]
    # One tick of resolution over the whole loop, spread over the calls.
    resolution = per_tick / num["calls"]
    counts = {k: float(num[k]) for k in ("records", "of", "calls")}
    return {
        "full": full,
        "fast": fast,
        "overhead": overhead,
        "per_tick": per_tick,
        "resolution": resolution,
        **counts,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--vectors", required=True, type=Path, help="folder of the vector files")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--timeout", type=int, default=120)
    ap.add_argument("images", nargs="+", help="path/vecrun_TARGET.elf:BOARD:VARIANT")
    args = ap.parse_args()
    print(
        "pm3r core, instructions per step under QEMU -icount shift=0 "
        f"(means over {args.calls} calls cycling through the records both paths accept;"
        " loop and call overhead subtracted)"
    )
    print(
        f"{'target':<10}{'board':<13}{'full path':>10}{'fast path':>11}  {'goal full':<22}"
        f"{'goal fast':<22}{'insn/tick':>9} {'records':>9}"
    )
    status = 0
    vectors = args.vectors.resolve()
    for spec in args.images:
        elf, board, variant = spec.rsplit(":", 2)
        target = Path(elf).name[len("vecrun_") : -len(".elf")]
        image = Image(
            Path(elf).resolve(),
            board,
            vectors / f"{variant}.params",
            vectors / f"{variant}_all.inputs",
        )
        try:
            r = run_one(image, args.calls, args.timeout)
        except RuntimeError as err:
            print(f"{target:<10}{board:<13} failed: {err}")
            status = 1
            continue
        goals = []
        for path in ("full", "fast"):
            g = GOALS.get((target, path))
            if g is None:
                goals.append("-")
            elif r[path] <= g:
                goals.append(f"{g} met")
            else:
                goals.append(f"{g} MISSED by {r[path] - g:.0f}")
        records = f"{int(r['records']):>4}/{int(r['of']):<4}"
        print(
            f"{target:<10}{board:<13}{r['full']:>10.1f}{r['fast']:>11.1f}  {goals[0]:<22}"
            f"{goals[1]:<22}{r['per_tick']:>9.2f} {records}"
        )
    return status


if __name__ == "__main__":
    sys.exit(main())
