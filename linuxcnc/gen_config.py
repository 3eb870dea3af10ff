"""The LinuxCNC configuration of a pm3r table from its machine file (docs/linuxcnc.md).

Writes OUT/pm3r.ini from linuxcnc/config/pm3r.ini.in and copies the HAL files beside it. Every
number of the INI that is the machine's comes from the machine file or from a rule stated here:

- position limits +-L per axis (degrees): the largest L <= phi_max such that every point of a
  grid over the box [-L, L]^3 (9 points per axis, the corners included) passes the reference's
  guard (assembly, strokes, both singularity indices), times 0.9 for the space between the grid
  points;
- velocity: dphi_max;
- acceleration: min(ddphi_max, dddphi_max T / 4), T the servo period. LinuxCNC's planner
  changes the acceleration in one period (unbounded jerk); the drives refuse a setpoint whose
  step from the previous one no trajectory within dddphi_max can make (docs/safety.md, "The
  step check"), and the component's central differences (pm3r_cnc.h) turn an acceleration step
  dA into a position departure of about dA T^2 / 2 against the allowed dddphi_max T^3 / 3: dA
  up to 2 dddphi_max T / 3; a reversal steps by twice the limit, and a quarter leaves margin;
- following error: the feedback is the measured angle of the setpoint sent lead + T earlier,
  answered about one period later, so at full speed the error is about v (lead + 2 T); FERROR
  is 1.5 times v (lead + 3 T), MIN_FERROR that at 1/20 of full speed;
- the drives' lead and watchdog from the servo period by pm3r_hil.run.realtime (the bridge's rule).
"""

from __future__ import annotations

import argparse
import itertools
import math
import shutil
import sys
from pathlib import Path

from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.model.reference import ParamsStruct, Reference, ReferenceModelError, Setpoint
from pm3r_hil.run.realtime import CYCLE_US_NATIVE, RealtimeTiming, realtime_timing

HERE = Path(__file__).resolve().parent
TOP = HERE.parent
GRID = 9
MARGIN = 0.9


def guard_box(ref: Reference, params: ParamsStruct, phi_max: float) -> float:
    """The largest half-width L <= phi_max (rad) whose grid passes the guard everywhere."""

    def ok(half: float) -> bool:
        ticks = [half * (2.0 * k / (GRID - 1) - 1.0) for k in range(GRID)]
        for phi in itertools.product(ticks, repeat=3):
            try:
                ev = ref.evaluate(params, Setpoint(phi=phi))
            except ReferenceModelError:
                return False
            if ev.guard != 0:
                return False
        return True

    if ok(phi_max):
        return phi_max
    lo, hi = 0.0, phi_max
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def values(machine: Path, period_us: int, jitter_ms: float, cycle_us: int) -> dict[str, str]:
    ref = Reference()
    params = ref.load_params(machine)
    lim = params.limits
    timing: RealtimeTiming = realtime_timing(1e6 / period_us, cycle_us, jitter_ms)
    period = period_us * 1e-6
    deg = 180.0 / math.pi
    half = guard_box(ref, params, float(lim.phi_max)) * MARGIN
    vel = float(lim.dphi_max)
    acc = min(float(lim.ddphi_max), float(lim.dddphi_max) * period / 4.0)
    delay = timing.lead_ms * 1e-3 + 3.0 * period
    ferror = 1.5 * vel * delay
    return {
        "MACHINE": str(machine.resolve()),
        "PERIOD_NS": str(period_us * 1000),
        "PERIOD_US": str(period_us),
        "LEAD_MS": str(timing.lead_ms),
        "WATCHDOG_MS": str(timing.watchdog_ms),
        "PEER_PERIODS": str(timing.peer_periods),
        "CYCLE_US": str(cycle_us),
        "JITTER_MS": f"{jitter_ms:g}",
        "LIMIT_DEG": f"{half * deg:.4f}",
        "VEL_DEG": f"{vel * deg:.4f}",
        "ACC_DEG": f"{acc * deg:.4f}",
        "FERROR_DEG": f"{ferror * deg:.4f}",
        "MIN_FERROR_DEG": f"{ferror * deg / 20.0:.4f}",
        "MODULE": "pm3r_can",
        "CONFIG_DIR": str(HERE / "config"),
    }


def write(out: Path, vals: dict[str, str], extra: dict[str, str]) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    text = (HERE / "config/pm3r.ini.in").read_text()
    for key, val in {**vals, **extra}.items():
        text = text.replace("@" + key + "@", val)
    if "@" in text.replace("@@", ""):
        left = sorted({w for w in text.split("@")[1::2] if w.isupper()})
        if left:
            raise Pm3rHilError(f"pm3r.ini.in: no value for {', '.join(left)}")
    ini = out / "pm3r.ini"
    ini.write_text(text)
    for hal in (HERE / "config").glob("*.hal"):
        shutil.copy(hal, out / hal.name)
    (out / "pm3r.var").touch()
    return ini


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machine", type=Path, default=TOP / "host/params/default.json")
    ap.add_argument("--period-us", type=int, default=1000, help="the servo period (us)")
    ap.add_argument("--jitter-ms", type=float, default=3.0, help="how late the servo thread may be")
    ap.add_argument(
        "--cycle-us", type=int, default=CYCLE_US_NATIVE, help="the drives' control cycle"
    )
    ap.add_argument("--iface", default="can0")
    ap.add_argument("--profile", choices=("full", "compact"), default="full")
    ap.add_argument("--display", default="axis", help="axis, or a headless script")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    try:
        vals = values(a.machine, a.period_us, a.jitter_ms, a.cycle_us)
        ini = write(a.out, vals, {"IFACE": a.iface, "PROFILE": a.profile, "DISPLAY": a.display})
    except (Pm3rHilError, OSError) as exc:
        print(f"gen_config: {exc}", file=sys.stderr)
        return 3
    print(ini)
    return 0


if __name__ == "__main__":
    sys.exit(main())
