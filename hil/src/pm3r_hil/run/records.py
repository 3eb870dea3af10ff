"""The records of one `pm3r-hil run`: what is asked (RunConfig, ClosedLoop, DriveLaunch), what
is planned (Plan), what the drives and the plant said (NodeRecord, PlantRecord, RunRecord), and
the plain functions of them. pm3r_hil.run.runner fills them; the checker, the report, the
commands and record_json read them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, Literal

import can

from pm3r_hil.can.candump import LoggedFrame
from pm3r_hil.can.protocol import (
    NODES,
    Compact,
    Decomp,
    Fault,
    FaultCode,
    Heartbeat,
    Profile,
    Servo,
    Status,
    Variant,
    Vec3,
    Wrench,
)
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.run.realtime import RealtimeTiming

Timing = Literal["lockstep", "realtime"]
FfMode = Literal["on", "off"]


class RunError(Pm3rHilError, RuntimeError):
    """The run could not be carried out (not a check failing: a setup that cannot work)."""


# s: the fade-in of the closed-loop runs of make hil, make bench and the HIL suite, which start
# from rest at home (the reference library's from_rest:S:SPEC, which every consumer of the
# trajectory, the reference included, reads alike); 0.2 s keeps the fade's acceleration and
# jerk on coning (28 rad/s^2, 1e3 rad/s^3) well inside the machines' limits.
FROM_REST_S: Final = 0.2


def from_rest(spec: str, fade_s: float = FROM_REST_S) -> str:
    """The trajectory spec of `spec` faded in from rest over fade_s seconds (0: spec itself)."""
    return f"from_rest:{fade_s:g}:{spec}" if fade_s > 0.0 else spec


@dataclass(frozen=True)
class ClosedLoop:
    """A closed-loop run: pm3r-plant on its own bus stands in for the motors, screws, encoders
    and mechanism; the drives run their servo loops on its encoder angles.

    ff "on": the torque and the friction feedforward (the drives' default); "off": both off,
    only the velocity feedforward (omega_cmd into the velocity loop) is left. Sent as SET_FF
    after ENABLE, so the run does not depend on the drives' default.
    """

    plant: Path  # the pm3r-plant program
    plant_params: Path  # the plant's machine: the drives' (no model mismatch) or another
    ff: FfMode = "on"
    channel: str = "vcan1"  # the plant's bus
    cycle_us: int = 100  # the control cycle of drives and plant, us
    log: Path | None = None  # the plant's CSV log (one row per cycle)
    substeps: int | None = None  # plant RK4 sub-steps per cycle (None: the plant's default)
    plant_args: tuple[str, ...] = ()  # more plant options, e.g. ("--fault", "jam:2@0.3")
    # Seconds of trajectory streamed on after a fault (each setpoint then a PING of every
    # drive, whether or not it answers setpoints in FAULT), so that the drives' hold runs on
    # the plant for that long; 0 ends the stream at the fault as in open loop.
    hold_s: float = 0.0
    drive_args: tuple[str, ...] = ()  # more drive options for this run, e.g. ("--kp", "100")
    # s: the report's closed_loop_settled leaves out the first settle_s of the run (the loops'
    # start on a machine already moving at the trajectory's speed); closed_loop has it all.
    settle_s: float = 0.1

    @property
    def cycle_rate_hz(self) -> float:
        return 1e6 / self.cycle_us


@dataclass(frozen=True)
class RunConfig:
    trajectory: str  # a built-in name or a trajectory CSV file
    params: Path  # machine parameter file (JSON), for the reference and the drives
    rate_hz: float = 1000.0  # setpoints per second
    duration_s: float | None = None  # default: the trajectory's natural length
    variant: Variant = Variant.F32
    timing: Timing = "lockstep"
    channel: str = "vcan0"
    step_timeout_s: float = 2.0  # lockstep: the longest wait for one setpoint's statuses
    # Real time: how late the host may send a setpoint, ms (None: pm3r_hil.run.realtime's default
    # for where the exchange runs); the lead and the watchdog follow from it and the rate.
    jitter_ms: float | None = None
    nodes: tuple[int, ...] = NODES
    # Sent once after ENABLE, before setpoint 0 (firmware/protocol/README.md: "before the
    # setpoint it should first apply to"); None sends no Wrench frame at all.
    wrench: Wrench | None = None
    decomp: bool = False  # SET_MODE with decomp_stream: a Decomp_N after every status
    closed_loop: ClosedLoop | None = None  # None: open loop (the drives' default)
    # SET_MODE profile. COMPACT: SetpointCompact frames, Compact_N answers (lockstep only: a
    # Compact frame has no time, and a real-time drive's values are at its cycle's), and a
    # REQUEST_STATUS to every drive before every full_status_every-th setpoint (0: none).
    profile: Profile = Profile.VERIFICATION
    full_status_every: int = 100


@dataclass(frozen=True)
class Plan:
    """What will be streamed and what must come back."""

    config: RunConfig
    time_us: tuple[int, ...]  # per setpoint
    frames: tuple[can.Message, ...]  # the Setpoint frames, encoded
    guard_index: int | None  # first sample the reference's guard refuses, if any
    guard_status: int  # its verdict (pm3r_status), 0 if none
    wrench_frame: can.Message | None = None  # the Wrench frame, encoded, if the run has one
    # The trajectory at its first sample: where the plant starts (closed loop).
    phi0: Vec3 = (0.0, 0.0, 0.0)  # rad
    dphi0: Vec3 = (0.0, 0.0, 0.0)  # rad/s
    leads: Vec3 = (0.0, 0.0, 0.0)  # m/rev per chain: the Compact frames' angles as travel
    # Compact profile: the LSBs of Compact_N's theta_cmd (rad), omega_cmd (rad/s) and tau
    # (N*m), from the DBC: the checker's half-LSB allowance.
    compact_lsb: Mapping[str, float] | None = None

    @property
    def count(self) -> int:
        """Setpoints to send: up to and including the guard's sample, else all."""
        return len(self.frames)


@dataclass
class NodeRecord:
    """Everything one drive said during the run."""

    node: int
    boot: Heartbeat | None = None  # its boot heartbeat (drives started by this run)
    baseline: Heartbeat | None = None  # the ENABLE acknowledgement: counters start here
    final: Heartbeat | None = None  # the acknowledgement of the closing PING
    status: dict[int, Status] = field(default_factory=dict)  # by setpoint index
    compact: dict[int, Compact] = field(default_factory=dict)  # profile COMPACT: by index
    decomp: dict[int, Decomp] = field(default_factory=dict)
    servo: dict[int, Servo] = field(default_factory=dict)  # closed loop: by setpoint index
    faults: list[Fault] = field(default_factory=list)
    heartbeats: list[Heartbeat] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # unexpected frames, refused commands


@dataclass
class PlantRecord:
    """What the plant did: its exit status, its closing JSON line and what it said."""

    argv: tuple[str, ...]
    exit_status: int | None = None  # None: not stopped (the run ended before)
    summary: dict[str, object] | None = None  # {"cycles": N, "refused": {...}, "missing": {...}}
    stderr: str = ""
    log: str | None = None  # the CSV log's file name, in the run's output folder
    exited_early: bool = False  # it had ended before the run asked it to


@dataclass
class RunRecord:
    plan: Plan
    nodes: dict[int, NodeRecord]
    sent: int = 0  # setpoints sent
    timeout_at: int | None = None  # index of the setpoint whose statuses did not all come
    stopped_by_fault_at: int | None = None  # index at which a fault ended the stream
    bad_frames: list[str] = field(default_factory=list)  # frames not in the DBC's shape
    capture: list[LoggedFrame] = field(default_factory=list)
    canonical: list[LoggedFrame] = field(default_factory=list)  # lockstep only
    exited_early: dict[int, int] = field(default_factory=dict)  # node: status, before the end
    drive_exit: dict[int, int] = field(default_factory=dict)  # node: status after being stopped
    in_vm: bool = False  # the exchange ran inside the VM of pm3r_hil.testbed.guest
    step_rtt_s: list[float] = field(default_factory=list)  # lockstep: send to the last status
    wall_s: float = 0.0  # seconds of streaming
    setup_s: float = 0.0  # seconds from start to the first setpoint
    plant: PlantRecord | None = None  # closed loop
    hold_sent: int = 0  # closed loop: setpoints streamed after the fault (ClosedLoop.hold_s)
    realtime: RealtimeTiming | None = None  # real time: the lead and watchdog used
    enable_tokens: dict[int, int] = field(default_factory=dict)  # real time: ENABLE's, per node
    enable_attached: bool = False  # real time: the drives were attached (wrench_frame)
    # Real time, from the record's kernel time stamps (s): each setpoint's departure less its
    # schedule (setpoint 0's departure plus its time), and the drives' statuses' lateness past
    # the time their clock reached the setpoint (stream_realtime; None: not measured).
    departure_late_s: list[float] = field(default_factory=list)
    status_late_s: dict[int, list[float]] = field(default_factory=dict)
    record_drops: int = 0  # frames candump reported dropped
    # Real time, compact profile: the REQUEST_STATUS commands the player sends each drive.
    full_requests: int = 0


@dataclass(frozen=True)
class DriveLaunch:
    """How to start the drives: the program and the options every one of them gets."""

    program: Path
    extra_args: tuple[str, ...] = ()  # e.g. ("--no-timing",)
    # The drives' machine file when it is not the run's (tests of the checker only: a drive
    # configured for another machine than the reference's must fail).
    params: Path | None = None


def stream_time_s(time_us: int, t0_us: int = 0) -> float:
    """A drive's 32-bit time stamp in s on the stream's time base: the time nearest t0_us
    (setpoint 0's) modulo 2^32. A drive clock runs modulo 2^32 us, and in real time it starts
    the lead short of setpoint 0's time, so a fault in the lead of a stream that starts at 0
    is stamped 2^32 - lead (not 4294.96 s but -lead)."""
    d = (time_us - t0_us) & 0xFFFFFFFF
    return (t0_us + (d - (1 << 32) if d >= 1 << 31 else d)) / 1e6


def fault_summary(fault: Fault, t0_us: int = 0) -> str:
    """One fault in words, its time on the stream's base (stream_time_s; t0_us setpoint 0's)."""
    what = fault.fault.name
    if fault.fault == FaultCode.CORE:
        what += f" (pm3r_status {fault.core_status})"
    elif fault.fault == FaultCode.WATCHDOG:
        what += f" ({fault.detail} us)"
    elif fault.fault in (FaultCode.FOLLOWING_ERROR, FaultCode.POWER_STAGE):
        what += f" (detail {fault.detail})"
    elif fault.fault == FaultCode.PEER:
        what += f" (drive {fault.detail})"
    return f"{what} at seq {fault.seq}, t = {stream_time_s(fault.time_us, t0_us):.6f} s"
