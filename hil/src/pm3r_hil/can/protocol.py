"""The CAN FD protocol between the bridge and the drives, read from firmware/protocol/pm3r.dbc.

The DBC is the single definition of every frame (the drives' C is generated from it): this module
encodes and decodes with cantools on that file, and holds no layout of its own. What it adds is
typing: one frozen dataclass per frame the drives send, IntEnums for the value tables (checked
against the DBC's at load, so a renumbered table is an error, not a misread), and builders for
the frames the host sends. A drive's frames sit at BASE + node (node 1..3), per the DBC.

Setpoints are encoded with cantools' rounding to the nearest LSB and its range check (strict):
a value outside a signal's range is a ProtocolError here, never a wrapped raw value on the bus.
`raw_setpoint` builds frames that break the rules on purpose, for the tests of the drives'
frame checks.
"""

from __future__ import annotations

import enum
import importlib.resources
import os
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TypeVar
from typing import Protocol as TypingProtocol

import can
import cantools
from cantools.database.can import Database, Message
from cantools.database.errors import UnsupportedDatabaseFormatError

from pm3r_hil.errors import Pm3rHilError

NODES: Final = (1, 2, 3)
AXES: Final = ("x", "y", "z")
Vec3 = tuple[float, float, float]


class SetpointLike(TypingProtocol):
    """An orientation and its derivatives, x, y, z each (pm3r_hil.model.reference.Setpoint is one);
    declared here so that this module needs neither numpy nor the reference."""

    @property
    def phi(self) -> Iterable[float]: ...  # rad
    @property
    def dphi(self) -> Iterable[float]: ...  # rad/s
    @property
    def ddphi(self) -> Iterable[float]: ...  # rad/s^2
    @property
    def dddphi(self) -> Iterable[float]: ...  # rad/s^3


@dataclass(frozen=True)
class Wrench:
    """A constant external wrench on the platform, as the Wrench frame carries it."""

    force: Vec3 = (0.0, 0.0, 0.0)  # N, base frame
    point: Vec3 = (0.0, 0.0, 0.0)  # m, platform frame, from O': where the force acts
    moment: Vec3 = (0.0, 0.0, 0.0)  # N*m, base frame

    @property
    def is_zero(self) -> bool:
        return not any((*self.force, *self.point, *self.moment))


class ProtocolError(Pm3rHilError, ValueError):
    """A frame that cannot be built or read; the message says which and why."""


class DriveState(enum.IntEnum):
    BOOT = 0
    IDLE = 1
    ENABLED = 2
    FAULT = 3


class FaultCode(enum.IntEnum):
    NONE = 0
    CORE = 1  # a core step refused: core_status holds the pm3r_status
    WATCHDOG = 2  # no valid setpoint for the configured time
    ENCODER = 3  # closed loop: no new encoder count in a control cycle
    FOLLOWING_ERROR = 4  # closed loop: |theta_cmd - theta_meas| above its maximum
    PEER = 5  # group stop: a peer drive faulted, fell silent or is missing (detail: its node)
    PARAMS = 6  # ENABLE while a peer holds another parameter set (detail: its node)
    POWER_STAGE = 7  # the power stage reports a fault (detail: its code); motor off


class ParamOp(enum.IntEnum):
    """ParamRequest_N op (docs/params.md: the parameter service)."""

    READ = 0
    WRITE = 1
    SET_BEGIN = 2
    SET_DATA = 3
    SET_COMMIT = 4
    SET_ABORT = 5


class ParamResult(enum.IntEnum):
    OK = 0
    REFUSED_STATE = 1  # a write or a set while not IDLE
    BAD_INDEX = 2
    INVALID = 3  # against a rule: reason and index say which
    BAD_CRC = 4
    INCOMPLETE = 5
    BAD_OP = 6
    STORE_FAILED = 7
    BUSY = 8


class ParamReason(enum.IntEnum):
    NONE = 0
    NOT_FINITE = 1
    NOT_POSITIVE = 2
    NEGATIVE = 3
    NOT_SYMMETRIC = 4
    NOT_POSITIVE_DEFINITE = 5
    TRIANGLE = 6
    NOT_UNIT = 7
    AT_CENTRE = 8
    COM_OUTSIDE = 9
    STROKE_ORDER = 10
    INDEX_MIN = 11
    CORE = 12
    SERVO = 13
    SCHEMA = 14


class Command(enum.IntEnum):
    PING = 0
    ENABLE = 1
    DISABLE = 2
    CLEAR_FAULT = 3
    SET_MODE = 4
    REQUEST_DECOMP = 5
    SET_FF = 6  # closed loop: torque and friction feedforward on/off, any state, bumpless
    REQUEST_STATUS = 7  # ENABLED: the next answer is the full Status, whatever the profile


class OutputMode(enum.IntEnum):
    POSITION = 0
    FEEDFORWARD = 1


class Profile(enum.IntEnum):
    """What the drives answer each setpoint with (SET_MODE profile)."""

    VERIFICATION = 0  # Status_N (and Servo_N in closed loop): every value, for the checks
    COMPACT = 1  # Compact_N: what a controller needs each period; the setpoint SetpointCompact


class Variant(enum.IntEnum):
    F32 = 0
    Q31 = 1


class CommandResult(enum.IntEnum):
    OK = 0
    REFUSED_STATE = 1
    INVALID = 2


# Each IntEnum against the DBC value table it mirrors: (message, signal).
_TABLES: Final[tuple[tuple[type[enum.IntEnum], str, str], ...]] = (
    (DriveState, "Status_1", "state"),
    (FaultCode, "Status_1", "fault"),
    (Command, "Command_1", "command"),
    (OutputMode, "Command_1", "output_mode"),
    (Profile, "Command_1", "profile"),
    (Profile, "Heartbeat_1", "profile"),
    (Variant, "Heartbeat_1", "variant"),
    (CommandResult, "Heartbeat_1", "last_result"),
    (ParamOp, "ParamRequest_1", "op"),
    (ParamResult, "ParamReply_1", "result"),
    (ParamReason, "ParamReply_1", "reason"),
)


def default_dbc_path() -> Path:
    """$PM3R_DBC if set, else the package's copy of firmware/protocol/pm3r.dbc."""
    env = os.environ.get("PM3R_DBC")
    if env:
        return Path(env)
    return package_data("pm3r.dbc")


def package_data(name: str) -> Path:
    """A file of pm3r_hil.data (installed with the package, or linked in the source tree)."""
    # resolve(): in the source tree, the linked file itself (host/params/default.json, ...).
    return Path(str(importlib.resources.files("pm3r_hil") / "data" / name)).resolve()


@dataclass(frozen=True)
class Status:
    """Status_N: drive N's own axis (chain N) at time_us. SI units, as the DBC."""

    node: int
    seq: int
    time_us: int
    state: DriveState
    output_mode: OutputMode
    flag_saturated: bool
    flag_seq_gap: bool
    flag_underrun: bool
    fault: FaultCode
    q: float  # m
    qd: float  # m/s
    qdd: float  # m/s^2
    tau: float  # N*m at motor N's shaft
    power: float  # W
    theta_cmd: float  # rad
    omega_cmd: float  # rad/s
    tau_cmd: float  # N*m
    compute_ns: int


@dataclass(frozen=True)
class Compact:
    """Compact_N (profile COMPACT): sent instead of Status_N, one per setpoint. tau, theta_cmd
    and omega_cmd as in Status_N at coarser LSBs (pm3r.dbc), theta_cmd wrapped; no time (the
    one of the setpoint whose seq it echoes)."""

    node: int
    seq8: int  # the low 8 bits of the setpoint's seq
    state: DriveState
    fault: FaultCode
    flag_saturated: bool
    flag_seq_gap: bool
    flag_underrun: bool
    tau: float  # N*m at motor N's shaft (the core's feedforward torque)
    theta_cmd: float  # rad, modulo 16 rad (in -8..8): unwrap against the previous answer
    omega_cmd: float  # rad/s
    following_error: float  # rad (closed loop; 0 in open loop)


@dataclass(frozen=True)
class DecodedSetpoint:
    """A setpoint as a drive holds it once a frame is decoded (pm3r.dbc): seq and time_us
    unwrapped, the values in SI, each an exact binary fraction of its raw integer."""

    seq: int
    time_us: int
    phi: Vec3  # rad
    dphi: Vec3  # rad/s
    ddphi: Vec3  # rad/s^2
    dddphi: Vec3  # rad/s^3 (SetpointCompact: derived by the drive)


@dataclass(frozen=True)
class Heartbeat:
    node: int
    state: DriveState
    output_mode: OutputMode
    decomp_stream: bool
    variant: Variant
    fault: FaultCode
    core_status: int  # pm3r_status of a refused core step, else 0
    last_command: int
    last_result: CommandResult
    token: int
    time_us: int
    counters: Mapping[str, int]  # cnt_* without the prefix: setpoints, bad_length, ...
    profile: Profile = Profile.VERIFICATION
    param_id: int = 0  # the ID (CRC-32) of the parameter set in force


@dataclass(frozen=True)
class Fault:
    node: int
    fault: FaultCode
    core_status: int
    state_before: DriveState
    seq: int
    time_us: int
    detail: int  # WATCHDOG: microseconds without a valid setpoint; CORE: 0
    param_id: int = 0  # this drive's parameter set
    peer_param_id: int = 0  # PARAMS: the set of the peer named in detail


@dataclass(frozen=True)
class ParamReply:
    """ParamReply_N: drive N's answer to a ParamRequest_N."""

    node: int
    op: ParamOp
    token: int
    result: ParamResult
    reason: ParamReason
    index: int  # the request's index or segment; INVALID: the first index of the field
    count: int  # the drive's number of indices
    value: float  # READ, WRITE: the value in force
    set_id: int  # the set in force after the request
    cnt_refused: int
    segments: int  # segments of the set being received


@dataclass(frozen=True)
class Decomp:
    node: int
    seq: int
    time_us: int
    flag_saturated: bool
    parts: Mapping[str, float]  # N*m: acc, vel, grav, ext, platform, strut, slider, screw, rotor


@dataclass(frozen=True)
class Servo:
    """Servo_N: drive N's servo loop in closed-loop mode, sent right after Status_N (same seq
    and time_us). Angles and speeds at motor N's shaft."""

    node: int
    seq: int
    time_us: int
    ff_torque: bool  # the torque feedforward is on
    ff_friction: bool  # the friction feedforward is on
    torque_limited: bool  # tau_motor was clamped to the motor's peak
    hold: bool  # the safe state: holding the measured angle
    theta_meas: float  # rad, from the encoder
    following_error: float  # rad, theta_cmd - theta_meas
    omega_meas: float  # rad/s, the loop's speed estimate
    tau_motor: float  # N*m written that cycle, after the limit
    tau_ff: float  # N*m, its feedforward part
    tau_mean: float  # N*m, mean tau_motor since the previous Servo frame


@dataclass(frozen=True)
class HostFrame:
    """A frame the host sends (Setpoint, Wrench, Command_N), decoded: for logs and tests."""

    name: str
    signals: Mapping[str, float | int]


DriveFrame = Status | Heartbeat | Fault | Decomp | Servo | Compact | ParamReply
_F = TypeVar("_F", bound=DriveFrame)


class Protocol:
    """The DBC loaded and checked against this module's value tables."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else default_dbc_path()
        try:
            db = cantools.database.load_file(str(self.path))
        except (OSError, UnsupportedDatabaseFormatError) as exc:
            raise ProtocolError(f"{self.path}: cannot load the DBC: {exc}") from exc
        if not isinstance(db, Database):
            raise ProtocolError(f"{self.path}: not a CAN database")
        self.db = db
        self._by_id: dict[int, Message] = {m.frame_id: m for m in db.messages}
        self.setpoint = self._message("Setpoint")
        self.wrench = self._message("Wrench")
        self.status = {n: self._message(f"Status_{n}") for n in NODES}
        self.heartbeat = {n: self._message(f"Heartbeat_{n}") for n in NODES}
        self.fault = {n: self._message(f"Fault_{n}") for n in NODES}
        self.decomp = {n: self._message(f"Decomp_{n}") for n in NODES}
        self.command = {n: self._message(f"Command_{n}") for n in NODES}
        self.servo = {n: self._message(f"Servo_{n}") for n in NODES}
        self.setpoint_compact = self._message("SetpointCompact")
        self.compact = {n: self._message(f"Compact_{n}") for n in NODES}
        self.param_request = {n: self._message(f"ParamRequest_{n}") for n in NODES}
        self.param_reply = {n: self._message(f"ParamReply_{n}") for n in NODES}
        self._node_of: dict[int, tuple[str, int]] = {}
        for kind, table in (
            ("status", self.status),
            ("heartbeat", self.heartbeat),
            ("fault", self.fault),
            ("decomp", self.decomp),
            ("command", self.command),
            ("servo", self.servo),
            ("compact", self.compact),
            ("param_reply", self.param_reply),
        ):
            for node, msg in table.items():
                self._node_of[msg.frame_id] = (kind, node)
        for cls, message, signal in _TABLES:
            choices = self._message(message).get_signal_by_name(signal).choices
            theirs = {int(k): str(v) for k, v in (choices or {}).items()}
            ours = {int(m.value): m.name for m in cls}
            if theirs != ours:
                raise ProtocolError(
                    f"{self.path}: {message}.{signal} has the values {theirs}, "
                    f"pm3r_hil.can.protocol.{cls.__name__} has {ours}: update one of them"
                )

    def _message(self, name: str) -> Message:
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            raise ProtocolError(f"{self.path}: no message {name}") from None

    # -- frames the host sends ----------------------------------------------------------------

    @staticmethod
    def _frame(msg: Message, data: bytes) -> can.Message:
        return can.Message(
            arbitration_id=msg.frame_id,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=data,
        )

    def setpoint_values(self, seq: int, time_us: int, sp: SetpointLike) -> dict[str, float | int]:
        values: dict[str, float | int] = {"seq": seq & 0xFFFF, "time_us": time_us & 0xFFFFFFFF}
        for field in ("phi", "dphi", "ddphi", "dddphi"):
            vec = [float(v) for v in getattr(sp, field)]
            for axis, v in zip(AXES, vec, strict=True):
                values[f"{field}_{axis}"] = v
        return values

    def setpoint_frame(self, seq: int, time_us: int, sp: SetpointLike) -> can.Message:
        """Setpoint (broadcast): seq wraps at 2^16, time_us at 2^32; values rounded to their LSB.
        ProtocolError if a value is outside its signal's range."""
        return self._encode(self.setpoint, self.setpoint_values(seq, time_us, sp))

    def setpoint_compact_frame(self, seq: int, time_us: int, sp: SetpointLike) -> can.Message:
        """SetpointCompact (broadcast): the low 8 bits of seq and 16 of time_us, phi, dphi and
        ddphi at the frame's own LSBs (pm3r.dbc), no dddphi (the drive derives it)."""
        values = self.setpoint_values(seq, time_us, sp)
        values["seq"] = seq & 0xFF
        values["time_us"] = time_us & 0xFFFF
        for axis in AXES:
            del values[f"dddphi_{axis}"]
        return self._encode(self.setpoint_compact, values)

    def compact_lsb(self) -> dict[str, float]:
        """The LSBs of Compact_N's theta_cmd (rad), omega_cmd (rad/s) and tau (N*m)."""
        msg = self.compact[1]
        return {
            k: float(msg.get_signal_by_name(k).scale) for k in ("theta_cmd", "omega_cmd", "tau")
        }

    def compact_decoder(self, dddphi_max: float, clock_us: int = 0) -> CompactDecoder:
        """What a drive makes of a stream of SetpointCompact frames (see CompactDecoder)."""
        return CompactDecoder(self.setpoint_compact, self.setpoint, dddphi_max, clock_us)

    def raw_setpoint(self, values: Mapping[str, float | int], length: int = 64) -> can.Message:
        """A Setpoint with no range check, padded or cut to `length` bytes: for tests of the
        drives' frame checks (bad length, out-of-range value)."""
        data = bytearray(self.setpoint.encode(dict(values), strict=False))
        data = data[:length] + bytes(max(0, length - len(data)))
        return self._frame(self.setpoint, bytes(data))

    def command_frame(  # noqa: PLR0913
        self,
        node: int,
        command: Command,
        token: int,
        output_mode: OutputMode = OutputMode.FEEDFORWARD,
        decomp_stream: bool = False,
        *,
        profile: Profile = Profile.VERIFICATION,
    ) -> can.Message:
        """A command; for SET_FF use set_ff_frame (this one sends both switches off), for
        SET_MODE with a watchdog or lead set_mode_frame (this one sends 0: the watchdog kept,
        no lead)."""
        values = {
            "command": int(command),
            "output_mode": int(output_mode),
            "decomp_stream": int(decomp_stream),
            "token": token & 0xFF,
            "ff_torque": 0,
            "ff_friction": 0,
            "profile": int(profile),
            "watchdog_ms": 0,
            "lead_ms": 0,
        }
        return self._encode(self.command[self._node(node)], values)

    def param_request_frame(  # noqa: PLR0913
        self,
        node: int,
        op: ParamOp,
        token: int,
        *,
        index: int = 0,
        set_id: int = 0,
        values: Iterable[float] = (),
    ) -> can.Message:
        """A ParamRequest_N: index (READ, WRITE) or segment (SET_DATA), set_id (SET_BEGIN,
        SET_COMMIT), values value_0.. (WRITE: one; SET_DATA: up to 7, the rest 0)."""
        vals = list(values)
        if len(vals) > 7:
            raise ProtocolError(f"ParamRequest: {len(vals)} values, at most 7")
        sig: dict[str, float | int] = {
            "op": int(op),
            "token": token & 0xFF,
            "index": index,
            "set_id": set_id,
        }
        for k in range(7):
            sig[f"value_{k}"] = float(vals[k]) if k < len(vals) else 0.0
        return self._encode(self.param_request[self._node(node)], sig)

    def set_mode_frame(
        self,
        node: int,
        token: int,
        decomp_stream: bool,
        timing: tuple[int, int],
        *,
        profile: Profile = Profile.VERIFICATION,
    ) -> can.Message:
        """SET_MODE (IDLE; output mode FEEDFORWARD) with the answer profile and the real-time
        timing (watchdog_ms, lead_ms): watchdog 0 keeps the drive's, lead 0 starts its clock at
        the first setpoint."""
        watchdog_ms, lead_ms = timing
        values = {
            "command": int(Command.SET_MODE),
            "output_mode": int(OutputMode.FEEDFORWARD),
            "decomp_stream": int(decomp_stream),
            "token": token & 0xFF,
            "ff_torque": 0,
            "ff_friction": 0,
            "profile": int(profile),
            "watchdog_ms": watchdog_ms,
            "lead_ms": lead_ms,
        }
        return self._encode(self.command[self._node(node)], values)

    def set_ff_frame(self, node: int, token: int, torque: bool, friction: bool) -> can.Message:
        """SET_FF (closed loop, any state): the torque and the friction feedforward on or off."""
        values = {
            "command": int(Command.SET_FF),
            "output_mode": 0,
            "decomp_stream": 0,
            "token": token & 0xFF,
            "ff_torque": int(torque),
            "ff_friction": int(friction),
            "profile": 0,
            "watchdog_ms": 0,
            "lead_ms": 0,
        }
        return self._encode(self.command[self._node(node)], values)

    def wrench_frame(
        self,
        force: tuple[float, float, float],
        point: tuple[float, float, float],
        moment: tuple[float, float, float],
    ) -> can.Message:
        values = {
            f"{name}_{a}": v
            for name, vec in (("force", force), ("point", point), ("moment", moment))
            for a, v in zip(AXES, vec, strict=True)
        }
        return self._encode(self.wrench, values)

    def _encode(self, msg: Message, values: Mapping[str, float | int]) -> can.Message:
        try:
            data = msg.encode(dict(values), strict=True)
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise ProtocolError(f"{msg.name}: {exc}") from exc
        return self._frame(msg, bytes(data))

    @staticmethod
    def _node(node: int) -> int:
        if node not in NODES:
            raise ProtocolError(f"node must be one of {NODES}, got {node}")
        return node

    # -- frames the drives send ---------------------------------------------------------------

    def name_of(self, arbitration_id: int) -> str | None:
        msg = self._by_id.get(arbitration_id)
        return msg.name if msg is not None else None

    def decode(self, frame: can.Message) -> DriveFrame | HostFrame | None:
        """A frame of the DBC, typed; None for an ID the DBC does not have. ProtocolError for a
        known ID with the wrong length, or one that is not CAN FD."""
        msg = self._by_id.get(frame.arbitration_id)
        if msg is None or frame.is_extended_id:
            return None
        if len(frame.data) != msg.length or not frame.is_fd:
            raise ProtocolError(
                f"{msg.name} (0x{msg.frame_id:03x}): {len(frame.data)} bytes"
                f"{'' if frame.is_fd else ', classic CAN'}; the DBC has {msg.length}, CAN FD"
            )
        decoded = msg.decode(bytes(frame.data), decode_choices=False, scaling=True)
        if not isinstance(decoded, dict):  # a container message; the DBC has none
            raise ProtocolError(f"{msg.name}: not a plain message")
        sig: dict[str, object] = dict(decoded)
        kind, node = self._node_of.get(msg.frame_id, ("host", 0))
        plain = _PLAIN_FRAMES.get(kind)
        if plain is not None:
            return _drive_frame(plain, node, sig)
        if kind == "heartbeat":
            counters = {k.removeprefix("cnt_"): _int(sig, k) for k in sig if k.startswith("cnt_")}
            return _drive_frame(Heartbeat, node, sig, counters=counters)
        if kind == "compact":
            return _drive_frame(Compact, node, sig, seq8=_int(sig, "seq"))
        if kind == "decomp":
            parts = {
                k.removeprefix("tau_"): float(_number(v))
                for k, v in sig.items()
                if k.startswith("tau_")
            }
            return _drive_frame(Decomp, node, sig, parts=parts)
        return HostFrame(name=msg.name, signals={k: _number(v) for k, v in sig.items()})


# Compact_N's theta_cmd (pm3r.dbc): the low COMPACT_THETA_BITS bits of the drive's angle in
# COMPACT_THETA_LSB rad, so the field holds it modulo 2^24 2^-20 = 16 rad.
COMPACT_THETA_BITS: Final = 24
COMPACT_THETA_LSB: Final = 2.0**-20


def unwrap_low(low: int, near: int, bits: int) -> int:
    """The compact profile's unwrap rule, the one for every cut field: the integer nearest `near`
    whose low `bits` bits are those of `low`, i.e. near plus the low bits' difference taken in
    -2^(bits-1)..2^(bits-1) - 1. The drive's (pm3r_drive_rx.c, knot_from_compact) for
    SetpointCompact's 16-bit time against its newest setpoint or its clock; Compact_N's 24-bit
    theta_cmd is the drive's angle cut so, unwrap_low(raw, 0, 24) (the generated pack keeps its
    low bits), which the bridge unwraps against the answer before. tests/support/compact_unwrap.txt
    holds the edge cases that the C and this rule must both give."""
    half = 1 << (bits - 1)
    return near + ((low - near + half) & ((1 << bits) - 1)) - half


def wrap_theta(theta: float) -> float:
    """Compact_N's theta_cmd for a drive's angle theta (rad): its LSB's low 24 bits, in -8..8."""
    return unwrap_low(round(theta / COMPACT_THETA_LSB), 0, COMPACT_THETA_BITS) * COMPACT_THETA_LSB


def unwrap_theta(wrapped: float, previous: float) -> float:
    """The motor angle nearest `previous` (rad) that Compact_N's theta_cmd `wrapped` stands for
    (both on theta_cmd's LSB, as the Status and the Compact frame carry them)."""
    near = round(previous / COMPACT_THETA_LSB)
    low = round(wrapped / COMPACT_THETA_LSB)
    return unwrap_low(low, near, COMPACT_THETA_BITS) * COMPACT_THETA_LSB


class CompactDecoder:
    """A drive's decoding of SetpointCompact frames (pm3r.dbc, SetpointCompact's comments), in
    the drive's integers, so that the bridge knows the setpoint each drive computed from:

    - seq: unwrapped against the newest setpoint (+ the low 8 bits' difference mod 256); the
      first of a stream takes the high bits 0;
    - time_us: the newest's plus the low 16 bits' difference taken in -32768..32767 us, a
      difference <= 0 refused (None); the first of a stream at the time nearest clock_us;
    - phi, dphi, ddphi: the raw values times their scales;
    - dddphi: the difference quotient of ddphi from the newest, in the Setpoint's LSB (2^-17
      rad/s^3) rounded to nearest (halves away from 0), clamped to the machine's limit and the
      Setpoint's range; 0 for the first of a stream.
    """

    def __init__(self, compact: Message, setpoint: Message, dddphi_max: float, clock_us: int = 0):
        self._msg = compact
        sig = {s.name: s for s in compact.signals}
        self._scale = {name: float(sig[f"{name}_x"].scale) for name in ("phi", "dphi", "ddphi")}
        jerk = setpoint.get_signal_by_name("dddphi_x")
        self._jerk_scale = float(jerk.scale)
        # ddphi raw per us in the Setpoint's dddphi LSB: scale_ddphi 1e6 / scale_dddphi, whole.
        ratio = self._scale["ddphi"] * 1e6 / self._jerk_scale
        if ratio != int(ratio):
            raise ProtocolError(f"{compact.name}: ddphi's scale / dddphi's is not a whole number")
        self._per_us = int(ratio)
        top = float(jerk.maximum if jerk.maximum is not None else 0.0)
        self._jerk_max = int(min(dddphi_max, top) / self._jerk_scale)
        self._clock_us = clock_us & 0xFFFFFFFF
        self.newest: DecodedSetpoint | None = None
        self._newest_ddphi: tuple[int, int, int] = (0, 0, 0)

    def restart(self, clock_us: int) -> None:
        """A new stream (the drive ENABLEd again), its clock at clock_us."""
        self.newest = None
        self._clock_us = clock_us & 0xFFFFFFFF

    def take(self, data: bytes) -> DecodedSetpoint | None:
        """The setpoint a frame's payload stands for, or None if a drive refuses it as not
        later than its newest (nothing changes then)."""
        raw = self._msg.decode(bytes(data), decode_choices=False, scaling=False)
        if not isinstance(raw, dict):
            raise ProtocolError(f"{self._msg.name}: not a plain message")
        r = {k: int(_number(v)) for k, v in raw.items()}
        newest = self.newest
        ref = newest.time_us if newest is not None else self._clock_us
        dt = unwrap_low(r["time_us"], ref, 16) - ref
        if newest is not None and dt <= 0:
            return None
        seq = newest.seq + ((r["seq"] - newest.seq) & 0xFF) if newest is not None else r["seq"]
        dd = (r["ddphi_x"], r["ddphi_y"], r["ddphi_z"])
        jerk = [0, 0, 0]
        if newest is not None:
            for i in range(3):
                n = (dd[i] - self._newest_ddphi[i]) * self._per_us
                q = (abs(n) + dt // 2) // dt
                jerk[i] = max(-self._jerk_max, min(self._jerk_max, q if n >= 0 else -q))

        def vec(name: str) -> Vec3:
            x, y, z = (r[f"{name}_{a}"] * self._scale[name] for a in AXES)
            return (x, y, z)

        out = DecodedSetpoint(
            seq=seq & 0xFFFF,
            time_us=(ref + dt) & 0xFFFFFFFF,
            phi=vec("phi"),
            dphi=vec("dphi"),
            ddphi=vec("ddphi"),
            dddphi=(
                jerk[0] * self._jerk_scale,
                jerk[1] * self._jerk_scale,
                jerk[2] * self._jerk_scale,
            ),
        )
        self.newest, self._newest_ddphi = out, dd
        return out


def _number(v: object) -> float | int:
    if isinstance(v, int | float):
        return v
    raise ProtocolError(f"unexpected decoded value {v!r}")


def _int(sig: Mapping[str, object], key: str) -> int:
    return int(_number(sig[key]))


# The fields of each drive frame's dataclass and their types (bool, int, float, a value table's
# enum, or given whole).
_FIELDS: Final[Mapping[type[Any], tuple[tuple[str, Any], ...]]] = {
    cls: tuple(typing.get_type_hints(cls).items())
    for cls in (Status, Heartbeat, Fault, Decomp, Servo, Compact, ParamReply)
}


def _drive_frame(cls: type[_F], node: int, sig: Mapping[str, object], **given: object) -> _F:
    """cls from node, the given fields and the frame's signals: every other field is the signal
    of its name as the field's type (a float, or the integer as an int, a bool or the value
    table's enum)."""
    values: dict[str, Any] = {"node": node, **given}
    for name, kind in _FIELDS[cls]:
        if name not in values:
            v = _number(sig[name])
            values[name] = float(v) if kind is float else kind(int(v))
    return cls(**values)


# The drive frames, by kind, whose every field but node is the signal of its name.
_PLAIN_FRAMES: Final[Mapping[str, type[DriveFrame]]] = {
    "status": Status,
    "param_reply": ParamReply,
    "fault": Fault,
    "servo": Servo,
}
