"""A fault injector between the bridge and the drives: two CAN interfaces and a relay.

The bridge talks on one interface (the host side, vcan0), the drives on another (the drive
side, vcan2); `Relay` copies every frame from one to the other through an `Injector`, which
drops, duplicates, swaps, delays or alters the frames a `FaultPlan` names. Why a relay and not
the kernel's CAN gateway (`cangw`, can-gw.ko, which the VM's Debian kernel does ship): cangw
forwards and rewrites every frame of a filter alike (AND/OR/XOR/SET of bytes, a CRC8), but it
cannot drop one frame in ten, hold a frame back behind its neighbour, delay with jitter or pick
a frame by its sequence number, which is what the scenarios need.

The injector is pure (no sockets, no clock of its own: the relay hands it the time), so the
unit tests drive it directly; the relay works on any two python-can buses (socketcan in the
VM, python-can's virtual interface in the unit tests).

Frames are picked by what they carry, not by their place in the stream: a Setpoint (0x080) and
a Status_N (0x101..0x103) by their seq (bits 0..15 of both; the unit tests hold these offsets
against the DBC). So a plan says
"drop setpoint 12", and the record says which frames were dropped, duplicated or altered, for
the accounting that every setpoint sent is answered, refused and counted, or reported lost.
"""

from __future__ import annotations

import contextlib
import enum
import random
import select
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import Final

import can

SETPOINT_ID: Final = 0x080
STATUS_IDS: Final = frozenset({0x101, 0x102, 0x103})
# Bit offsets (little-endian signals, DBC start bits) of the fields the plan picks frames by.
SETPOINT_SEQ_BIT: Final = 0
STATUS_SEQ_BIT: Final = 0
SETPOINT_PHI_X_BIT: Final = 48  # phi_x: s32 at bits 48..79, 2^-31 rad
# An ID below every pm3r frame (Fault_1 is 0x011): a babbler there wins every arbitration.
BABBLE_ID: Final = 0x001
UNKNOWN_DRIVE_ID: Final = 0x104  # Status_4: no such node, so not in the DBC


class Direction(enum.Enum):
    DOWN = "host->drives"
    UP = "drives->host"


def field_u16(data: bytes | bytearray, bit: int) -> int:
    """A little-endian u16 at a byte-aligned bit offset."""
    i = bit // 8
    return int(data[i]) | (int(data[i + 1]) << 8)


def setpoint_seq(msg: can.Message) -> int | None:
    if msg.arbitration_id != SETPOINT_ID or msg.is_extended_id or len(msg.data) < 2:
        return None
    return field_u16(msg.data, SETPOINT_SEQ_BIT)


def status_seq(msg: can.Message) -> int | None:
    if msg.arbitration_id not in STATUS_IDS or msg.is_extended_id or len(msg.data) < 2:
        return None
    return field_u16(msg.data, STATUS_SEQ_BIT)


def flip_bits(data: bytes | bytearray, bits: Iterable[int]) -> bytearray:
    """A copy of data with the given bits (bit i: byte i // 8, bit i % 8) inverted."""
    out = bytearray(data)
    for b in bits:
        if not 0 <= b < 8 * len(out):
            raise ValueError(f"bit {b} is outside a {len(out)}-byte payload")
        out[b // 8] ^= 1 << (b % 8)
    return out


def copy_frame(msg: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    return can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        data=bytes(msg.data if data is None else data),
    )


@dataclass(frozen=True)
class FaultPlan:
    """What the injector does; every set names setpoint (DOWN) or status (UP) seq numbers.

    delay_s and jitter_s apply to every frame in the direction(s) `delay_dirs`: each frame is
    held delay_s plus a uniform draw in [0, jitter_s] (seeded), but never released before the
    frame ahead of it in the same direction, as a gateway's queue keeps order.
    """

    drop: frozenset[int] = frozenset()  # setpoints not forwarded
    duplicate: frozenset[int] = frozenset()  # setpoints forwarded twice
    swap: frozenset[int] = frozenset()  # setpoint s held back and sent after s + 1
    flip: Mapping[int, tuple[int, ...]] = field(default_factory=dict)  # seq: frame bits
    delay_s: float = 0.0
    jitter_s: float = 0.0
    delay_dirs: frozenset[Direction] = frozenset({Direction.DOWN, Direction.UP})
    seed: int = 1
    up_drop: frozenset[int] = frozenset()  # statuses (of every node) not forwarded
    up_duplicate: frozenset[int] = frozenset()  # statuses forwarded twice
    up_truncate: frozenset[int] = frozenset()  # after the status, a copy cut to 8 bytes
    up_unknown: frozenset[int] = frozenset()  # after the status, a copy at an unknown ID
    up_swap: frozenset[int] = frozenset()  # node 1's status s held back behind node 2's

    @classmethod
    def once(cls, **seqs: int) -> FaultPlan:
        """A plan of set faults, each at one seq: FaultPlan.once(drop=10, up_swap=20)."""
        sets = {f.name for f in fields(cls) if f.type == "frozenset[int]"}
        if not set(seqs) <= sets:
            raise TypeError(f"not a set of seqs: {sorted(set(seqs) - sets)}")
        return cls(**{kind: frozenset({seq}) for kind, seq in seqs.items()})  # type: ignore[arg-type]


@dataclass(frozen=True)
class Event:
    """One thing the injector did: kind, direction, the seq of the frame and its ID."""

    kind: str  # dropped, duplicated, swapped, flipped, truncated, unknown_id, delayed
    direction: Direction
    seq: int
    arbitration_id: int


@dataclass(order=True)
class _Pending:
    release_at: float
    order: int
    direction: Direction = field(compare=False)
    msg: can.Message = field(compare=False)


class Injector:
    """The plan applied to a stream of frames: `accept` takes a frame that arrived on one side
    (at `now`, s) and queues what is to go out on the other; `due(now)` hands out what is due.
    """

    def __init__(self, plan: FaultPlan) -> None:
        self.plan = plan
        self.events: list[Event] = []
        self._rng = random.Random(plan.seed)
        self._queue: list[_Pending] = []
        self._order = 0
        self._last_release = dict.fromkeys(Direction, 0.0)
        self._held: dict[Direction, can.Message | None] = dict.fromkeys(Direction)
        self.forwarded = dict.fromkeys(Direction, 0)

    def _log(self, kind: str, direction: Direction, seq: int, msg: can.Message) -> None:
        self.events.append(Event(kind, direction, seq, msg.arbitration_id))

    def _release_time(self, direction: Direction, now: float) -> float:
        p = self.plan
        if direction not in p.delay_dirs or (p.delay_s <= 0.0 and p.jitter_s <= 0.0):
            return now
        at = now + p.delay_s + self._rng.uniform(0.0, p.jitter_s)
        return max(at, self._last_release[direction])

    def _queue_out(self, direction: Direction, msg: can.Message, now: float) -> None:
        at = self._release_time(direction, now)
        self._last_release[direction] = at
        self._queue.append(_Pending(at, self._order, direction, msg))
        self._order += 1

    def accept(self, direction: Direction, msg: can.Message, now: float) -> None:
        down = direction is Direction.DOWN
        seq = setpoint_seq(msg) if down else status_seq(msg)
        if seq is None:  # not a frame of the stream: passed on as it is
            self._queue_out(direction, msg, now)
        elif seq in (self.plan.drop if down else self.plan.up_drop):
            self._log("dropped", direction, seq, msg)
        elif down:
            self._down(seq, msg, now)
        else:
            self._up(seq, msg, now)

    def _down(self, seq: int, msg: can.Message, now: float) -> None:
        p = self.plan
        if seq in p.flip:
            msg = copy_frame(msg, flip_bits(msg.data, p.flip[seq]))
            self._log("flipped", Direction.DOWN, seq, msg)
        twice = seq in p.duplicate
        if not self._forward(Direction.DOWN, seq, msg, now, swap=seq in p.swap, twice=twice):
            return
        held = self._held[Direction.DOWN]
        if held is not None:
            self._held[Direction.DOWN] = None
            self._queue_out(Direction.DOWN, held, now)

    def _forward(  # noqa: PLR0913
        self,
        direction: Direction,
        seq: int,
        msg: can.Message,
        now: float,
        *,
        swap: bool,
        twice: bool,
    ) -> bool:
        """msg held back to go after the next frame (swap), or queued, twice if so; False if
        held back."""
        if swap:
            self._held[direction] = msg
            self._log("swapped", direction, seq, msg)
            return False
        self._queue_out(direction, msg, now)
        if twice:
            self._log("duplicated", direction, seq, msg)
            self._queue_out(direction, copy_frame(msg), now)
        return True

    def _up(self, seq: int, msg: can.Message, now: float) -> None:
        p = self.plan
        swap = seq in p.up_swap and msg.arbitration_id == min(STATUS_IDS)
        if not self._forward(Direction.UP, seq, msg, now, swap=swap, twice=seq in p.up_duplicate):
            return
        if seq in p.up_truncate:
            self._log("truncated", Direction.UP, seq, msg)
            self._queue_out(Direction.UP, copy_frame(msg, bytes(msg.data[:8])), now)
        if seq in p.up_unknown:
            self._log("unknown_id", Direction.UP, seq, msg)
            odd = copy_frame(msg)
            odd.arbitration_id = UNKNOWN_DRIVE_ID
            self._queue_out(Direction.UP, odd, now)
        held = self._held[Direction.UP]
        if held is not None and msg.arbitration_id != held.arbitration_id:
            self._held[Direction.UP] = None
            self._queue_out(Direction.UP, held, now)

    def with_plan(self, plan: FaultPlan) -> Injector:
        """An injector with another plan that takes over this one's queue, held frames,
        counts and events (no frame in flight is lost by the change)."""
        new = Injector(plan)
        new.events = self.events
        new._queue = self._queue
        new._order = self._order
        new._last_release = self._last_release
        new._held = self._held
        new.forwarded = self.forwarded
        return new

    def next_release(self) -> float | None:
        return min((q.release_at for q in self._queue), default=None)

    def due(self, now: float) -> list[tuple[Direction, can.Message]]:
        """The frames whose time has come, in release order (then arrival order)."""
        ready = sorted(q for q in self._queue if q.release_at <= now)
        if ready:
            self._queue = [q for q in self._queue if q.release_at > now]
        for q in ready:
            self.forwarded[q.direction] += 1
        return [(q.direction, q.msg) for q in ready]

    def flush_held(self) -> list[tuple[Direction, can.Message]]:
        """Frames still held for a swap that never came (the stream ended): sent now."""
        out = [(d, m) for d, m in self._held.items() if m is not None]
        self._held = dict.fromkeys(Direction)
        return out

    def count(self, kind: str, direction: Direction = Direction.DOWN) -> int:
        return sum(1 for e in self.events if e.kind == kind and e.direction is direction)

    def seqs(self, kind: str, direction: Direction = Direction.DOWN) -> set[int]:
        return {e.seq for e in self.events if e.kind == kind and e.direction is direction}


@dataclass
class RelayStats:
    """What the relay could not deliver (a side down: ENETDOWN, or a full queue)."""

    undeliverable: list[tuple[Direction, int, int | None]] = field(default_factory=list)
    receive_errors: int = 0

    def lost_setpoints(self) -> set[int]:
        return {
            s
            for d, i, s in self.undeliverable
            if d is Direction.DOWN and i == SETPOINT_ID and s is not None
        }


class Relay:
    """Copies frames between the host-side and the drive-side bus through an Injector, on a
    thread of its own, until `stop`. Send errors (a side down) are recorded, not raised: a
    gateway whose far side is down loses the frame and carries on."""

    def __init__(self, host: can.BusABC, drives: can.BusABC, plan: FaultPlan) -> None:
        self.host = host
        self.drives = drives
        self.injector = Injector(plan)
        self.stats = RelayStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="pm3r-fault-relay", daemon=True)
        self._t0 = time.monotonic()

    def set_plan(self, plan: FaultPlan) -> None:
        """A new plan from now on (the events so far are kept)."""
        with self._lock:
            self.injector = self.injector.with_plan(plan)

    def start(self) -> Relay:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def _out_bus(self, direction: Direction) -> can.BusABC:
        return self.drives if direction is Direction.DOWN else self.host

    def _send(self, direction: Direction, msg: can.Message) -> None:
        try:
            self._out_bus(direction).send(msg, timeout=0.2)
        except can.CanError:
            seq = setpoint_seq(msg) if direction is Direction.DOWN else status_seq(msg)
            self.stats.undeliverable.append((direction, msg.arbitration_id, seq))

    def _poll(self, bus: can.BusABC, direction: Direction) -> bool:
        try:
            msg = bus.recv(timeout=0.0)
        except can.CanError:
            self.stats.receive_errors += 1
            return False
        if msg is None:
            return False
        with self._lock:
            self.injector.accept(direction, msg, self.now())
        return True

    def _wait(self, timeout: float) -> None:
        fds = []
        for bus in (self.host, self.drives):
            with contextlib.suppress(NotImplementedError, AttributeError, ValueError):
                fd = bus.fileno()
                if isinstance(fd, int) and fd >= 0:
                    fds.append(fd)
        if len(fds) == 2:
            with contextlib.suppress(OSError, ValueError):
                select.select(fds, [], [], timeout)
            return
        time.sleep(min(timeout, 0.001))  # buses without a file descriptor (virtual)

    def _loop(self) -> None:
        while not self._stop.is_set():
            moved = self._poll(self.host, Direction.DOWN)
            moved = self._poll(self.drives, Direction.UP) or moved
            with self._lock:
                out = self.injector.due(self.now())
                nxt = self.injector.next_release()
            for direction, msg in out:
                self._send(direction, msg)
            if moved or out:
                continue
            wait = 0.05 if nxt is None else max(0.0, min(0.05, nxt - self.now()))
            self._wait(wait)
        with self._lock:
            rest = self.injector.due(float("inf")) + self.injector.flush_held()
        for direction, msg in rest:
            self._send(direction, msg)


def babble(bus: can.BusABC, count: int, fd: bool = True) -> int:
    """A babbling node: `count` frames at BABBLE_ID (above every pm3r frame's priority) as
    fast as the bus takes them; returns how many went out."""
    sent = 0
    for i in range(count):
        msg = can.Message(
            arbitration_id=BABBLE_ID,
            is_extended_id=False,
            is_fd=fd,
            data=bytes([i & 0xFF] * (8 if not fd else 64)),
        )
        try:
            bus.send(msg, timeout=1.0)
        except can.CanError:
            continue
        sent += 1
    return sent
