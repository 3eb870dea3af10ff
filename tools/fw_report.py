#!/usr/bin/env python3
"""Sizes and stack depth of the pm3r Cortex-M images (`make firmware` prints this).

Flash and RAM come from the linker map files: every input section placed in the image is
charged to the piece it came from (the core archive, libgcc, newlib's libm/libc/librdimon, the
startup glue, the application), so the core's own cost is told apart from the libraries' and
the test application's. sizeprobe_TARGET.elf links the core with nothing but the startup code,
so its libgcc/libm/libc share is exactly what the core pulls in.

Stack: the worst path through the core's call graph, from the .ci files gcc writes with
-fcallgraph-info=su (each function's own frame, from -fstack-usage, and its call edges). The
core calls library routines (soft-float helpers, sqrtf) that were not built with
-fstack-usage; for those the frame is read off the linked sizeprobe image's disassembly
(push, vpush, stmdb sp! and sub sp in each routine, plus the worst of the routines it calls),
an upper bound for these straight-line routines. vecrun also measures the stack the core's
calls really used over the test vectors (stack painting), printed by `make test-qemu`.
"""

from __future__ import annotations

import argparse
import bisect
import re
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import fw_targets

ROOTS = ("pm3r_ff_step_full", "pm3r_ff_step", "pm3r_ik_step", "pm3r_init")
# The size goals (bytes) of each CPU's first variant, from firmware/targets/CPU/target.mk: flash
# of the core with the library code it pulls in (TARGET_GOALS flash), and its static data plus
# the worst stack (TARGET_GOALS ram).
FLASH_GOALS = {
    t.shipped: int(g) for t in fw_targets.load().values() if (g := t.goal("FLASH")) is not None
}
RAM_GOALS = {
    t.shipped: int(g) for t in fw_targets.load().values() if (g := t.goal("RAM")) is not None
}
GOAL_TARGETS = tuple(sorted(set(FLASH_GOALS) | set(RAM_GOALS)))
# Where an input file of the link comes from: (a marker in its path, the piece).
LIBRARIES = (
    ("libgcc.a(", "libgcc"),
    ("libm.a(", "libm"),
    ("libc.a(", "libc"),
    ("libc_nano.a(", "libc"),
    ("librdimon", "rdimon"),
)
Sizes = dict[str, dict[str, int]]  # piece: {"flash": bytes, "ram": bytes}
Chain = tuple[int, list[str]]  # bytes, and the functions of the call chain with their frames


def classify(path: str) -> str:
    """Which piece an input file of the link belongs to."""
    if "libpm3r_core.a(" in path:
        return "core"
    for lib, name in LIBRARIES:
        if lib in path:
            return name
    if "/common/" in path:
        return "startup"
    if path.endswith(".o"):
        return "app"
    return "other"


FLASH_SECTIONS = (".text", ".ARM.exidx")
_INPUT = re.compile(r"^ (\S+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")
_INPUT_NAME = re.compile(r"^ (\.\S+|COMMON)$")
_INPUT_REST = re.compile(r"^\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S.*)$")


class _MapReader:
    """The input sections of a GNU ld map file, one line at a time: an input section's name
    stands on a line of its own when it is long, its address, size and file on the next."""

    def __init__(self) -> None:
        self.out_section: str | None = None
        self.pending: str | None = None

    def input_section(self, line: str) -> tuple[int, str] | None:
        """(size, file) of the input section the line completes, or None."""
        m = re.match(r"^(\.[A-Za-z0-9_.]+)\s", line)
        if m and not line.startswith(" "):
            self.out_section, self.pending = m.group(1), None
            return None
        if line.startswith(" *fill*"):
            return None
        m = _INPUT.match(line)
        if m:
            return int(m.group(3), 16), m.group(4)
        m = _INPUT_NAME.match(line)
        if m:
            self.pending = m.group(1)
            return None
        m = _INPUT_REST.match(line)
        had_name, self.pending = self.pending is not None, None
        return (int(m.group(2), 16), m.group(3)) if m and had_name else None


def map_sizes(map_path: Path) -> Sizes:
    """{piece: {"flash": bytes, "ram": bytes}} from a GNU ld map file."""
    sizes: Sizes = defaultdict(lambda: {"flash": 0, "ram": 0})
    reader = _MapReader()
    started = False
    for raw in map_path.read_text(encoding="utf-8", errors="replace").splitlines():
        if raw.startswith("Linker script and memory map"):
            started = True
            continue
        got = reader.input_section(raw) if started else None
        if got is None or reader.out_section is None:
            continue
        size, path = got
        if size == 0 or path.startswith("load address"):
            continue
        piece = sizes[classify(path)]
        if reader.out_section in FLASH_SECTIONS:
            piece["flash"] += size
        elif reader.out_section == ".data":
            piece["flash"] += size
            piece["ram"] += size
        elif reader.out_section == ".bss":
            piece["ram"] += size
    return sizes


def parse_ci(
    ci_paths: list[Path],
) -> tuple[dict[str, tuple[int, str]], dict[str, set[str]]]:
    """Functions with their own frame and callees, from gcc's .ci call-graph files.
    Returns (frames {name: (bytes, qualifier)}, edges {name: set(callee)})."""
    frames: dict[str, tuple[int, str]] = {}
    edges: dict[str, set[str]] = defaultdict(set)
    node_re = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
    edge_re = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for path in ci_paths:
        for line in path.read_text(encoding="utf-8").splitlines():
            m = node_re.search(line)
            if m:
                su = re.search(r"\\n(\d+) bytes \(([^)]*)\)", m.group(2))
                if su:
                    frames[m.group(1)] = (int(su.group(1)), su.group(2))
                continue
            m = edge_re.search(line)
            if m:
                edges[m.group(1)].add(m.group(2))
    return frames, edges


@dataclass
class _Region:
    """A stretch of the disassembly from one label to the next."""

    name: str
    frame: int = 0  # bytes: every stack decrement in it, as if taken at once
    targets: set[int] = field(default_factory=set)  # addresses its calls and branches go to
    last: str = ""  # its last instruction (padding and literal pools aside)


def _frame_of(insn: str) -> int:
    """Bytes an instruction takes off the stack (0 for most)."""
    op, _, args = insn.partition(" ")
    base = op.split(".")[0]
    if base == "push" or (base in ("stmdb", "stmfd") and args.startswith("sp!")):
        return 4 * count_regs(args)
    if base == "vpush":
        return (8 if re.search(r"\bd\d", args) else 4) * count_regs(args)
    if base in ("sub", "subw", "subs") and re.match(r"sp, (sp, )?#", args):
        m = re.search(r"#(\d+)", args)
        return int(m.group(1)) if m else 0
    m = re.search(r"\[sp, #-(\d+)\]!", args) if base == "str" else None
    return int(m.group(1)) if m else 0


class Disassembly:
    """Stack frames of the linked image's routines, read off `objdump -d` and `nm`.

    A region runs from one label of the disassembly to the next. Its frame is the sum of every
    stack decrement in it (an upper bound: all of them are counted as if taken at once); its
    callees are the regions its calls and branches leave to, and the next region when its last
    instruction can fall through (libgcc's routines run into one another)."""

    RETURNS = re.compile(
        r"^(bx\s+lr|pop(\.w)?\s+\{[^}]*pc\}|ldmia(\.w)?\s+sp!,\s*\{[^}]*pc\}"
        r"|b(\.n|\.w)?\s+[0-9a-f]+|ldr(\.w)?\s+pc,)"
    )
    # Alignment padding between functions: nop in either width, and the zero halfword (which
    # reads as "movs r0, r0", an instruction gcc never emits as code). Taking it for the last
    # instruction made a function fall through into the next one: a false recursion.
    PADDING = re.compile(r"^(nop(\.[nw])?|movs r0, r0)$")
    BRANCH = re.compile(r"^(bl|blx|b|b[a-z][a-z])(\.n|\.w)?\s+([0-9a-f]+)\s+<")

    def __init__(self, objdump: str, nm: str, elf: Path) -> None:
        text = subprocess.run(
            [objdump, "-d", "--no-show-raw-insn", str(elf)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        self.starts: list[int] = []  # region start addresses, ascending
        self.regions: dict[int, _Region] = {}
        current = None
        for line in text.splitlines():
            m = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
            if m:
                current = int(m.group(1), 16)
                self.starts.append(current)
                self.regions[current] = _Region(m.group(2))
                continue
            m = re.match(r"^\s+[0-9a-f]+:\s+(\S.*)$", line)
            if current is None or not m:
                continue
            insn = m.group(1).split(";")[0].split("@")[0].strip().replace("\t", " ")
            insn = re.sub(r"\s+", " ", insn)
            reg = self.regions[current]
            if self.PADDING.match(insn) or insn.startswith("."):
                continue  # padding and literal pools after a return are not a fall-through
            reg.last = insn
            reg.frame += _frame_of(insn)
            b = self.BRANCH.match(insn)
            if b:
                reg.targets.add(int(b.group(3), 16))
        self.starts.sort()
        self.symbols: dict[str, int] = {}
        out = subprocess.run([nm, str(elf)], check=True, capture_output=True, text=True).stdout
        for line in out.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[1] in "TtWw":
                self.symbols[parts[2]] = int(parts[0], 16) & ~1

    def region_of(self, addr: int) -> int | None:
        i = bisect.bisect_right(self.starts, addr) - 1
        return self.starts[i] if i >= 0 else None

    def depth(self, name: str) -> int | None:
        """Worst stack of a routine and what it calls (bytes), or None if not in the image."""
        addr = self.symbols.get(name)
        start = self.region_of(addr) if addr is not None else None
        return None if start is None else self._depth(start, ())

    def _depth(self, start: int, seen: tuple[int, ...]) -> int:
        if start in seen:
            raise ValueError("recursion through " + self.regions[start].name)
        reg = self.regions[start]
        callees = {c for c in (self.region_of(t) for t in reg.targets) if c is not None}
        callees.discard(start)
        i = self.starts.index(start)
        if not self.RETURNS.match(reg.last) and i + 1 < len(self.starts):
            callees.add(self.starts[i + 1])
        worst = max((self._depth(c, (*seen, start)) for c in callees), default=0)
        return reg.frame + worst


def count_regs(args: str) -> int:
    """Registers in an ARM register list such as {r4, r5, r6, lr} or {d8-d11}."""
    m = re.search(r"\{([^}]*)\}", args)
    if not m:
        return 0
    n = 0
    for item in m.group(1).split(","):
        r = re.match(r"([a-z]+)(\d+)-[a-z]+(\d+)", item.strip())
        n += int(r.group(3)) - int(r.group(2)) + 1 if r else 1
    return n


def stack_report(
    target_dir: Path, probe_elf: Path, objdump: str, nm: str
) -> list[tuple[str, int, list[str]]]:
    ci = sorted(p for p in (target_dir / "core").iterdir() if p.name.endswith(".ci"))
    frames, edges = parse_ci(ci)
    dis = Disassembly(objdump, nm, probe_elf) if probe_elf.exists() else None

    def worst(name: str, seen: tuple[str, ...]) -> Chain:
        """(bytes, path) of the deepest call chain from name."""
        if name in seen:
            raise ValueError("recursion through " + name)
        if name in frames:
            own, qual = frames[name]
            if qual != "static":
                raise ValueError(f"{name}: stack use is {qual}, not static")
            best: Chain = (0, [])
            for callee in sorted(edges.get(name, ())):
                best = max(best, worst(callee, (*seen, name)), key=lambda x: x[0])
            return own + best[0], [f"{name.rsplit(':', maxsplit=1)[-1]} {own}", *best[1]]
        # A library routine, or (seen with gcc 12 on ARMv6-M) a static core function the .ci
        # file names in an edge but gives no node: read both off the disassembly.
        bare = name.rsplit(":", maxsplit=1)[-1]
        d = dis.depth(bare) if dis else None
        if d is None:
            raise ValueError(f"{name}: no frame known (not in the core, not in the image)")
        kind = "core, from disassembly" if ":" in name else "library"
        return d, [f"{bare} {d} ({kind})"]

    lines = []
    for func in sorted(frames):
        if func.startswith(ROOTS):
            depth, path = worst(func, ())
            lines.append((func, depth, path))
    return lines


def arm_size(size_tool: str, elf: Path) -> tuple[int, int]:
    out = subprocess.run([size_tool, str(elf)], check=True, capture_output=True, text=True).stdout
    text, data, bss = (int(x) for x in out.splitlines()[1].split()[:3])
    return text + data, data + bss


def verdict(value: int, goal: int | None) -> str:
    """met, or MISSED by how much, against a goal (None: no goal set)."""
    if goal is None:
        return "(no goal)"
    if value <= goal:
        return "met"
    return f"MISSED by {value - goal} ({100 * (value - goal) / goal:.0f}%)"


def print_sizes(build: Path, targets: list[str], size_tool: str) -> None:
    print("pm3r firmware: flash = text + data, RAM = data + bss (bytes; RAM excludes the stack)")
    print(
        f"{'image':<26}{'flash':>9}{'RAM':>9}   core flash  core RAM  libgcc  libm  libc  "
        "startup  app"
    )
    for t in targets:
        for image in (f"vecrun_{t}", f"sizeprobe_{t}"):
            elf = build / f"{image}.elf"
            flash, ram = arm_size(size_tool, elf)
            s = map_sizes(Path(f"{elf}.map"))
            libc = s["libc"]["flash"] + s["rdimon"]["flash"]
            pieces = f"{s['core']['flash']:>10}  {s['core']['ram']:>8}  {s['libgcc']['flash']:>6}"
            pieces += f"  {s['libm']['flash']:>4}  {libc:>4}  {s['startup']['flash']:>7}"
            print(f"{image:<26}{flash:>9}{ram:>9}   {pieces}  {s['app']['flash']:>4}")


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--build", required=True, type=Path, help="build/fw")
    ap.add_argument("--targets", default="")
    ap.add_argument("--skipped", default="")
    ap.add_argument("--size", default="arm-none-eabi-size")
    ap.add_argument("--objdump", default="arm-none-eabi-objdump")
    ap.add_argument("--nm", default="arm-none-eabi-nm")
    args = ap.parse_args()
    targets = args.targets.split()
    status = 0
    print()
    print_sizes(args.build, targets, args.size)
    print()
    print("core stack, worst call chain from each entry point (-fcallgraph-info=su frames):")
    worst_stack: dict[str, int] = {}
    for t in targets:
        probe = args.build / f"sizeprobe_{t}.elf"
        try:
            for func, depth, path in stack_report(args.build / t, probe, args.objdump, args.nm):
                if func.startswith(("pm3r_ff_step", "pm3r_init")):
                    print(f"  {t:<8} {func:<24} {depth:>5} bytes: {' > '.join(path)}")
                    worst_stack[t] = max(worst_stack.get(t, 0), depth)
        except (ValueError, OSError) as err:
            print(f"  {t:<8} stack analysis failed: {err}")
            status = 1
    for t in args.skipped.split():
        print(f"  {t:<8} not built: its core variant's sources are not there yet")
    print()
    print(
        "goals (core = the core's objects plus the libgcc/libm/libc code it pulls in, from "
        "sizeprobe; RAM = its .data/.bss plus the worst stack; the caller's instance is extra):"
    )
    for t in targets:
        if t not in GOAL_TARGETS or t not in worst_stack:
            continue
        s = map_sizes(args.build / f"sizeprobe_{t}.elf.map")
        flash = sum(s[p]["flash"] for p in ("core", "libgcc", "libm", "libc"))
        ram = sum(s[p]["ram"] for p in ("core", "libgcc", "libm", "libc")) + worst_stack[t]
        fg, rg = FLASH_GOALS.get(t), RAM_GOALS.get(t)
        print(
            f"  {t:<8} flash {flash:>6} <= {fg} {verdict(flash, fg)};"
            f"  static data + stack {ram:>5} <= {rg} {verdict(ram, rg)}"
        )
    return status


if __name__ == "__main__":
    sys.exit(main())
