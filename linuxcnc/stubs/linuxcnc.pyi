# The part of LinuxCNC's Python module `linuxcnc` (Debian's python3-linuxcnc, for /usr/bin/python3
# only) that headless.py uses, typed for mypy: the venv cannot import the real one.
from typing import Any

STATE_ESTOP: int
STATE_ESTOP_RESET: int
STATE_ON: int
STATE_OFF: int
MODE_MANUAL: int
MODE_AUTO: int
MODE_MDI: int
AUTO_RUN: int
INTERP_IDLE: int

class stat:  # noqa: N801 (the module's own name)
    task_state: int
    task_mode: int
    interp_state: int
    queue: int
    inpos: bool
    current_vel: float
    # joint and axis positions, degrees for the rotary axes A B C (indices 3 to 5)
    actual_position: tuple[float, ...]
    homed: tuple[int, ...]
    # one dictionary per joint (fault, enabled, homed, ferror_current, ferror_highmark, ...)
    joint: tuple[dict[str, Any], ...]
    def poll(self) -> None: ...

class command:  # noqa: N801 (the module's own name)
    def state(self, state: int) -> None: ...
    def mode(self, mode: int) -> None: ...
    def wait_complete(self, timeout: float = ...) -> int: ...
    def home(self, joint: int) -> None: ...
    def mdi(self, command: str) -> None: ...
    def feedrate(self, scale: float) -> None: ...
    def auto(self, mode: int, line: int = ...) -> None: ...
    def program_open(self, path: str) -> None: ...

class error_channel:  # noqa: N801 (the module's own name)
    # (kind, text), or None when no message is waiting
    def poll(self) -> tuple[int, str] | None: ...
