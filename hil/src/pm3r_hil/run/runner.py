"""The bus half of `pm3r-hil run`: streams a planned setpoint sequence to the drives over CAN
and collects what they say (pm3r_hil.run.planning makes the plan, pm3r_hil.check.checker judges).

This module needs python-can and cantools only (no numpy, no reference library), so that the
VM, where Python runs some thirty times slower, imports little: `python -m pm3r_hil.run.exchange`
runs exactly this code inside it.

Lockstep (the default): send setpoint k, wait for the Status of every drive with that sequence
number (the drives answer one status per accepted setpoint, at exactly its time), then k + 1.
Real time: the lead and the drives' watchdog follow from the rate (pm3r_hil.run.realtime, set by
SET_MODE in IDLE); setpoints go out by the host's clock at the rate, the lead ahead of the
drives' clock (which the first setpoint sets to its time less the lead), and statuses are
matched to their setpoint by sequence number as they come.

Where the reference's guard refuses a sample (singularity_approach), the stream ends there: the
drives must refuse that same setpoint with a CORE fault carrying the reference's verdict.

Nothing here judges the values: pm3r_hil.check.checker does, on the RunRecord this returns.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Final, TextIO, TypeVar

import can
from can.typechecking import CanFilter

from pm3r_hil.can.candump import LoggedFrame, frame_text, parse_candump_line, write_candump
from pm3r_hil.can.protocol import (
    Command,
    CommandResult,
    Compact,
    Decomp,
    DriveFrame,
    DriveState,
    Fault,
    Heartbeat,
    HostFrame,
    OutputMode,
    Profile,
    Protocol,
    ProtocolError,
    Servo,
    Status,
    Variant,
)
from pm3r_hil.run.realtime import (
    RealtimeTiming,
    TimingError,
    default_jitter_ms,
    default_timing,
    in_uml_guest,
    realtime_timing,
)
from pm3r_hil.run.records import (
    DriveLaunch,
    FfMode,
    NodeRecord,
    Plan,
    PlantRecord,
    RunConfig,
    RunError,
    RunRecord,
)
from pm3r_hil.testbed.guest import in_vm

_PerSetpoint = TypeVar("_PerSetpoint", Status, Decomp, Servo)

log = logging.getLogger(__name__)
# Every frame the host sends (.tx) and receives (.rx), at DEBUG (pm3r-hil run -vv).
log_tx = log.getChild("tx")
log_rx = log.getChild("rx")

# Seconds a drive may take from its start to its boot heartbeat, and to acknowledge a command
# (generous: under QEMU's TCG a process start takes a second or two).
BOOT_TIMEOUT_S: Final = 20.0
COMMAND_TIMEOUT_S: Final = 5.0
# Progress lines: at most one per this many seconds.
PROGRESS_PERIOD_S: Final = 2.0
# Seconds the plant waits for a drive's torque of one cycle before it reports the node and
# exits: in lockstep the drives run cycles only when setpoints come, so this must cover the
# drives' start, the session's opening and the slowest host step (the VM's Python).
PLANT_LOCKSTEP_TIMEOUT_S: Final = 120.0
# Milliseconds a closed-loop lockstep drive waits for the plant's encoder frame of a cycle
# before it faults ENCODER (pm3r-drive --plant-timeout-ms; its own default is 1 s).
DRIVE_PLANT_TIMEOUT_MS: Final = 20000
# Seconds the plant may take to write its log and exit after SIGTERM.
PLANT_STOP_TIMEOUT_S: Final = 30.0
# PlantEncoder's frame ID (firmware/protocol/pm3r_plant.dbc, docs/plant.md).
PLANT_ENCODER_ID: Final = 0x210


# --- The bus and what goes over it ---------------------------------------------------------


class Link:
    """One socket on the bus: sends, receives, decodes, and keeps both logs' raw material.

    The canonical log groups frames by epoch: -1 before the stream, k for setpoint k, count
    after it. A host frame takes the current epoch; a drive's frame takes the index of that
    drive's newest status (a drive's frames come in its own order, whatever the interleaving
    with the others), except a heartbeat acknowledging a command of a later epoch, which takes
    that command's epoch.
    """

    def __init__(self, bus: can.BusABC, protocol: Protocol, records: dict[int, NodeRecord]):
        self.bus = bus
        self.protocol = protocol
        self.records = records
        self.t0 = time.monotonic()
        self.capture: list[LoggedFrame] = []
        self.epoch = -1
        self._node_epoch = dict.fromkeys(records, -1)
        self._token_epoch: dict[tuple[int, int], int] = {}
        self._groups: dict[int, list[tuple[int, can.Message]]] = {}
        self._token = 0
        self.bad_frames: list[str] = []

    def now(self) -> float:
        return time.monotonic() - self.t0

    def next_token(self) -> int:
        self._token = (self._token + 1) & 0xFF
        return self._token

    def send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=1.0)
        except can.CanError as exc:
            raise RunError(f"cannot send on the bus: {exc}") from exc
        self.capture.append(LoggedFrame(self.now(), msg, sent=True))
        if log_tx.isEnabledFor(logging.DEBUG):
            log_tx.debug("t = %.6f s %s", self.now(), frame_text(msg))
        self._groups.setdefault(self.epoch, []).append((0, msg))

    def send_command(
        self,
        node: int,
        command: Command,
        output_mode: OutputMode = OutputMode.FEEDFORWARD,
        decomp_stream: bool = False,
        *,
        profile: Profile = Profile.VERIFICATION,
    ) -> int:
        """Sends a command with a fresh token; returns the token its acknowledgement carries."""
        token = self.next_token()
        self.send(
            self.protocol.command_frame(
                node, command, token, output_mode, decomp_stream, profile=profile
            )
        )
        self._token_epoch[(node, token)] = self.epoch
        return token

    def command_frame(self, node: int, command: Command) -> tuple[can.Message, int]:
        """A command with a fresh token, not sent (the real-time player sends it): the frame
        and the token its acknowledgement carries."""
        token = self.next_token()
        self._token_epoch[(node, token)] = self.epoch
        return self.protocol.command_frame(node, command, token), token

    def recorded(self, msg: can.Message, stamp: float) -> DriveFrame | None:
        """A frame of the real-time record (candump's, kernel time stamp in s since the
        stream's first frame): logged as sent by the host (its own setpoints and commands,
        by ID) or taken as received."""
        decoded = self._decoded(msg, stamp, sent_ok=True)
        if decoded is None:
            self.capture.append(LoggedFrame(stamp, msg, sent=True))
            self._groups.setdefault(self.epoch, []).append((0, msg))
            return None
        self.capture.append(LoggedFrame(stamp, msg, sent=False))
        self._group_drive_frame(decoded, msg)
        return decoded

    def _decoded(self, msg: can.Message, stamp: float, sent_ok: bool = False) -> DriveFrame | None:
        """A drive frame of this run, or None (a problem noted unless it is a host frame and
        sent_ok: the record holds the host's own frames too)."""
        try:
            decoded = self.protocol.decode(msg)
        except ProtocolError as exc:
            self.bad_frames.append(f"t = {stamp:.3f} s: {exc}")
            return None
        if decoded is None:
            self.bad_frames.append(
                f"t = {stamp:.3f} s: ID 0x{msg.arbitration_id:x} is not in the DBC"
            )
            return None
        if isinstance(decoded, HostFrame):
            if not sent_ok:
                # Another host on the bus (or our own frame echoed): logged, not used.
                self.bad_frames.append(f"t = {stamp:.3f} s: a host frame {decoded.name} seen")
            return None
        if decoded.node not in self.records:
            return None
        return decoded

    def send_set_ff(self, node: int, torque: bool, friction: bool) -> int:
        """SET_FF with a fresh token; returns the token its acknowledgement carries."""
        token = self.next_token()
        self.send(self.protocol.set_ff_frame(node, token, torque, friction))
        self._token_epoch[(node, token)] = self.epoch
        return token

    def receive(self, deadline: float) -> DriveFrame | None:
        """The next frame from a drive of this run, until the deadline (monotonic s)."""
        while True:
            left = deadline - self.now()
            if left <= 0.0:
                return None
            try:
                msg = self.bus.recv(timeout=left)
            except can.CanError as exc:
                raise RunError(f"cannot receive from the bus: {exc}") from exc
            if msg is None:
                return None
            stamp = self.now()
            self.capture.append(LoggedFrame(stamp, msg, sent=False))
            if log_rx.isEnabledFor(logging.DEBUG):
                log_rx.debug("t = %.6f s %s", stamp, frame_text(msg))
            decoded = self._decoded(msg, stamp)
            if decoded is None:
                continue
            self._group_drive_frame(decoded, msg)
            return decoded

    def _group_drive_frame(self, frame: DriveFrame, msg: can.Message) -> None:
        node = frame.node
        if isinstance(frame, Status):
            self._node_epoch[node] = max(self._node_epoch[node], self.epoch_of_seq(frame.seq))
        elif isinstance(frame, Compact):
            self._node_epoch[node] = max(self._node_epoch[node], self.epoch_of_seq8(frame.seq8))
        epoch = self._node_epoch[node]
        if isinstance(frame, Heartbeat):
            epoch = max(epoch, self._token_epoch.get((node, frame.token), -1))
        self._groups.setdefault(epoch, []).append((node, msg))

    def epoch_of_seq(self, seq: int) -> int:
        """The setpoint index of a sequence number: the newest sent index with that seq."""
        newest = max(self.epoch, 0)
        return newest - ((newest - seq) & 0xFFFF)

    def epoch_of_seq8(self, seq8: int) -> int:
        """The setpoint index of a Compact frame's seq (its low 8 bits), as epoch_of_seq."""
        newest = max(self.epoch, 0)
        return newest - ((newest - seq8) & 0xFF)

    def canonical(self, time_us: Sequence[int], rate_hz: float) -> list[LoggedFrame]:
        """The canonical log: per epoch, the host's frames, then drive 1's, 2's, 3's."""
        out: list[LoggedFrame] = []
        end = (time_us[-1] / 1e6 + 1.0 / rate_hz) if time_us else 0.0
        for epoch in sorted(self._groups):
            if epoch < 0:
                stamp = 0.0
            elif epoch < len(time_us):
                stamp = time_us[epoch] / 1e6
            else:
                stamp = end
            for _, msg in sorted(self._groups[epoch], key=lambda item: item[0]):
                out.append(LoggedFrame(stamp, msg, sent=False))
        return out


# --- The drive processes -------------------------------------------------------------------


# Real time in a guest (User-mode Linux: one CPU for the player, the recorder, three drives,
# the plant and the bridge; every process root): the CPU goes to the stream's processes in the
# order of their deadlines. The player first (a late setpoint is late for every drive), then the
# drives and the plant (SCHED_FIFO below it: a drive not scheduled runs its missed cycles on
# resumption, but its statuses come late for its peers' group stop meanwhile); the recorder
# (nice 10, RECORDER_NICE) and the bridge, which only collect, after them. Not natively: there
# the bridge need not be root, and the processes have cores of their own.
PLAYER_FIFO: Final = 2
DRIVE_FIFO: Final = 1


def guest_priority(rt: RealtimeTiming | None, pid: int, priority: int) -> None:
    """SCHED_FIFO at priority for process pid when rt runs in a guest (else nothing); a
    refusal is logged, the run goes on as it would natively."""
    if rt is None or not rt.guest:
        return
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        log.warning("SCHED_FIFO %d for process %d in the guest refused: %s", priority, pid, exc)


class DriveProcesses:
    """The drive programs this run started (one per node); stops them and keeps their output."""

    def __init__(self, launch: DriveLaunch, cfg: RunConfig, log_dir: Path) -> None:
        self.launch = launch
        self.cfg = cfg
        self.log_dir = log_dir
        self.procs: dict[int, subprocess.Popen[bytes]] = {}
        self._logs: dict[int, TextIO] = {}
        self.realtime: RealtimeTiming | None = None  # set by execute for a real-time run

    def argv(self, node: int) -> list[str]:
        return [
            str(self.launch.program),
            "--channel",
            self.cfg.channel,
            "--node",
            str(node),
            "--variant",
            self.cfg.variant.name.lower(),
            f"--{self.cfg.timing}",
            "--params",
            str(self.launch.params or self.cfg.params),
            *self._realtime_args(),
            *self._closed_loop_args(),
            *self.launch.extra_args,
        ]

    def _realtime_args(self) -> list[str]:
        rt = self.realtime
        if rt is None:
            return []
        args = list(rt.drive_args())
        # The closed loop gives its own --cycle-rate (the same cycle: realtime_of).
        return args[2:] if self.cfg.closed_loop is not None else args

    def _closed_loop_args(self) -> list[str]:
        cl = self.cfg.closed_loop
        if cl is None:
            return []
        rate = f"{cl.cycle_rate_hz:g}"
        argv = ["--closed-loop", "--plant-channel", cl.channel, "--cycle-rate", rate]
        if self.cfg.timing == "lockstep":
            # A drive process in the VM can stall for over a second on a loaded machine; the
            # plant's own lockstep timeout is longer still (PLANT_LOCKSTEP_TIMEOUT_S).
            argv += ["--plant-timeout-ms", str(DRIVE_PLANT_TIMEOUT_MS)]
        elif self.realtime is not None:
            # Real time: a plant count may come as late as the host may be (realtime.py).
            argv += ["--encoder-hold-cycles", str(self.realtime.encoder_hold_cycles)]
        return [*argv, *cl.drive_args]

    def start(self) -> None:
        if not os.access(self.launch.program, os.X_OK):
            raise RunError(f"{self.launch.program}: no drive program there (make drive?)")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for node in self.cfg.nodes:
            log = (self.log_dir / f"drive-{node}.log").open("w", encoding="utf-8")
            self._logs[node] = log
            try:
                self.procs[node] = subprocess.Popen(
                    self.argv(node), stdin=subprocess.DEVNULL, stdout=log, stderr=log
                )
            except OSError as exc:
                raise RunError(f"cannot start {self.launch.program}: {exc}") from exc
            guest_priority(self.realtime, self.procs[node].pid, DRIVE_FIFO)

    def exited(self) -> dict[int, int]:
        """Nodes whose process has ended, with the exit status."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self) -> dict[int, int]:
        """SIGTERM to each (by its own pid), SIGKILL after 3 s; returns the exit statuses."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        codes: dict[int, int] = {}
        for node, p in self.procs.items():
            try:
                codes[node] = p.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[node] = p.wait()
        for log in self._logs.values():
            log.close()
        self._logs.clear()
        return codes

    def output(self, node: int) -> str:
        path = self.log_dir / f"drive-{node}.log"
        try:
            return path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""


class PlantProcess:
    """pm3r-plant, started by this run for a closed-loop one: lockstep with the drives, at the
    trajectory's start, on the drives' control cycle; stopped with SIGTERM (it then writes its
    log and prints its summary line)."""

    def __init__(self, plan: Plan, log_dir: Path) -> None:
        cl = plan.config.closed_loop
        if cl is None:
            raise RunError("a plant for an open-loop run")
        self.cl = cl
        self.plan = plan
        self.log_dir = log_dir
        self.proc: subprocess.Popen[bytes] | None = None
        self.log = cl.log if cl.log is not None else log_dir / "plant.csv"
        self.record = PlantRecord(argv=tuple(self.argv()), log=self.log.name)
        self._out: TextIO | None = None
        self._err: TextIO | None = None

    def argv(self) -> list[str]:
        cl, plan = self.cl, self.plan
        timing = plan.config.timing
        argv = [
            str(cl.plant),
            "--params",
            str(cl.plant_params),
            "--channel",
            cl.channel,
            f"--{timing}",
            "--cycle-us",
            str(cl.cycle_us),
            "--phi0",
            ",".join(repr(float(v)) for v in plan.phi0),
            "--dphi0",
            ",".join(repr(float(v)) for v in plan.dphi0),
            "--log",
            str(self.log),
        ]
        if timing == "lockstep":
            argv += ["--lockstep-timeout", f"{PLANT_LOCKSTEP_TIMEOUT_S:g}"]
        else:
            # Held while a drive's servo is off (before ENABLE, after DISABLE), as the
            # lockstep plant waits: without, the machine falls under gravity meanwhile.
            argv.append("--brake")
        if cl.substeps is not None:
            argv += ["--substeps", str(cl.substeps)]
        return [*argv, *cl.plant_args]

    def start(self, await_up: bool = False) -> None:
        """Started; with await_up, returns once its first PlantEncoder is on its bus (drives
        attached: a drive takes the newest frame there, which until then is the previous run's
        plant's last)."""
        if not os.access(self.cl.plant, os.X_OK):
            raise RunError(f"{self.cl.plant}: no plant program there (make plant?)")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._out = (self.log_dir / "plant.out").open("w", encoding="utf-8")
        self._err = (self.log_dir / "plant.log").open("w", encoding="utf-8")
        only: list[CanFilter] = [{"can_id": PLANT_ENCODER_ID, "can_mask": 0x7FF, "extended": False}]
        watch = (
            can.Bus(interface="socketcan", channel=self.cl.channel, fd=True, can_filters=only)
            if await_up
            else None
        )
        try:
            try:
                self.proc = subprocess.Popen(
                    self.argv(), stdin=subprocess.DEVNULL, stdout=self._out, stderr=self._err
                )
            except OSError as exc:
                raise RunError(f"cannot start {self.cl.plant}: {exc}") from exc
            deadline = time.monotonic() + BOOT_TIMEOUT_S
            while watch is not None and watch.recv(timeout=0.1) is None:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise RunError(
                        f"the plant sent no PlantEncoder on {self.cl.channel} within "
                        f"{BOOT_TIMEOUT_S:g} s (exit {self.proc.poll()}): {self.output()[-800:]}"
                    )
        finally:
            if watch is not None:
                watch.shutdown()

    def exited(self) -> bool:
        return self.proc is not None and self.proc.poll() is not None

    def stop(self) -> PlantRecord:
        """SIGTERM (by its own pid), SIGKILL after PLANT_STOP_TIMEOUT_S; reads its summary."""
        rec = self.record
        if self.proc is None:
            return rec
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        elif rec.exit_status is None:
            rec.exited_early = True
        try:
            rec.exit_status = self.proc.wait(timeout=PLANT_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rec.exit_status = self.proc.wait()
        for f in (self._out, self._err):
            if f is not None:
                f.close()
        self._out = self._err = None
        rec.stderr = self.output()
        rec.summary = _plant_summary(self.log_dir / "plant.out")
        return rec

    def output(self) -> str:
        try:
            return (self.log_dir / "plant.log").read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""


def _plant_summary(path: Path) -> dict[str, object] | None:
    """The plant's closing line ({"cycles": N, "refused": {...}, "missing": {...}}), or None."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            doc = json.loads(line)
        except ValueError:
            continue
        if isinstance(doc, dict):
            return {str(k): v for k, v in doc.items()}
    return None


# --- The exchange ----------------------------------------------------------------------------


def store_frame(record: RunRecord, link: Link, frame: DriveFrame) -> None:
    node = record.nodes[frame.node]
    if isinstance(frame, Status):
        _store_per_setpoint(record, link, node.status, frame, "status")
    elif isinstance(frame, Compact):
        k = link.epoch_of_seq8(frame.seq8)
        if k < 0 or k >= record.sent:
            node.problems.append(f"compact status for seq {frame.seq8} (8 bits), never sent")
        elif k in node.compact or k in node.status:
            node.problems.append(f"a second status for setpoint {k} (compact)")
        else:
            node.compact[k] = frame
    elif isinstance(frame, Decomp):
        _store_per_setpoint(record, link, node.decomp, frame, "decomposition")
    elif isinstance(frame, Servo):
        _store_per_setpoint(record, link, node.servo, frame, "servo frame")
    elif isinstance(frame, Fault):
        node.faults.append(frame)
    elif isinstance(frame, Heartbeat):  # a ParamReply is not a run's
        node.heartbeats.append(frame)


def _store_per_setpoint(
    record: RunRecord, link: Link, table: dict[int, _PerSetpoint], frame: _PerSetpoint, what: str
) -> None:
    """A Status or Decomp under its setpoint's index: one per setpoint sent, else a problem."""
    k = link.epoch_of_seq(frame.seq)
    if k < 0 or k >= record.sent:
        record.nodes[frame.node].problems.append(
            f"{what} for seq {frame.seq}, which was never sent"
        )
    elif k in table:
        record.nodes[frame.node].problems.append(
            f"a second {what} for setpoint {k} (seq {frame.seq})"
        )
    else:
        table[k] = frame


def collect_frames(
    record: RunRecord, link: Link, seconds: float, until: Callable[[], bool] | None = None
) -> None:
    """Files what arrives for that long, or until `until()` holds (scenarios that send their
    own frames: the fault bench, the HIL sessions)."""
    deadline = link.now() + seconds
    while until is None or not until():
        got = link.receive(deadline)
        if got is None:
            return
        store_frame(record, link, got)


def await_heartbeats(
    record: RunRecord,
    link: Link,
    timeout_s: float,
    accept: Callable[[Heartbeat], bool],
    what: str,
) -> dict[int, Heartbeat]:
    """Waits for one heartbeat per node that `accept` takes; RunError naming the missing."""
    got: dict[int, Heartbeat] = {}
    deadline = link.now() + timeout_s
    while len(got) < len(record.nodes):
        frame = link.receive(deadline)
        if frame is None:
            missing = sorted(set(record.nodes) - set(got))
            raise RunError(f"no {what} from drive(s) {missing} within {timeout_s:.0f} s")
        store_frame(record, link, frame)
        if isinstance(frame, Heartbeat) and frame.node not in got and accept(frame):
            got[frame.node] = frame
    return got


def command_all(  # noqa: PLR0913
    record: RunRecord,
    link: Link,
    command: Command,
    timeout_s: float = COMMAND_TIMEOUT_S,
    decomp_stream: bool = False,
    *,
    profile: Profile = Profile.VERIFICATION,
) -> dict[int, Heartbeat]:
    tokens = {
        node: link.send_command(node, command, decomp_stream=decomp_stream, profile=profile)
        for node in record.nodes
    }
    return await_acks(record, link, command, tokens, timeout_s)


def await_acks(
    record: RunRecord, link: Link, command: Command, tokens: dict[int, int], timeout_s: float
) -> dict[int, Heartbeat]:
    """Each node's heartbeat acknowledging `command` with the token it was sent."""

    def acks(hb: Heartbeat) -> bool:
        return hb.last_command == int(command) and hb.token == tokens[hb.node]

    return await_heartbeats(record, link, timeout_s, acks, f"acknowledgement of {command.name}")


def open_session(
    record: RunRecord, link: Link, drives: DriveProcesses | None, variant: Variant
) -> None:
    """Boot (or attach), check the variant, set the decomposition stream if the plan asks for
    it, bring every drive to ENABLED, then send the plan's Wrench (before setpoint 0)."""
    if drives is not None:
        drives.start()
        boots = await_heartbeats(record, link, BOOT_TIMEOUT_S, lambda hb: True, "boot heartbeat")
        for node, hb in boots.items():
            record.nodes[node].boot = hb
    pings = command_all(record, link, Command.PING)
    for node, hb in pings.items():
        if hb.variant != variant:
            raise RunError(
                f"drive {node} runs the {hb.variant.name} core, this run asked for {variant.name}"
            )
    # Attached drives may be anywhere: bring them to IDLE first.
    if any(hb.state == DriveState.FAULT for hb in pings.values()):
        # Group stop: a drive in PEER refuses CLEAR_FAULT while the drive where the stop began
        # is in its own fault still; each round clears at least that one.
        for _ in record.nodes:
            cleared = command_all(record, link, Command.CLEAR_FAULT)
            if all(hb.state != DriveState.FAULT for hb in cleared.values()):
                break
    if any(hb.state == DriveState.ENABLED for hb in pings.values()):
        command_all(record, link, Command.DISABLE)
    if (
        record.plan.config.decomp
        or record.plan.config.profile != Profile.VERIFICATION
        or record.realtime is not None
    ):
        set_mode(record, link)
    enable(record, link, attached=drives is None)


def enable(record: RunRecord, link: Link, attached: bool) -> None:
    """ENABLE every drive, SET_FF (closed loop), then the plan's Wrench (before setpoint 0)."""
    if record.realtime is not None:
        # Real time: setpoint 0 goes out right behind ENABLE (each drive takes its frames in
        # order), so the wait for a slow drive's acknowledgement never runs a faster one's
        # watchdog; stream_realtime checks the acknowledgements as they come.
        if record.plan.config.closed_loop is not None:
            set_ff(record, link, record.plan.config.closed_loop.ff)
        # The player sends them (stream_realtime): ENABLE, the Wrench, setpoint 0 back to back.
        record.enable_attached = attached
        return
    acks = command_all(record, link, Command.ENABLE)
    for node, hb in acks.items():
        if hb.last_result != CommandResult.OK or hb.state != DriveState.ENABLED:
            raise RunError(
                f"drive {node} did not enable: {hb.last_result.name}, state {hb.state.name}"
            )
        record.nodes[node].baseline = hb
    if record.plan.config.closed_loop is not None:
        set_ff(record, link, record.plan.config.closed_loop.ff)
    send_wrench(record, link, attached)


def set_ff(record: RunRecord, link: Link, ff: FfMode) -> None:
    """SET_FF on every drive: "on" both the torque and the friction feedforward, "off" neither
    (the velocity feedforward stays). Acknowledged OK, else RunError."""
    on = ff == "on"
    tokens = {node: link.send_set_ff(node, on, on) for node in record.nodes}
    acks = await_acks(record, link, Command.SET_FF, tokens, COMMAND_TIMEOUT_S)
    for node, hb in acks.items():
        if hb.last_result != CommandResult.OK:
            raise RunError(
                f"drive {node} refused SET_FF {ff}: {hb.last_result.name}, state {hb.state.name}"
            )


def set_mode(record: RunRecord, link: Link) -> None:
    """SET_MODE (IDLE only): decomp_stream and the answer profile as the plan asks, in real
    time the watchdog and the lead (record.realtime); it sets the output mode too, to
    FEEDFORWARD (the drives' default, in which the statuses' tau_cmd is checked)."""
    cfg = record.plan.config
    rt = record.realtime
    tokens = {}
    for node in record.nodes:
        token = link.next_token()
        timing = (rt.watchdog_ms, rt.lead_ms) if rt is not None else (0, 0)
        link.send(
            link.protocol.set_mode_frame(node, token, cfg.decomp, timing, profile=cfg.profile)
        )
        tokens[node] = token
    modes = await_acks(record, link, Command.SET_MODE, tokens, COMMAND_TIMEOUT_S)
    for node, hb in modes.items():
        if (
            hb.last_result != CommandResult.OK
            or hb.decomp_stream != cfg.decomp
            or hb.profile != cfg.profile
        ):
            what = f"SET_MODE (decomp_stream {int(cfg.decomp)}, profile {cfg.profile.name}"
            if rt is not None:
                what += f", watchdog {rt.watchdog_ms} ms, lead {rt.lead_ms} ms"
            raise RunError(
                f"drive {node} refused {what}): {hb.last_result.name}, state {hb.state.name}"
            )


def send_wrench(record: RunRecord, link: Link, attached: bool) -> None:
    """The plan's Wrench, after ENABLE and before setpoint 0. Not acknowledged: a refused one
    shows as cnt_bad_range at the closing PING (the counters' baseline is the ENABLE
    acknowledgement, before it)."""
    frame = wrench_frame(record, link, attached)
    if frame is not None:
        link.send(frame)


def wrench_frame(record: RunRecord, link: Link, attached: bool) -> can.Message | None:
    """The Wrench frame send_wrench sends, if any."""
    if record.plan.wrench_frame is not None:
        return record.plan.wrench_frame
    if attached:
        # Attached drives keep the last wrench they were sent (any state): all zeros clears it,
        # so that they compute what the reference does, with none.
        zero = (0.0, 0.0, 0.0)
        return link.protocol.wrench_frame(zero, zero, zero)
    return None


def close_session(record: RunRecord, link: Link) -> None:
    """Reads every drive's counters (PING), then leaves it IDLE (DISABLE if still enabled)."""
    link.epoch = record.plan.count
    try:
        finals = command_all(record, link, Command.PING)
    except RunError as exc:
        for node in record.nodes.values():
            if node.final is None:
                node.problems.append(f"closing PING: {exc}")
        return
    for number, hb in finals.items():
        record.nodes[number].final = hb
    if any(hb.state == DriveState.ENABLED for hb in finals.values()):
        try:
            command_all(record, link, Command.DISABLE)
        except RunError as exc:
            for node in record.nodes.values():
                node.problems.append(f"closing DISABLE: {exc}")


class Progress:
    """A progress line every PROGRESS_PERIOD_S, at INFO on this module's logger."""

    def __init__(self, total: int, label: str) -> None:
        self.total = total
        self.label = label
        self.start = time.monotonic()
        self.last = self.start

    def update(self, done: int, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < PROGRESS_PERIOD_S:
            return
        self.last = now
        rate = done / max(now - self.start, 1e-9)
        log.info(
            "%s: %d/%d setpoints (%.0f%%), %.0f/s",
            self.label,
            done,
            self.total,
            100.0 * done / self.total,
            rate,
        )


def _fault_seen(record: RunRecord, k: int) -> bool:
    return any(
        n.faults
        or (k in n.status and n.status[k].state == DriveState.FAULT)
        or (k in n.compact and n.compact[k].state == DriveState.FAULT)
        for n in record.nodes.values()
    )


def answered(node: NodeRecord, k: int) -> bool:
    """Setpoint k has this drive's answer: its Status or, in the compact profile, Compact."""
    return k in node.status or k in node.compact


def request_full_status(record: RunRecord, link: Link, k: int) -> None:
    """Compact profile: REQUEST_STATUS to every drive before every full_status_every-th
    setpoint, acknowledged OK, so that its answer is the full Status."""
    cfg = record.plan.config
    if cfg.profile != Profile.COMPACT or cfg.full_status_every <= 0:
        return
    if k % cfg.full_status_every != 0:
        return
    for node, hb in command_all(record, link, Command.REQUEST_STATUS).items():
        if hb.last_result != CommandResult.OK:
            record.nodes[node].problems.append(
                f"REQUEST_STATUS before setpoint {k}: {hb.last_result.name}"
            )


def stream_lockstep(record: RunRecord, link: Link, progress: Progress | None) -> None:
    plan = record.plan
    cfg = plan.config
    for k, frame in enumerate(plan.frames):
        link.epoch = k
        request_full_status(record, link, k)
        link.send(frame)
        sent_at = link.now()
        record.sent = k + 1
        deadline = sent_at + cfg.step_timeout_s
        while not all(answered(n, k) for n in record.nodes.values()):
            got = link.receive(deadline)
            if got is None:
                record.timeout_at = k
                return
            store_frame(record, link, got)
        record.step_rtt_s.append(link.now() - sent_at)
        if _fault_seen(record, k):
            # The drives answered with the fault; their Fault frames come before the status.
            record.stopped_by_fault_at = k
            return
        if progress is not None:
            progress.update(k + 1)


def stream_hold(record: RunRecord, link: Link, hold_s: float) -> None:
    """Closed loop, after a fault: the setpoints of the next hold_s seconds, each followed by a
    PING of every drive (a barrier: a drive handles its frames in order, so its answer comes
    after it ran that setpoint's control cycles, whose torques the lockstep plant integrated),
    so that the drives' hold runs on the plant for that long."""
    plan = record.plan
    start = record.sent
    if start >= plan.count:
        return
    until_us = plan.time_us[start - 1] + round(hold_s * 1e6)
    for k in range(start, plan.count):
        if plan.time_us[k] > until_us:
            break
        link.epoch = k
        link.send(plan.frames[k])
        record.sent = k + 1
        record.hold_sent += 1
        command_all(record, link, Command.PING)


def _enable_acks(record: RunRecord) -> None:
    """Real time: each drive's acknowledgement of the ENABLE sent just before setpoint 0 (the
    counters' baseline), among the heartbeats the stream collected; a problem where there is
    none or it refused."""
    for node, token in record.enable_tokens.items():
        rec = record.nodes[node]
        if rec.baseline is not None:
            continue
        acks = [
            hb
            for hb in rec.heartbeats
            if hb.last_command == int(Command.ENABLE) and hb.token == token
        ]
        if not acks:
            rec.problems.append("no acknowledgement of ENABLE")
        elif acks[0].last_result != CommandResult.OK or acks[0].state != DriveState.ENABLED:
            rec.problems.append(
                f"did not enable: {acks[0].last_result.name}, state {acks[0].state.name}"
            )
        else:
            rec.baseline = acks[0]


# The real-time player and recorder (can-utils): a generated candump log replayed by its time
# stamps, the bus recorded with the kernel's receive times. python-can's send and receive loop
# carried about 3,700 frames/s in the guest, less than a 1 kHz stream's four frames a
# millisecond, and lost the schedule by seconds (docs/protocol.md, "Streaming").
PLAYER: Final = "canplayer"
RECORDER: Final = "candump"
RECORDER_RCVBUF: Final = 8 * 1024 * 1024  # bytes: a stall of the recorder loses nothing
# candump -l opens its log file once its socket is bound: the file is the sign that it records
# (waited for up to RECORDER_START_S: a guest busy with real-time drives starts it slowly), and
# a file that grows no more for RECORDER_READY_S has what the recorder took (_settle).
RECORDER_READY_S: Final = 0.5
RECORDER_START_S: Final = 20.0
# The recorder's nice value: it has no deadline (its 8 MiB buffer holds seconds of the bus, and
# the record is taken once its file stops growing), while the player and the drives have the
# lead's; in a guest they all share one CPU, and candump wakes for every frame (four a ms).
RECORDER_NICE: Final = 10
# A filter that takes no frame: the bridge's own socket does not read during the player's run.
_NOTHING: Final[list[CanFilter]] = [{"can_id": 0x7FF, "can_mask": 0x1FFFFFFF, "extended": True}]


def _disable_after_us(rt: RealtimeTiming | None) -> int:
    """How long past the last setpoint's time the player's DISABLE goes out: after the drives'
    clocks pass it (the lead) and its status is out (a period and two cycles), well within
    the watchdog that trips past it (half of it at most)."""
    if rt is None:
        return 0
    margin = min(round(rt.period_us) + 2 * rt.cycle_us, rt.watchdog_ms * 500)
    return rt.lead_us + margin


def player_log(record: RunRecord, link: Link) -> list[LoggedFrame]:
    """The frames the player sends, each at its time (s) from the first: ENABLE to every drive,
    the Wrench and setpoint 0 back to back at 0 (so that no wait between them runs a drive's
    watchdog), setpoint k at t_k - t_0, DISABLE once the stream has ended (_disable_after_us)."""
    plan = record.plan
    t0 = plan.time_us[0]
    out: list[LoggedFrame] = []
    for node in record.nodes:
        msg, token = link.command_frame(node, Command.ENABLE)
        record.enable_tokens[node] = token
        out.append(LoggedFrame(0.0, msg, sent=True))
    wrench = wrench_frame(record, link, record.enable_attached)
    if wrench is not None:
        out.append(LoggedFrame(0.0, wrench, sent=True))
    cfg = plan.config
    every = cfg.full_status_every if cfg.profile == Profile.COMPACT else 0
    for k, frame in enumerate(plan.frames):
        at = (plan.time_us[k] - t0) / 1e6
        if every > 0 and k % every == 0:
            # Compact: the next answer of each drive after this is the full Status. Its
            # clock is the lead behind, so that is an earlier setpoint's (the checker counts
            # one full status per request, each at its setpoint's time).
            link.epoch = k
            for node in record.nodes:
                msg, _ = link.command_frame(node, Command.REQUEST_STATUS)
                out.append(LoggedFrame(at, msg, sent=True))
            record.full_requests += 1
        out.append(LoggedFrame(at, frame, sent=True))
    end = (plan.time_us[-1] - t0 + _disable_after_us(record.realtime)) / 1e6
    link.epoch = plan.count
    for node in record.nodes:
        msg, _ = link.command_frame(node, Command.DISABLE)
        out.append(LoggedFrame(end, msg, sent=True))
    link.epoch = -1
    return out


def _read_record(path: Path) -> tuple[list[tuple[float, can.Message]], int]:
    """candump -l's lines (kernel time stamps, s) and the frames it reported dropped."""
    frames: list[tuple[float, can.Message]] = []
    drops = 0
    with path.open(encoding="ascii", errors="replace") as f:
        for line in f:
            if line.startswith("("):
                msg = parse_candump_line(line)
                if msg is not None:
                    frames.append((msg.timestamp, msg))
            elif "DROPCOUNT" in line:
                drops += 1
    return frames, drops


def stream_realtime(
    record: RunRecord,
    link: Link,
    progress: Progress | None,
    playing: Callable[[], None] | None = None,
) -> None:
    """The stream by canplayer from player_log, recorded by candump; then the record is taken
    as the exchange: statuses, faults, acknowledgements, and the timing figures. playing: called
    once the player has started (a test's hook: a drive killed mid-stream)."""
    plan = record.plan
    cfg = plan.config
    channel = cfg.channel
    with tempfile.TemporaryDirectory(prefix="pm3r-rt-") as work:
        play = Path(work) / "play.log"
        rec_dir = Path(work) / "record"
        rec_dir.mkdir()
        write_candump(play, channel, player_log(record, link))
        link.bus.set_filters(_NOTHING)
        base = link.now()  # the record's first frame, on the capture's clock (about)
        # -l: candump writes its log file (candump-DATE.log in its folder) through stdio's
        # buffer, one write per some 25 frames, where -L to stdout flushes every frame: a
        # system call each, tens of us in a User-mode Linux guest at four frames a ms.
        recorder = subprocess.Popen(
            [RECORDER, "-l", "-d", "-r", str(RECORDER_RCVBUF), channel],
            cwd=rec_dir,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rec = rec_dir / "none"
        try:
            os.setpriority(os.PRIO_PROCESS, recorder.pid, RECORDER_NICE)
            rec = _recorder_log(rec_dir, recorder)
            span = (plan.time_us[-1] - plan.time_us[0]) / 1e6
            player = subprocess.Popen([PLAYER, "-I", str(play)])
            guest_priority(record.realtime, player.pid, PLAYER_FIFO)
            if playing is not None:
                playing()
            status = player.wait(timeout=span + _disable_after_us(record.realtime) / 1e6 + 60.0)
            if status != 0:
                raise RunError(f"the real-time player ({PLAYER}) failed: exit status {status}")
            _settle(rec)
        except (OSError, subprocess.SubprocessError) as exc:
            raise RunError(
                f"the real-time player or recorder failed ({PLAYER}, {RECORDER}: can-utils, "
                f"tools/ensure-deps.sh hil): {exc}"
            ) from exc
        finally:
            recorder.send_signal(signal.SIGINT)
            try:
                recorder.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                recorder.kill()
                recorder.wait()
            link.bus.set_filters(None)
            _drain(link)
        frames, record.record_drops = _read_record(rec)
    take_record(record, link, frames, base)
    if progress is not None:
        progress.update(record.sent, force=True)


def _recorder_log(folder: Path, recorder: subprocess.Popen[bytes]) -> Path:
    """The log file candump -l opened in folder (its socket bound by then), waited for up to
    RECORDER_START_S; RunError if it exited or wrote none."""
    deadline = time.monotonic() + RECORDER_START_S
    while True:
        logs = sorted(folder.glob("candump-*.log"))
        if len(logs) == 1:
            return logs[0]
        if len(logs) > 1 or recorder.poll() is not None or time.monotonic() > deadline:
            raise RunError(
                f"the recorder ({RECORDER} -l) wrote {len(logs)} log files within "
                f"{RECORDER_START_S:g} s (exit status {recorder.poll()})"
            )
        time.sleep(0.02)


def _settle(path: Path, limit_s: float = 20.0) -> None:
    """Waits until the recorder has written what it has (its file no longer grows for
    RECORDER_READY_S): a recorder that was not scheduled for a while is behind the bus, and
    stopping it then would cut the record short."""
    deadline = time.monotonic() + limit_s
    size = -1
    while time.monotonic() < deadline:
        now = path.stat().st_size
        if now == size:
            return
        size = now
        time.sleep(RECORDER_READY_S)


def _drain(link: Link) -> None:
    """Frames the bridge's socket queued before its filter took hold: the record has them."""
    while link.bus.recv(timeout=0.0) is not None:
        pass


def take_record(
    record: RunRecord, link: Link, frames: Sequence[tuple[float, can.Message]], base: float = 0.0
) -> None:
    """The record in bus order: the k-th setpoint sets the epoch (as when the host sent it),
    drive frames are stored; departure and status lateness from the kernel's time stamps."""
    plan = record.plan
    t0 = plan.time_us[0]
    setpoint_ids = {plan.frames[0].arbitration_id} if plan.frames else set()
    start: float | None = None
    start0 = 0.0  # setpoint 0's departure
    lead_s = record.realtime.lead_us / 1e6 if record.realtime is not None else 0.0
    for node in record.nodes:
        record.status_late_s[node] = []
    for stamp, msg in frames:
        if start is None:
            start = stamp
        rel = base + stamp - start
        if (
            not msg.is_extended_id
            and msg.arbitration_id in setpoint_ids
            and record.sent < plan.count
        ):
            k = record.sent
            if bytes(msg.data) != bytes(plan.frames[k].data):
                # The player sends the plan's frames in order: another one here means the
                # record lost some (the recorder started late, or dropped them).
                raise RunError(
                    f"the real-time record's setpoint {k} is not the plan's: the recorder "
                    f"({RECORDER}) missed frames of the stream"
                )
            link.epoch = k
            record.sent = k + 1
            if k == 0:
                start0 = stamp
            record.departure_late_s.append(stamp - start0 - (plan.time_us[k] - t0) / 1e6)
        got = link.recorded(msg, rel)
        if got is None:
            continue
        store_frame(record, link, got)
        if isinstance(got, Status) and record.sent > 0:
            k = link.epoch_of_seq(got.seq)
            if 0 <= k < plan.count:
                due = start0 + (plan.time_us[k] - t0) / 1e6 + lead_s
                record.status_late_s[got.node].append(stamp - due)
        if (
            record.stopped_by_fault_at is None
            and record.sent > 0
            and _fault_seen(record, record.sent - 1)
        ):
            record.stopped_by_fault_at = record.sent - 1
    link.epoch = plan.count
    _enable_acks(record)
    last = plan.count - 1
    if not all(last in n.status for n in record.nodes.values()):
        record.timeout_at = min(
            (k for n in record.nodes.values() for k in range(plan.count) if k not in n.status),
            default=last,
        )


# The exchange's parts, each of its own kind (a bundle of them would only rename them).
def execute(  # noqa: PLR0913
    plan: Plan,
    protocol: Protocol,
    bus: can.BusABC,
    drives: DriveProcesses | None,
    *,
    progress: bool = True,
    plant: PlantProcess | None = None,
    playing: Callable[[], None] | None = None,
) -> RunRecord:
    """The whole exchange on an open bus; drives=None attaches to drives already running.
    plant: closed loop, started here before the drives (the caller stops it). playing: real
    time, called once the stream has started (stream_realtime)."""
    cfg = plan.config
    record = new_record(plan, drives)
    link = Link(bus, protocol, record.nodes)
    started = time.monotonic()
    if plant is not None:
        record.plant = plant.record
    try:
        if plant is not None:
            plant.start(await_up=drives is None)
            if plant.proc is not None:
                guest_priority(record.realtime, plant.proc.pid, DRIVE_FIFO)
        open_session(record, link, drives, cfg.variant)
        record.setup_s = time.monotonic() - started
        meter = Progress(plan.count, cfg.trajectory) if progress else None
        t_stream = time.monotonic()
        if cfg.timing == "lockstep":
            stream_lockstep(record, link, meter)
        else:
            stream_realtime(record, link, meter, playing)
        cl = cfg.closed_loop
        if cl is not None and cl.hold_s > 0.0 and record.stopped_by_fault_at is not None:
            stream_hold(record, link, cl.hold_s)
        record.wall_s = time.monotonic() - t_stream
        if meter is not None and record.wall_s >= PROGRESS_PERIOD_S:
            meter.update(record.sent, force=True)
        close_session(record, link)
    finally:
        if drives is not None:
            record.exited_early = drives.exited()
        if plant is not None and plant.exited():
            plant.record.exited_early = True
        record.capture = link.capture
        record.bad_frames = link.bad_frames
        if cfg.timing == "lockstep":
            record.canonical = link.canonical(plan.time_us, cfg.rate_hz)
    return record


def new_record(plan: Plan, drives: DriveProcesses | None) -> RunRecord:
    """The run's record before anything is sent: the profile's timing checked, and in real time
    the timing worked out where the exchange runs (and handed to the drives it starts)."""
    cfg = plan.config
    if cfg.profile != Profile.VERIFICATION and cfg.closed_loop is not None:
        raise RunError(
            "the compact profile is checked in open loop only: a closed-loop status holds the "
            "values at the middle of a control cycle, between the coarse compact setpoints, "
            "where the check would need the drive's extrapolation of them"
        )
    record = RunRecord(plan=plan, in_vm=in_vm(), nodes={n: NodeRecord(n) for n in cfg.nodes})
    if cfg.timing == "realtime":
        record.realtime = realtime_of(cfg, record.in_vm or in_uml_guest())
        if drives is not None:
            drives.realtime = record.realtime
    return record


def realtime_of(cfg: RunConfig, vm: bool) -> RealtimeTiming:
    """The real-time timing of a run (pm3r_hil.run.realtime) where the exchange runs (vm: in a
    guest, the VM of pm3r_hil.testbed.guest or any User-mode Linux kernel); a closed loop keeps its
    own control cycle. RunError with the reason if none works."""
    try:
        if cfg.closed_loop is not None:
            jitter = cfg.jitter_ms if cfg.jitter_ms is not None else default_jitter_ms(vm)
            rt = realtime_timing(cfg.rate_hz, cfg.closed_loop.cycle_us, jitter)
            return replace(rt, cycle_reason="the closed loop's --cycle-rate", guest=vm)
        return default_timing(cfg.rate_hz, vm, cfg.jitter_ms)
    except TimingError as exc:
        where = "in the guest" if vm else "on a native bus"
        raise RunError(f"--realtime {where}: {exc}") from exc
