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
import argparse
import os
import re
import subprocess
import sys

import fw_targets

# Goals per step: (target, path) -> instructions, from each CPU's firmware/targets/CPU/target.mk
# (TARGET_GOAL_FULL, TARGET_GOAL_FAST, for its first variant); flash and RAM are in fw_report.
GOALS = {(t.shipped, path): int(g) for t in fw_targets.load().values()
         for path, g in (("full", t.goal("FULL")), ("fast", t.goal("FAST"))) if g is not None}
TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TICK = {t.machine: fw_targets.instructions_per_tick(t.machine)
        for t in fw_targets.load().values()}


def run_one(elf, board, params, inputs, calls, timeout):
    cmd = [os.path.join(TOP, "tools", "qemu-run.sh"), "--icount", board, elf, str(timeout),
           "icount", params, inputs, str(calls)]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=os.path.dirname(params) or ".")
    if res.returncode != 0:
        raise RuntimeError(f"{os.path.basename(elf)}: exit {res.returncode}: "
                           f"{res.stderr.strip() or res.stdout.strip()}")
    m = re.search(r"^icount (.*)$", res.stdout, re.M)
    if not m:
        raise RuntimeError(f"{os.path.basename(elf)}: no icount line in {res.stdout!r}")
    fields = dict(kv.split("=", 1) for kv in m.group(1).split())
    num = {k: int(v) for k, v in fields.items() if k != "variant"}
    per_tick = num["spin_instructions"] / num["spin_ticks"]
    expected = TICK.get(board)
    if expected is not None and abs(per_tick - expected) > 1e-3 * expected:
        raise RuntimeError(f"{os.path.basename(elf)}: {per_tick:.4f} instructions per tick, "
                           f"expected {expected} on {board}")
    full = (num["full_ticks"] - num["null_full_ticks"]) * per_tick / num["calls"]
    fast = (num["fast_ticks"] - num["null_fast_ticks"]) * per_tick / num["calls"]
    overhead = num["null_full_ticks"] * per_tick / num["calls"]
    # One tick of resolution over the whole loop, spread over the calls.
    resolution = per_tick / num["calls"]
    return {"full": full, "fast": fast, "overhead": overhead, "per_tick": per_tick,
            "records": num["records"], "of": num["of"], "calls": num["calls"],
            "resolution": resolution}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vectors", required=True, help="folder of the vector files")
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--timeout", type=int, default=120)
    ap.add_argument("images", nargs="+", help="path/vecrun_TARGET.elf:BOARD:VARIANT")
    args = ap.parse_args()
    print(f"pm3r core, instructions per step under QEMU -icount shift=0 "
          f"(means over {args.calls} calls cycling through the records both paths accept;"
          f" loop and call overhead subtracted)")
    print(f"{'target':<10}{'board':<13}{'full path':>10}{'fast path':>11}  {'goal full':<22}"
          f"{'goal fast':<22}{'insn/tick':>9} {'records':>9}")
    status = 0
    for spec in args.images:
        elf, board, variant = spec.rsplit(":", 2)
        target = os.path.basename(elf)[len("vecrun_"):-len(".elf")]
        params = os.path.join(os.path.abspath(args.vectors), variant + ".params")
        inputs = os.path.join(os.path.abspath(args.vectors), variant + "_all.inputs")
        try:
            r = run_one(os.path.abspath(elf), board, params, inputs, args.calls, args.timeout)
        except RuntimeError as err:
            print(f"{target:<10}{board:<13} failed: {err}")
            status = 1
            continue
        goals = []
        for path in ("full", "fast"):
            g = GOALS.get((target, path))
            goals.append("-" if g is None else f"{g} met" if r[path] <= g
                         else f"{g} MISSED by {r[path] - g:.0f}")
        print(f"{target:<10}{board:<13}{r['full']:>10.1f}{r['fast']:>11.1f}  {goals[0]:<22}"
              f"{goals[1]:<22}{r['per_tick']:>9.2f} {r['records']:>4}/{r['of']:<4}")
    return status


if __name__ == "__main__":
    sys.exit(main())
