#!/usr/bin/env python3
"""Proves that a q31 drive image's control cycle reaches no floating-point code.

    python3 tools/fw_nofloat.py build/fw/drive_m3_q31.elf build/fw/drive_m0p_q31.elf

Method: the linked image is disassembled (arm-none-eabi-objdump -d) and split into functions
at its symbols; every direct branch (bl, b, b<cond>, b.w, cbz/cbnz to another function: calls
and tail calls) is an edge of the call graph, by target address (so that two static functions
of one name stay apart). The control cycle is what the port calls: pm3r_drive_poll (frames in,
setpoints, lockstep cycles), pm3r_drive_tick (a real-time cycle), pm3r_drive_handle_frame, and
the port's own callbacks that the drive calls through function pointers (blx rN: can_send,
can_recv, clock_ns, servo_write, power_fault, and the closed loop's encoder_read and
torque_write of pm3r_port_cortexm.c, and its weak board hooks), all roots. The closed-loop
cycle is part of the walk: the walk must reach the q31 servo's step (pm3r_servo_step_q31), or
the image fails (a walk that missed it would prove nothing about the closed loop).
A function reachable from a root that is a soft-float or double routine of libgcc
(__aeabi_f*, __aeabi_d*, __aeabi_[u]i2f/d, __aeabi_[u]l2f/d, __*sf*/__*df* helpers) or a libm
function fails the check.

The control case: the same walk from pm3r_drive_init, which converts the machine in double,
must find such routines; if it found none the walk itself would be broken. Exit status 0 when
every image passes and every control case finds float code.
"""

from __future__ import annotations

import bisect
import re
import subprocess
import sys

ROOTS = (
    "pm3r_drive_poll",
    "pm3r_drive_tick",
    "pm3r_drive_handle_frame",
    "can_send",
    "can_recv",
    "clock_ns",
    "servo_write",
    "encoder_read",
    "torque_write",
    "power_fault",
    "pm3r_hal_can_tx_kick",
    "pm3r_hal_servo_write",
    "pm3r_hal_torque_write",
    "pm3r_hal_power_fault",
)
# Must be reachable from the roots: the closed loop's servo step.
REQUIRED = ("pm3r_servo_step_q31",)
CONTROL_ROOT = "pm3r_drive_init"
FLOAT = re.compile(
    r"^(__aeabi_[fd]\w*|__aeabi_u?[il]2[fd]|__\w*[sd]f\w*|__\w*(sf|df)[23]|"
    r"(sin|cos|tan|sqrt|floor|ceil|lrint|rint|nearbyint|ldexp|frexp|fabs|fmod|round|exp|log|pow"
    r"|atan2?|asin|acos|modf|scalbn|copysign)f?)$"
)
FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
BRANCH = re.compile(
    r"\t(?:bl|blx|b|b\w\w|b\.w|b\w\w\.w|cbn?z)\s+(?:r\d+, )?"
    r"([0-9a-f]+) <([^>+]+)(?:\+0x[0-9a-f]+)?>"
)
INDIRECT = re.compile(r"\tblx\s+r\d+")


def call_graph(elf: str) -> tuple[dict[int, str], dict[int, set[int]], dict[int, int]]:
    dis = subprocess.run(
        ["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", elf],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    names: dict[int, str] = {}
    edges: dict[int, set[int]] = {}
    indirect: dict[int, int] = {}
    targets: dict[int, list[int]] = {}
    current = -1
    for line in dis.splitlines():
        m = FUNC.match(line)
        if m:
            current = int(m.group(1), 16)
            names[current] = m.group(2)
            edges.setdefault(current, set())
            targets.setdefault(current, [])
            continue
        if current < 0:
            continue
        b = BRANCH.search(line)
        if b:
            targets[current].append(int(b.group(1), 16))
        elif INDIRECT.search(line):
            indirect[current] = indirect.get(current, 0) + 1
    starts = sorted(names)
    for f, ts in targets.items():
        for t in ts:
            k = bisect.bisect_right(starts, t) - 1
            if k >= 0 and starts[k] != f:
                edges[f].add(starts[k])
    return names, edges, indirect


def reachable(
    names: dict[int, str], edges: dict[int, set[int]], roots: tuple[str, ...]
) -> set[int]:
    todo = [a for a, n in names.items() if n in roots]
    seen: set[int] = set(todo)
    while todo:
        f = todo.pop()
        for g in edges.get(f, ()):
            if g not in seen:
                seen.add(g)
                todo.append(g)
    return seen


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: fw_nofloat.py ELF...", file=sys.stderr)
        return 2
    bad = 0
    for elf in argv:
        names, edges, indirect = call_graph(elf)
        missing = [r for r in ROOTS[:3] if r not in names.values()]
        if missing:
            print(f"fw_nofloat: {elf}: no {', '.join(missing)}")
            bad += 1
            continue
        cycle = reachable(names, edges, ROOTS)
        floats = sorted({names[a] for a in cycle if FLOAT.match(names[a])})
        libs = sorted(
            {names[a] for a in cycle if names[a].startswith("__") or names[a].startswith("mem")}
        )
        calls = sum(indirect.get(a, 0) for a in cycle)
        control = reachable(names, edges, (CONTROL_ROOT,))
        control_floats = sorted({names[a] for a in control if FLOAT.match(names[a])})
        reached = {names[a] for a in cycle}
        unreached = [r for r in REQUIRED if r not in reached]
        verdict = "no float" if not floats else "FLOAT: " + ", ".join(floats)
        if unreached:
            verdict += "; NOT REACHED: " + ", ".join(unreached)
        print(
            f"fw_nofloat: {elf}: control cycle {len(cycle)} functions, {calls} indirect calls "
            f"(the port's callbacks, roots), library routines {', '.join(libs) or 'none'}: "
            f"{verdict}"
        )
        print(
            f"fw_nofloat: {elf}: control case, {CONTROL_ROOT}: "
            f"{', '.join(control_floats) if control_floats else 'NONE FOUND (the walk is broken)'}"
        )
        bad += 1 if floats or unreached else 0
        bad += 0 if control_floats else 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
