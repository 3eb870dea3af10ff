"""The Cortex-M targets, as their folders firmware/targets/CPU/ describe them.

Each folder holds target.mk (plain `TARGET_KEY := value` lines, which the make rules include
too) and target.ld. This module reads target.mk for the tools (fw_report.py, fw_icount.py,
tools/bench/), so that a CPU's flags, QEMU machine, clock, variants and goals have one place.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

TOP = Path(__file__).resolve().parent.parent
TARGETS_DIR = TOP / "firmware" / "targets"
_LINE = re.compile(r"^TARGET_([A-Z0-9_]+)\s*:=\s*(.*?)\s*$")


@dataclass(frozen=True)
class Target:
    """One CPU's folder: its keys, and what the tools derive from them."""

    cpu: str
    keys: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.keys.get("NAME", self.cpu)

    @property
    def machine(self) -> str:
        return self.keys["QEMU_MACHINE"]

    @property
    def cpu_hz(self) -> int:
        return int(self.keys["CPU_HZ"])

    @property
    def variants(self) -> list[str]:
        return self.keys.get("VARIANTS", "").split()

    @property
    def shipped(self) -> str:
        """The target (CPU_VARIANT) the goals are for: the first variant."""
        return f"{self.cpu}_{self.variants[0]}"

    @property
    def drive(self) -> str | None:
        """The drive image's target (CPU_VARIANT), or None if the CPU has none."""
        v = self.keys.get("DRIVE", "")
        return f"{self.cpu}_{v}" if v else None

    def goal(self, key: str) -> float | None:
        """The goal KEY (FULL, FLASH, ...) of TARGET_GOALS (`full=1500 flash=16384 ...`, one
        record a target, so that its goals read as one line) as a number, or None if the
        folder sets no such goal."""
        goals: dict[str, str] = {}
        for item in self.keys.get("GOALS", "").split():
            name, sep, value = item.partition("=")
            if not sep or not value:
                raise ValueError(
                    f"firmware/targets/{self.cpu}/target.mk: TARGET_GOALS item {item!r}"
                    " is not name=value"
                )
            goals[name.upper()] = value
        v = goals.get(key, "")
        return float(v) if v else None


def parse(path: Path) -> dict[str, str]:
    """The TARGET_ keys of one target.mk (comments and blank lines skipped)."""
    keys: dict[str, str] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _LINE.match(line)
        if not m:
            raise ValueError(f"{path}:{n}: not a `TARGET_KEY := value` line: {line!r}")
        keys[m.group(1)] = m.group(2)
    return keys


def load(targets_dir: Path = TARGETS_DIR) -> dict[str, Target]:
    """Every CPU with a target.mk, by folder name, in sorted order (as the make rules)."""
    return {
        p.parent.name: Target(p.parent.name, parse(p))
        for p in sorted(targets_dir.glob("*/target.mk"))
    }


def by_target() -> dict[str, Target]:
    """CPU_VARIANT -> its CPU's Target, for every variant every folder builds."""
    return {f"{t.cpu}_{v}": t for t in load().values() for v in t.variants}


def instructions_per_tick(machine: str) -> float:
    """Instructions per SysTick tick under -icount shift=0 (1 ns each) on a QEMU machine:
    1e9 / the clock of the (first) target that runs on it."""
    for t in load().values():
        if t.machine == machine:
            return 1e9 / t.cpu_hz
    raise KeyError(f"no firmware/targets/*/target.mk names QEMU machine {machine!r}")
