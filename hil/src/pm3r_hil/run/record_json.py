"""The plan and the record across the VM boundary as JSON, not pickle: reading a file builds
only the types of the registry: the dataclasses and IntEnums the Plan and RunRecord fields
hold, read from their type hints (no code runs from a file), and the files can be read by
anything.

Each value is plain JSON where JSON has it (str, int, finite float, bool, None, list, dict with
str keys); the rest is an object with one tag key: {"~dc": name, "f": {...}} a dataclass of the
registry, {"~enum": name, "v": int}, {"~tuple": [...]}, {"~dict": [[key, value], ...]} (keys not
str), {"~path": str}, {"~float": "nan" | "inf" | "-inf"}, {"~bytes": hex}, {"~can": {...}}
a can.Message. Floats keep every bit (Python writes the shortest repr that reads back equal)."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import sys
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, Final, TypeVar

import can

from pm3r_hil.run.records import Plan, RunError, RunRecord


def _registry(
    roots: tuple[type[Any], ...],
) -> tuple[dict[str, type[Any]], dict[str, type[enum.IntEnum]]]:
    """Every dataclass and IntEnum that the roots' fields can hold, by name, read from their
    type hints (through list, dict, tuple and unions), so that a type added to a record's
    fields is in the registry without a second list."""
    classes: dict[str, type[Any]] = {}
    enums: dict[str, type[enum.IntEnum]] = {}

    def visit(tp: object) -> None:
        if typing.get_origin(tp) is not None:
            for arg in typing.get_args(tp):
                visit(arg)
        elif isinstance(tp, type) and issubclass(tp, enum.IntEnum):
            enums[tp.__name__] = tp
        elif isinstance(tp, type) and dataclasses.is_dataclass(tp):
            if tp.__name__ in classes:
                if classes[tp.__name__] is not tp:
                    raise TypeError(f"two dataclasses named {tp.__name__} on the wire")
                return
            classes[tp.__name__] = tp
            for hint in typing.get_type_hints(tp, vars(sys.modules[tp.__module__])).values():
                visit(hint)

    for root in roots:
        visit(root)
    return classes, enums


_DATACLASSES, _ENUMS = _registry((Plan, RunRecord))
_CAN_FIELDS: Final = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "dlc",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
)

_T = TypeVar("_T", Plan, RunRecord)


class WireError(RunError):
    """A file that is not what the other side of the VM boundary writes."""


def encode(value: object) -> object:
    """value as plain JSON data (the tags above)."""
    if value is None or isinstance(value, str | bool):
        return value
    if isinstance(value, enum.IntEnum):
        name = type(value).__name__
        if name not in _ENUMS:
            raise TypeError(f"enum {name} is not in the wire registry")
        return {"~enum": name, "v": int(value)}
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else {"~float": repr(float(value))}
    return _encode_object(value)


def _encode_object(value: object) -> object:
    if isinstance(value, Path):
        return {"~path": str(value)}
    if isinstance(value, bytes | bytearray):
        return {"~bytes": bytes(value).hex()}
    if isinstance(value, can.Message):
        fields = {k: encode(getattr(value, k)) for k in _CAN_FIELDS}
        fields["data"] = bytes(value.data).hex()
        return {"~can": fields}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        name = type(value).__name__
        if name not in _DATACLASSES:
            raise TypeError(f"dataclass {name} is not in the wire registry")
        f = {x.name: encode(getattr(value, x.name)) for x in dataclasses.fields(value)}
        return {"~dc": name, "f": f}
    return _encode_container(value)


def _encode_container(value: object) -> object:
    if isinstance(value, tuple):
        return {"~tuple": [encode(v) for v in value]}
    if isinstance(value, list):
        return [encode(v) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("~") for k in value):
            return {k: encode(v) for k, v in value.items()}
        return {"~dict": [[encode(k), encode(v)] for k, v in value.items()]}
    raise TypeError(f"{type(value).__name__} does not cross the VM boundary")


def decode(data: object) -> Any:
    """The value encode gave data for; ValueError for anything else."""
    if isinstance(data, list):
        return [decode(v) for v in data]
    if not isinstance(data, dict):
        return data
    if "~dc" in data:
        cls = _DATACLASSES.get(data["~dc"])
        if cls is None or not isinstance(data.get("f"), dict):
            raise ValueError(f"unknown dataclass {data['~dc']!r}")
        return cls(**{k: decode(v) for k, v in data["f"].items()})
    if "~enum" in data:
        ecls = _ENUMS.get(data["~enum"])
        if ecls is None:
            raise ValueError(f"unknown enum {data['~enum']!r}")
        return ecls(int(data["v"]))
    if any(k.startswith("~") for k in data):
        ((tag, body),) = data.items()
        if tag not in _DECODERS:
            raise ValueError(f"unknown tag {tag!r}")
        return _DECODERS[tag](body)
    return {k: decode(v) for k, v in data.items()}


def _float(body: Any) -> float:
    if body not in ("nan", "inf", "-inf"):
        raise ValueError(f"not a float: {body!r}")
    return float(body)


def _can(body: Any) -> can.Message:
    fields = {k: decode(body[k]) for k in _CAN_FIELDS}
    return can.Message(data=bytes.fromhex(body["data"]), check=False, **fields)


_DECODERS: Final[dict[str, Callable[[Any], Any]]] = {
    "~tuple": lambda body: tuple(decode(v) for v in body),
    "~dict": lambda body: {decode(k): decode(v) for k, v in body},
    "~path": Path,
    "~float": _float,
    "~bytes": bytes.fromhex,
    "~can": _can,
}


def write(path: Path, obj: Plan | RunRecord) -> None:
    """obj as JSON into path, whole or not at all (a temporary file renamed)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(encode(obj), separators=(",", ":"), allow_nan=False))
    tmp.replace(path)


def read(path: Path, kind: type[_T], what: str) -> _T:
    try:
        obj = decode(json.loads(path.read_text()))
    except (ValueError, TypeError, KeyError) as exc:
        raise WireError(f"{path}: not {what} ({exc})") from None
    if not isinstance(obj, kind):
        raise WireError(f"{path}: not {what}")
    return obj
