"""Real time: the lead the bridge streams with and the watchdog it gives the drives, from the
setpoint rate, the drives' control cycle and how late the host may be (docs/protocol.md, "Real
time, end to end").

The host sends setpoint k when its clock reads t_k - lead on the drives' time base; the first
setpoint after ENABLE sets each drive's clock to its time minus the lead (SET_MODE's lead_ms), so
every setpoint, the first included, arrives `lead` ahead of the drive clock. A drive interpolates
between the setpoints around its clock, so it underruns once the host is more than lead - T late
(T the setpoint period); it buffers PM3R_DRIVE_KNOTS setpoints (the one behind its clock, the
ones ahead, one in transit), so the lead can be at most (KNOTS - 2) T. The watchdog must let the
host's ENABLE-to-first-setpoint delay and a late setpoint through, and a stream step (T) with
room to spare; past it the drives fault. Each bound that cannot be met is refused with the
reason. The lead is a multiple of 4 ms (the Command frame's step) and of the control cycle,
the watchdog whole ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Final

from pm3r_hil.errors import Pm3rHilError

# The drive's setpoint buffer (pm3r_drive.h, PM3R_DRIVE_KNOTS; a test holds the two equal).
DRIVE_KNOTS: Final = 32
# The DBC's ranges of Command_N watchdog_ms and lead_ms (pm3r.dbc) and pm3r-drive's
# --peer-timeout-periods bound.
WATCHDOG_MS_MAX: Final = 10000
LEAD_MS_MAX: Final = 1020
LEAD_MS_STEP: Final = 4  # lead_ms's resolution on the wire
PEER_PERIODS_MIN: Final = 3
PEER_PERIODS_MAX: Final = 100
# How late the host may send a setpoint (ms) without the run failing: on a native bus (a
# Python process on a loaded Linux host), and in a guest (the User-mode Linux bus of
# pm3r_hil.testbed.guest, one virtual CPU that the bridge, three drives and the kernel share: the
# bridge was measured sending up to JITTER_MS_VM late there, docs/protocol.md "Measured in the
# guest").
JITTER_MS_NATIVE: Final = 3.0
JITTER_MS_VM: Final = 20.0
JITTER_MS_MAX: Final = 1000.0  # --jitter-ms's bound (beyond, no rate has a watchdog in range)
# The drives' control cycle in real time (us): pm3r-drive's default natively; in the guest
# 1 kHz: three drives at 10 kHz on the guest's one CPU fell seconds behind their timers
# (about 49,000 of 20,000 cycles late in a 2 s run), at 1 kHz they keep up (docs/protocol.md).
CYCLE_US_NATIVE: Final = 100
CYCLE_US_VM: Final = 1000
UML_CPUINFO: Final = "/proc/cpuinfo"
# pm3r-drive --encoder-hold-cycles's bound (PM3R_DRIVE_ENCODER_HOLD_MAX, pm3r_drive.h; a test
# holds the two equal).
ENCODER_HOLD_MAX: Final = 100


def in_uml_guest(cpuinfo: str = UML_CPUINFO) -> bool:
    """Whether this process runs in a User-mode Linux kernel (its /proc/cpuinfo says "User Mode
    Linux"): there the bus is native vcan, but the drives share the guest's one CPU."""
    try:
        with Path(cpuinfo).open(encoding="utf-8", errors="replace") as f:
            return "User Mode Linux" in f.read(4096)
    except OSError:
        return False


class TimingError(Pm3rHilError, ValueError):
    """A rate, cycle and jitter allowance with which a real-time run cannot work (the reason)."""


@dataclass(frozen=True)
class RealtimeTiming:
    rate_hz: float  # setpoints per second
    cycle_us: int  # the drives' control cycle
    jitter_ms: float  # how late the host may send a setpoint
    lead_ms: int  # the host streams this far ahead of the drives' clock
    watchdog_ms: int  # the drives fault this long past their newest setpoint
    peer_periods: int  # group stop: setpoint periods a peer may stay silent
    cycle_reason: str = ""  # why this cycle (default_timing's choice), for the log
    # In a User-mode Linux guest: every clock read is a system call there (about 30 us),
    # longer than the core step compute_ns would time, so the drives report 0 (--no-timing).
    guest: bool = False

    @property
    def period_us(self) -> float:
        return 1e6 / self.rate_hz

    @property
    def lead_us(self) -> int:
        return self.lead_ms * 1000

    @property
    def encoder_hold_cycles(self) -> int:
        """A closed loop's bound on cycles in a row without a new plant count (pm3r-drive
        --encoder-hold-cycles, docs/servo.md "A late count"): the plant is a process on the
        host like the streamer, so it may be as late as the host, the jitter allowance in
        whole cycles, at most ENCODER_HOLD_MAX."""
        return min(ENCODER_HOLD_MAX, math.ceil(self.jitter_ms * 1000.0 / self.cycle_us - 1e-9))

    def drive_args(self) -> tuple[str, ...]:
        """pm3r-drive options for drives this run starts (what SET_MODE cannot set)."""
        return (
            "--cycle-rate",
            f"{1e6 / self.cycle_us:g}",
            "--peer-timeout-periods",
            str(self.peer_periods),
        ) + (("--no-timing",) if self.guest else ())

    def describe(self) -> str:
        return (
            f"real time at {self.rate_hz:g} Hz: lead {self.lead_ms} ms, watchdog "
            f"{self.watchdog_ms} ms, cycle {self.cycle_us} us"
            + (f" ({self.cycle_reason})" if self.cycle_reason else "")
            + f", host jitter allowed {self.jitter_ms:g} ms, group stop after "
            f"{self.peer_periods} periods"
        )


def _ceil_ms(us: float) -> int:
    return math.ceil(us / 1000.0 - 1e-9)


def realtime_timing(rate_hz: float, cycle_us: int, jitter_ms: float) -> RealtimeTiming:
    """The lead and watchdog for streaming at rate_hz to drives on a cycle_us control cycle,
    the host up to jitter_ms late; TimingError with the reason when no lead and watchdog can
    work."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise TimingError(f"rate {rate_hz:g} Hz: expected a positive number")
    if not (math.isfinite(jitter_ms) and jitter_ms >= 0.0):
        raise TimingError(f"jitter {jitter_ms:g} ms: expected a number >= 0")
    if cycle_us <= 0 or ((LEAD_MS_STEP * 1000) % cycle_us != 0 and cycle_us % 1000 != 0):
        raise TimingError(
            f"control cycle {cycle_us} us: the lead is whole cycles in {LEAD_MS_STEP} ms steps, "
            f"so the cycle must divide {LEAD_MS_STEP} ms or be whole ms"
        )
    period_us = 1e6 / rate_hz
    if period_us < cycle_us:
        raise TimingError(
            f"rate {rate_hz:g} Hz: a setpoint every {period_us:g} us is more than one per "
            f"control cycle of {cycle_us} us (at most {1e6 / cycle_us:g} Hz)"
        )
    # The next setpoint must be in the drive before its clock passes the newest one: the
    # host may be lead - T late; and at least two periods ahead in any case.
    lead_ms = _lead_ms(period_us, cycle_us, jitter_ms)
    room_us = (DRIVE_KNOTS - 2) * period_us
    if lead_ms * 1000 > room_us + 1e-6:
        best = _best_rate_hz(period_us, cycle_us, jitter_ms)
        raise TimingError(
            f"rate {rate_hz:g} Hz: the drives buffer {DRIVE_KNOTS} setpoints, so the lead can "
            f"be at most {DRIVE_KNOTS - 2} periods ({room_us / 1000.0:g} ms), less than the "
            f"{lead_ms} ms that a host up to {jitter_ms:g} ms late needs (one period plus that, "
            f"in whole cycles, 4 ms steps); "
            + (
                f"the highest rate under it that does with this jitter: {best:.4g} Hz"
                if best > 0.0
                else "no lower rate does with this jitter"
            )
        )
    if lead_ms > LEAD_MS_MAX:
        raise TimingError(
            f"rate {rate_hz:g} Hz: a lead of {lead_ms} ms is above the drives' {LEAD_MS_MAX} ms"
        )
    # Past the newest setpoint (itself about lead ahead): a late host, a step of the stream,
    # and the wait from ENABLE to the first setpoint, each within jitter plus two periods.
    watchdog_ms = max(_ceil_ms(2.0 * period_us + jitter_ms * 1000.0), _ceil_ms(2 * cycle_us))
    if watchdog_ms > WATCHDOG_MS_MAX:
        raise TimingError(
            f"rate {rate_hz:g} Hz: the watchdog would be {watchdog_ms} ms, above the drives' "
            f"{WATCHDOG_MS_MAX} ms"
        )
    # Group stop: a peer's statuses may come as late as the host's setpoints.
    periods = max(PEER_PERIODS_MIN, math.ceil((jitter_ms * 1000.0 + period_us) / period_us))
    if periods > PEER_PERIODS_MAX:
        raise TimingError(
            f"rate {rate_hz:g} Hz: group stop would need {periods} periods of silence, above "
            f"the drives' {PEER_PERIODS_MAX}"
        )
    return RealtimeTiming(rate_hz, cycle_us, jitter_ms, lead_ms, watchdog_ms, periods)


def _lead_ms(period_us: float, cycle_us: int, jitter_ms: float) -> int:
    """The lead rule alone: max(2 T, T + J) in whole ms, 4 ms steps and whole cycles."""
    lead_ms = _ceil_ms(max(2.0 * period_us, period_us + jitter_ms * 1000.0))
    while lead_ms % LEAD_MS_STEP != 0 or (lead_ms * 1000) % cycle_us != 0:
        lead_ms += 1
    return lead_ms


def _best_rate_hz(period_us: float, cycle_us: int, jitter_ms: float) -> float:
    """The highest rate below 1 / period_us (to 0.1 %) whose lead, rounded as realtime_timing
    rounds it, fits the buffer: the figure a refusal names. Searched, not estimated, so that
    the rounding cannot make it contradict the refusal (the 4 ms steps make the rates that fit
    no interval). 0: none up to 10 s periods."""
    period = max(float(cycle_us), period_us)
    while period <= 1e7:
        if _lead_ms(period, cycle_us, jitter_ms) * 1000 <= (DRIVE_KNOTS - 2) * period + 1e-6:
            return 1e6 / period
        period *= 1.001
    return 0.0


def default_jitter_ms(vm: bool) -> float:
    return JITTER_MS_VM if vm else JITTER_MS_NATIVE


def guest_cycle_us(rate_hz: float) -> tuple[int, str]:
    """The drives' cycle in a guest and why: CYCLE_US_VM, or for a faster stream the slowest
    cycle that still runs one per setpoint and that the lead can be made of (a whole number of
    us dividing the period and 4 ms), so that each setpoint's time is a cycle's."""
    why = (
        f"in the guest: its one CPU carries three drives, and at the drives' {CYCLE_US_NATIVE} "
        'us they fell seconds behind their timers (docs/protocol.md, "Measured in the guest")'
    )
    period_us = 1e6 / rate_hz if math.isfinite(rate_hz) and rate_hz > 0.0 else 0.0
    if period_us >= CYCLE_US_VM:
        return CYCLE_US_VM, why + f"; {CYCLE_US_VM} us serves {rate_hz:g} Hz"
    whole = round(period_us)
    if abs(period_us - whole) < 1e-6:
        for c in range(min(whole, CYCLE_US_VM), CYCLE_US_NATIVE - 1, -1):
            if whole % c == 0 and (LEAD_MS_STEP * 1000) % c == 0:
                return c, why + f"; {rate_hz:g} Hz needs a cycle of at most {whole} us"
    return CYCLE_US_NATIVE, why + f"; {rate_hz:g} Hz has no slower cycle than {CYCLE_US_NATIVE} us"


def default_timing(rate_hz: float, vm: bool, jitter_ms: float | None = None) -> RealtimeTiming:
    """realtime_timing with the cycle and jitter allowance of where the exchange runs: the
    drives' own cycle natively, guest_cycle_us in a guest (the reason kept for the log)."""
    cycle, why = guest_cycle_us(rate_hz) if vm else (CYCLE_US_NATIVE, "the drives' own")
    jitter = jitter_ms if jitter_ms is not None else default_jitter_ms(vm)
    return replace(realtime_timing(rate_hz, cycle, jitter), cycle_reason=why, guest=vm)
