"""The drives' parameter service from the host (docs/params.md: the parameter service).

A set: every index of the table (pm3r_hil.params.table, generated from tools/machine_schema.py)
in its order, the machine's scalars the drives carry and then the servo gains; a machine file's
set has the file's machine and the gains given (the drives' defaults unless said: machine files
have no gains). Its ID is the CRC-32 (zlib.crc32) of those scalars as IEEE-754 binary64
little-endian, so it covers the gains too. ParamClient speaks ParamRequest_N / ParamReply_N over
any python-can bus: it reads and writes by index and pushes a whole set (SET_BEGIN, 16 SET_DATA,
SET_COMMIT) to each drive. Every refusal, a drive that does
not answer and drives that end up with different sets are a ParamsError whose message says
which drive and why.

    with open_bus("vcan0") as bus:
        set_id = ParamClient(bus, Protocol()).push(machine_set(Path("machine.json")))
"""

from __future__ import annotations

import json
import math
import re
import struct
import time
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Final

import can

from pm3r_hil.can.protocol import NODES, ParamOp, ParamReason, ParamReply, ParamResult, Protocol
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.params.table import ENTRIES, GAIN_DEFAULTS, MACHINE_COUNT

#: Scalars per SET_DATA frame, and the frames of a set.
SEGMENT: Final = 7
SET_COUNT: Final = len(ENTRIES)
SEGMENTS: Final = (SET_COUNT + SEGMENT - 1) // SEGMENT
#: What a drive needs to answer, as a default: its main loop answers within a cycle or two.
TIMEOUT_S: Final = 1.0

_RESULT_TEXT: Final = {
    ParamResult.REFUSED_STATE: "the drive is not IDLE (DISABLE it, or CLEAR_FAULT, first)",
    ParamResult.BAD_INDEX: "no such index or segment on this drive",
    ParamResult.INVALID: "against a rule",
    ParamResult.BAD_CRC: "what arrived is not the set sent (CRC-32)",
    ParamResult.INCOMPLETE: "the set did not arrive whole",
    ParamResult.BAD_OP: "not an operation this drive knows",
    ParamResult.STORE_FAILED: "the drive could not store the set",
    ParamResult.BUSY: "the drive is still busy with the previous request",
}


class ParamsError(Pm3rHilError, RuntimeError):
    """A set that cannot be read, sent or taken; the message names the drive and the reason."""


def _path_tokens(name: str) -> list[str | int]:
    """ "chains[1].strut.length" -> ["chains", 1, "strut", "length"]."""
    return [
        int(t[1:-1]) if t.startswith("[") else t for t in re.findall(r"\[\d+\]|[^.\[\]]+", name)
    ]


def _get(doc: Any, name: str) -> float:
    node = doc
    for t in _path_tokens(name):
        ok = isinstance(node, list) and isinstance(t, int) and 0 <= t < len(node)
        ok = ok or (isinstance(node, dict) and isinstance(t, str) and t in node)
        if not ok:
            raise KeyError(name)
        node = node[t]
    if isinstance(node, bool) or not isinstance(node, int | float):
        raise TypeError(name)
    return float(node)


def _put(doc: Any, name: str, value: float) -> None:
    *head, last = _path_tokens(name)
    node = doc
    for t in head:
        node = node[t]
    node[last] = value


def machine_set(path: Path, gains: Sequence[float] = GAIN_DEFAULTS) -> tuple[float, ...]:
    """The set of a machine file and the servo gains (SET_COUNT scalars: the file's machine,
    then gains in index order, the drives' defaults unless given). ParamsError for a file that
    cannot be read, is not JSON, or lacks a key or a number the drives carry (named), and for
    gains that are not GAIN_COUNT. The drives check the values themselves, with the parameter
    library's rules and the servo's."""
    if len(gains) != len(GAIN_DEFAULTS):
        raise ParamsError(f"{len(GAIN_DEFAULTS)} gains in a set, got {len(gains)}")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParamsError(f"{path}: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{path}: not JSON: {exc}") from exc
    values = []
    for name, _rule, _unit in ENTRIES[:MACHINE_COUNT]:
        try:
            values.append(_get(doc, name))
        except KeyError:
            raise ParamsError(f"{path}: {name}: missing") from None
        except TypeError:
            raise ParamsError(f"{path}: {name}: expected a number") from None
    return (*values, *(float(g) for g in gains))


def set_bytes(values: Sequence[float]) -> bytes:
    if len(values) != SET_COUNT:
        raise ParamsError(f"a set has {SET_COUNT} scalars, got {len(values)}")
    return struct.pack(f"<{SET_COUNT}d", *values)


def set_id(values: Sequence[float]) -> int:
    """The set's ID: CRC-32 (IEEE 802.3, zlib.crc32) of its bytes."""
    return zlib.crc32(set_bytes(values))


def write_machine(template: Path, values: Sequence[float], out: Path) -> None:
    """A machine file: template's, with the machine's scalars the drives carry replaced by the
    set's (values; its gains have no place in a machine file); written atomically (temporary
    file, rename)."""
    try:
        doc = json.loads(template.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ParamsError(f"{template}: cannot read it as a machine file: {exc}") from exc
    machine = values[:MACHINE_COUNT]
    for (name, _rule, _unit), v in zip(ENTRIES[:MACHINE_COUNT], machine, strict=True):
        try:
            _put(doc, name, v)
        except (KeyError, IndexError, TypeError):
            raise ParamsError(f"{template}: {name}: missing") from None
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    tmp.replace(out)


def differences(a: Sequence[float], b: Sequence[float]) -> list[tuple[str, float, float]]:
    """(name, a's value, b's) of every scalar whose bits differ."""
    return [
        (ENTRIES[k][0], x, y)
        for k, (x, y) in enumerate(zip(a, b, strict=True))
        if struct.pack("<d", x) != struct.pack("<d", y)
    ]


def _why(reply: ParamReply) -> str:
    text = _RESULT_TEXT.get(reply.result, reply.result.name)
    if reply.result == ParamResult.INVALID:
        name = ENTRIES[reply.index][0] if reply.index < len(ENTRIES) else f"index {reply.index}"
        reason = reply.reason.name.lower().replace("_", " ")
        if reply.reason in (ParamReason.CORE, ParamReason.SERVO):
            text = f"refused by the drive's {reply.reason.name.lower()} ({reason})"
        else:
            text = f"{name}: {reason}"
    return f"{reply.result.name}: {text}"


class ParamClient:
    """Requests to the drives' parameter service on one bus, one at a time (each waits for its
    answer)."""

    def __init__(self, bus: can.BusABC, protocol: Protocol, timeout_s: float = TIMEOUT_S) -> None:
        self.bus = bus
        self.protocol = protocol
        self.timeout_s = timeout_s
        self._token = 0

    def request(
        self,
        node: int,
        op: ParamOp,
        *,
        index: int = 0,
        set_id: int = 0,
        values: Iterable[float] = (),
    ) -> ParamReply:
        """One request and its answer (BUSY asked again, a few times). ParamsError when the
        drive does not answer within timeout_s."""
        for _ in range(20):
            self._token = (self._token + 1) & 0xFF
            frame = self.protocol.param_request_frame(
                node, op, self._token, index=index, set_id=set_id, values=values
            )
            self.bus.send(frame)
            reply = self._wait(node, op)
            if reply.result != ParamResult.BUSY:
                return reply
            time.sleep(0.01)
        return reply

    def _wait(self, node: int, op: ParamOp) -> ParamReply:
        want = self.protocol.param_reply[node].frame_id
        deadline = time.monotonic() + self.timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(timeout=left)
            if msg is None or msg.arbitration_id != want or msg.is_extended_id:
                continue
            reply = self.protocol.decode(msg)
            if isinstance(reply, ParamReply) and reply.token == self._token and reply.op == op:
                return reply
        raise ParamsError(
            f"drive {node} does not answer: no ParamReply_{node} to {op.name} within "
            f"{self.timeout_s:g} s (is it running, on this bus, with this protocol?)"
        )

    def read(self, node: int, index: int) -> ParamReply:
        reply = self.request(node, ParamOp.READ, index=index)
        if reply.result != ParamResult.OK:
            raise ParamsError(f"drive {node}: READ {index}: {_why(reply)}")
        return reply

    def set_id_of(self, node: int) -> int:
        """The ID of the set drive node holds (a READ's answer carries it)."""
        return self.read(node, 0).set_id

    def read_set(self, node: int) -> tuple[float, ...]:
        return tuple(self.read(node, k).value for k in range(SET_COUNT))

    def read_gains(self, node: int) -> dict[str, float]:
        return {ENTRIES[k][0]: self.read(node, k).value for k in range(MACHINE_COUNT, len(ENTRIES))}

    def write(self, node: int, index: int, value: float) -> ParamReply:
        reply = self.request(node, ParamOp.WRITE, index=index, values=(value,))
        if reply.result != ParamResult.OK:
            raise ParamsError(f"drive {node}: WRITE {ENTRIES[index][0]} = {value!r}: {_why(reply)}")
        return reply

    def send_set(self, node: int, values: Sequence[float], segments: int = SEGMENTS) -> int:
        """SET_BEGIN and the first `segments` SET_DATA frames (all of them by default) to one
        drive, no commit; the set's ID."""
        ident = set_id(values)
        reply = self.request(node, ParamOp.SET_BEGIN, set_id=ident)
        if reply.result != ParamResult.OK:
            raise ParamsError(f"drive {node} refused the set 0x{ident:08x}: {_why(reply)}")
        for s in range(segments):
            chunk = values[SEGMENT * s : SEGMENT * (s + 1)]
            reply = self.request(node, ParamOp.SET_DATA, index=s, values=chunk)
            if reply.result != ParamResult.OK:
                raise ParamsError(f"drive {node}: segment {s}: {_why(reply)}")
        return ident

    def commit(self, node: int, ident: int) -> None:
        reply = self.request(node, ParamOp.SET_COMMIT, set_id=ident)
        if reply.result != ParamResult.OK:
            raise ParamsError(f"drive {node} refused the set 0x{ident:08x}: {_why(reply)}")
        if reply.set_id != ident:
            raise ParamsError(
                f"drive {node} took the set but reports 0x{reply.set_id:08x}, not 0x{ident:08x}"
            )

    def push(self, values: Sequence[float], nodes: Sequence[int] = NODES) -> int:
        """The set to every drive of nodes: all of it to each, then the commits; returns its ID.
        ParamsError when a drive refuses it or does not answer, or when afterwards the drives
        report different IDs (ENABLE is then refused until they agree)."""
        if any(not math.isfinite(v) for v in values):
            raise ParamsError("the set has a value that is not finite")
        ident = set_id(values)
        for node in nodes:
            self.send_set(node, values)
        errors = []
        for node in nodes:
            try:
                self.commit(node, ident)
            except ParamsError as exc:
                errors.append(str(exc))
        ids = {node: self.set_id_of(node) for node in nodes}
        if errors or len(set(ids.values())) > 1:
            held = ", ".join(f"drive {n} 0x{i:08x}" for n, i in ids.items())
            raise ParamsError("; ".join([*errors, f"the drives now hold: {held}"]))
        return ident


def push(
    bus: can.BusABC, params: Path, nodes: Sequence[int] = NODES, timeout_s: float = TIMEOUT_S
) -> int:
    """Pushes a machine file's set to the running drives on bus; returns its ID (the one their
    Heartbeat param_id now reports). ParamsError as ParamClient.push."""
    return ParamClient(bus, Protocol(), timeout_s).push(machine_set(params), nodes)


def push_file(
    params: Path,
    channel: str = "vcan0",
    interface: str = "socketcan",
    nodes: Sequence[int] = NODES,
    timeout_s: float = TIMEOUT_S,
) -> int:
    """push on a bus of its own (python-can interface and channel); ParamsError also for a bus
    that cannot be opened."""
    from pm3r_hil.run.exchange import BusSpec, open_bus  # noqa: PLC0415 (exchange pulls in the runner)

    values = machine_set(params)
    try:
        with open_bus(channel, BusSpec(interface)) as bus:
            return ParamClient(bus, Protocol(), timeout_s).push(values, nodes)
    except (OSError, can.CanError) as exc:
        raise ParamsError(f"{channel}: {exc}") from exc
