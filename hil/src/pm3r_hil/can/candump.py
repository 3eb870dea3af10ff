"""CAN logs in candump's log format (`candump -l`), which can-utils and python-can both read.

One line a frame: `(SECONDS.MICROS) CHANNEL ID#DATA` for classic CAN and `ID##FDATA` for CAN FD
(F the flags nibble: 1 bit-rate switch, 2 error state indicator), ID in hex, 3 digits standard
and 8 extended, data in upper-case hex. canplayer replays such a file, log2asc converts it, and
python-can's CanutilsLogReader (can.LogReader on *.log) reads it.

A run keeps two logs (pm3r_hil.run.runner): the capture, every frame with the host's clock in the
order it was sent or received; and in lockstep, the canonical log, whose order and time stamps
are functions of the exchange only, so that two lockstep runs of the same input give the same
file byte for byte.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import can

CANFD_BRS = 0x1
CANFD_ESI = 0x2


@dataclass(frozen=True)
class LoggedFrame:
    timestamp: float  # s
    msg: can.Message
    sent: bool  # True: the host sent it; False: received from the bus


def frame_text(msg: can.Message) -> str:
    """One frame as candump writes it, ID#DATA (ID##FDATA for CAN FD), no time or channel."""
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    data = bytes(msg.data).hex().upper()
    if msg.is_fd:
        flags = (CANFD_BRS if msg.bitrate_switch else 0) | (
            CANFD_ESI if msg.error_state_indicator else 0
        )
        return f"{ident}##{flags:X}{data}"
    if msg.is_remote_frame:
        return f"{ident}#R"
    return f"{ident}#{data}"


def candump_line(timestamp: float, channel: str, msg: can.Message) -> str:
    """One frame as candump -l writes it (without the newline)."""
    # Negative times (none are written here) would not parse; clamp defensively.
    return f"({max(timestamp, 0.0):.6f}) {channel} {frame_text(msg)}"


def write_candump(path: Path, channel: str, frames: Iterable[LoggedFrame]) -> int:
    """Writes the frames in the order given; returns how many."""
    count = 0
    with path.open("w", encoding="ascii", newline="\n") as f:
        for fr in frames:
            f.write(candump_line(fr.timestamp, channel, fr.msg) + "\n")
            count += 1
    return count


def parse_candump_line(line: str) -> can.Message | None:
    """One candump -l/-L line, `(SECONDS.MICROS) CHANNEL ID#DATA` or `ID##FDATA`, as a message
    with that time stamp; None for a line of another shape (candump's drop reports)."""
    parts = line.split()
    if len(parts) != 3 or not (parts[0].startswith("(") and parts[0].endswith(")")):
        return None
    try:
        stamp = float(parts[0][1:-1])
        ident, sep, rest = parts[2].partition("#")
        if not sep:
            return None
        arb = int(ident, 16)
        extended = len(ident) > 3
        if rest.startswith("#"):
            flags = int(rest[1], 16)
            data = bytes.fromhex(rest[2:])
            return can.Message(
                timestamp=stamp,
                arbitration_id=arb,
                is_extended_id=extended,
                is_fd=True,
                bitrate_switch=bool(flags & CANFD_BRS),
                error_state_indicator=bool(flags & CANFD_ESI),
                data=data,
                channel=parts[1],
            )
        if rest.startswith("R"):
            return can.Message(
                timestamp=stamp,
                arbitration_id=arb,
                is_extended_id=extended,
                is_remote_frame=True,
                channel=parts[1],
            )
        return can.Message(
            timestamp=stamp,
            arbitration_id=arb,
            is_extended_id=extended,
            data=bytes.fromhex(rest),
            channel=parts[1],
        )
    except (ValueError, IndexError):
        return None


def read_candump(path: Path) -> list[can.Message]:
    """The frames of a candump log, by python-can's own reader."""
    return list(can.CanutilsLogReader(str(path)))
