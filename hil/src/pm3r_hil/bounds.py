"""What each numeric option of the host commands may be: one table per program, read both by
the help text and by the check, which argparse makes while it parses the command line (before
any file is read or any program started). A value outside its bound is a usage error (exit 2)
whose message gives the bound and the reason for it (docs/input.md)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Final

from pm3r_hil.run.realtime import JITTER_MS_MAX

# us: the largest time stamp a Setpoint or Status frame carries (32-bit time_us, pm3r.dbc).
TIME_US_MAX: Final = 2**32 - 1
STREAM_S_MAX: Final = TIME_US_MAX / 1e6
# Setpoints in one run: the host keeps every sample's expected values and frame in memory (a few
# kB each with the logs), so a run stays within a few GB.
SETPOINTS_MAX: Final = 1_000_000


@dataclass(frozen=True)
class Bound:
    """lo <= value <= hi (lo excluded when lo_open), in unit; why: where the bound comes from."""

    lo: float
    hi: float
    unit: str
    why: str
    integer: bool = False
    lo_open: bool = False

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        lo_op = "<" if self.lo_open else "<="
        return f"{self.lo:.10g} {lo_op} value <= {self.hi:.10g}{unit}"

    def check(self, raw: str) -> float:
        """The value of raw, or ArgumentTypeError with the bound and its reason (argparse
        puts the option's name in front)."""
        try:
            value = float(int(raw, 10)) if self.integer else float(raw)
        except ValueError:
            kind = "a whole number" if self.integer else "a number"
            raise argparse.ArgumentTypeError(
                f"needs {kind}, {self.text()} ({self.why}), got {raw!r}"
            ) from None
        low_ok = value > self.lo if self.lo_open else value >= self.lo
        if not (math.isfinite(value) and low_ok and value <= self.hi):
            raise argparse.ArgumentTypeError(f"{raw}: outside {self.text()} ({self.why})")
        return value


def _parser(flag: str, bound: Bound) -> Callable[[str], float | int]:
    def parse(raw: str) -> float | int:
        value = bound.check(raw)
        return int(value) if bound.integer else value

    parse.__name__ = flag.lstrip("-").replace("-", "_")
    return parse


def add_bounded(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    flag: str,
    table: Mapping[str, Bound],
    help_text: str,
    **kwargs: Any,
) -> None:
    """parser.add_argument(flag, ...) with the type that checks table[flag] and the bound at
    the end of the help."""
    bound = table[flag]
    parser.add_argument(
        flag, type=_parser(flag, bound), help=f"{help_text} [{bound.text()}]", **kwargs
    )


_RATE: Final = Bound(
    1.0, 100_000.0, "Hz", "a setpoint per drive cycle at most, and pm3r-drive's fastest cycle"
)
_DURATION: Final = Bound(
    0.0, STREAM_S_MAX, "s", "the frames' 32-bit time stamps in us", lo_open=True
)
_STEP_TIMEOUT: Final = Bound(
    0.0, 3600.0, "s", "a drive silent for an hour is gone; longer only hides a hang", lo_open=True
)
_CYCLE_RATE: Final = Bound(
    100.0, 100_000.0, "Hz", "pm3r-drive --cycle-rate's range (a whole number of us)"
)
_SUBSTEPS: Final = Bound(1, 1000, "", "pm3r-plant --substeps' range", integer=True)
_SETTLE: Final = Bound(0.0, STREAM_S_MAX, "s", "within the stream")
_HOLD: Final = Bound(0.0, 3600.0, "s", "the drives' hold after a fault, streamed on")
_KP: Final = Bound(
    0.0, 1e5, "1/s", "pm3r-drive --kp's range (and at most pi times its --fv)", lo_open=True
)

_BITRATE: Final = Bound(
    10_000, 1_000_000, "bit/s", "the arbitration phase of CAN and CAN FD", integer=True
)
_DATA_BITRATE: Final = Bound(
    125_000, 12_000_000, "bit/s", "the CAN FD data phase adapters reach", integer=True
)

# The bounds of the options pm3r-hil run and compare share (alike in both).
_RUN_AND_COMPARE: Final[Mapping[str, Bound]] = {
    "--bitrate": _BITRATE,
    "--data-bitrate": _DATA_BITRATE,
    "--rate": _RATE,
    "--duration": _DURATION,
    "--step-timeout": _STEP_TIMEOUT,
    "--cycle-rate": _CYCLE_RATE,
    "--substeps": _SUBSTEPS,
    "--settle": _SETTLE,
}

RUN_BOUNDS: Final[Mapping[str, Bound]] = {
    **_RUN_AND_COMPARE,
    "--hold": _HOLD,
    "--jitter-ms": Bound(0.0, JITTER_MS_MAX, "ms", "beyond, no rate has a watchdog in range"),
    "--full-status-every": Bound(
        1, SETPOINTS_MAX, "", "once per run at the least: a run holds this many", integer=True
    ),
}

COMPARE_BOUNDS: Final[Mapping[str, Bound]] = {
    **_RUN_AND_COMPARE,
    "--kp": _KP,
    "--from-rest": Bound(0.0, 1000.0, "s", "from_rest:S:SPEC's fade time (0: no fade)"),
    "--goal": Bound(
        0.0,
        1.0,
        "",
        "a ratio FF on / FF off above 1 would be feedforward making it worse",
        lo_open=True,
    ),
}

VM_BOUNDS: Final[Mapping[str, Bound]] = {
    "--timeout": Bound(0.0, 86_400.0, "s", "a day; a longer command is a hang", lo_open=True),
}

IDENT_BOUNDS: Final[Mapping[str, Bound]] = {
    "--cutoff": Bound(
        0.0, 50_000.0, "Hz", "below the Nyquist rate of the fastest drive cycle", lo_open=True
    ),
    "--condition-max": Bound(1.0, 1e15, "", "a condition number is >= 1; 1e15 is double's end"),
    "--torque-noise": Bound(0.0, 128.0, "N*m", "the plant torque frame's range"),
    "--duration": Bound(0.1, 600.0, "s", "pm3r-ref excitation --duration's range"),
    "--evaluations": Bound(
        1, 100_000, "", "pm3r-ref excitation --evaluations' range", integer=True
    ),
    "--harmonics": Bound(3, 20, "", "pm3r-ref excitation --harmonics' range", integer=True),
    "--cycle-rate": _CYCLE_RATE,
}


COMMISSION_BOUNDS: Final[Mapping[str, Bound]] = {
    "--from-rest": COMPARE_BOUNDS["--from-rest"],
    "--rate": _RATE,
    "--duration": _DURATION,
    "--cycle-rate": _CYCLE_RATE,
    "--ident-duration": IDENT_BOUNDS["--duration"],
    "--harmonics": IDENT_BOUNDS["--harmonics"],
    "--evaluations": IDENT_BOUNDS["--evaluations"],
    "--goal": Bound(1.0, 1e9, "", "a ratio FF off / FF on below 1 is feedforward making it worse"),
}


def check_setpoints(rate_hz: float, duration_s: float) -> int:
    """The number of setpoints of duration_s at rate_hz (floor(duration * rate) + 1, as pm3r-ref
    simulate counts them), or ValueError past SETPOINTS_MAX, before any is made."""
    n = math.floor(duration_s * rate_hz + 1e-9) + 1
    if n > SETPOINTS_MAX:
        raise ValueError(
            f"{duration_s:g} s at {rate_hz:g} Hz is {n} setpoints, more than the "
            f"{SETPOINTS_MAX} a run holds (the host keeps every one's expected values): a "
            "shorter --duration or a lower --rate"
        )
    return n
