#!/usr/bin/env python3
"""Writes the drive's const machine table (pm3r_machine_entry, firmware/include/pm3r/pm3r_drive.h)
from machine parameter files in the reference's JSON format (host/params/*.json).

    python3 tools/gen_machine.py --out build/gen/pm3r_machine_table.c host/params/default.json ...

The drive carries no JSON parser: this table is what a firmware image holds. Each value is
written with repr(), which round-trips, so the C compiler reads back exactly the double the
JSON text denotes (as the reference's parser does). The keys and their places come from the
machine schema (tools/machine_schema.py), as the parameter library's do (host/src/params.cpp):
unknown or missing keys, wrong types and non-finite numbers are refused, naming the key; the
values' rules are the library's, which the unit tests run on every file this table is made
from (test_drive_machine), and the core's init checks them again when a drive starts. Fields
the drive has no use for (the schema's drive=False) are checked and left out. Each entry
records the file's size and FNV-1a 64 hash, so that pm3r-drive --params FILE can tell which
entry a file is.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

from machine_schema import CHAINS, CHAINS_KEY, LIMITS_KEY, OPTIONAL_TOP, Field, group

TOP = Path(__file__).resolve().parent.parent


class ParamError(Exception):
    pass


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for byte in data:
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def number(j: Any, path: str) -> float:
    if isinstance(j, bool) or not isinstance(j, (int, float)):
        raise ParamError(f"{path}: expected a number")
    x = float(j)
    if not math.isfinite(x):
        raise ParamError(f"{path}: expected a finite number")
    return x


def head(rest: str) -> str:
    return re.split(r"[.\[]", rest, maxsplit=1)[0]


def leaf(j: Any, path: str, count: int) -> list[float]:
    """A number, a vector of 3 or a 3x3 matrix (row-major)."""
    if count == 1:
        return [number(j, path)]
    rows = 1 if count == 3 else 3
    if rows == 3:
        if not isinstance(j, list) or len(j) != 3:
            raise ParamError(f"{path}: expected a 3x3 array")
        return [x for r, row in enumerate(j) for x in leaf(row, f"{path}[{r}]", 3)]
    if not isinstance(j, list) or len(j) != 3:
        raise ParamError(f"{path}: expected an array of 3 numbers")
    return [number(x, f"{path}[{i}]") for i, x in enumerate(j)]


def read_object(
    j: Any,
    path: str,
    pending: list[tuple[Field, str]],
    extra: frozenset[str] = frozenset(),
    optional: frozenset[str] = frozenset(),
) -> dict[str, list[float]]:
    """The fields of pending (each with its place still to walk) from object j at path; the
    keys in extra are required too, but read by the caller."""
    out: dict[str, list[float]] = {}
    keys = list(dict.fromkeys(head(rest) for _, rest in pending))
    if not isinstance(j, dict):
        raise ParamError(f"{path or '(top level)'}: expected an object")
    for key in j:
        if key not in keys and key not in extra and key not in optional:
            raise ParamError(f"{join(path, key)}: unknown key")
    for key in sorted({*keys, *extra}):
        if key not in j:
            raise ParamError(f"{join(path, key)}: missing")
    for key in keys:
        mine = [(f, rest) for f, rest in pending if head(rest) == key]
        inner = [(f, rest[len(key) + 1 :]) for f, rest in mine if rest[len(key) :][:1] == "."]
        slots = [(f, rest) for f, rest in mine if rest[len(key) :][:1] == "["]
        for f, rest in mine:
            if rest == key:
                out[f.name] = leaf(j[key], join(path, key), f.count)
        if inner:
            out.update(read_object(j[key], join(path, key), inner))
        if slots:
            v = j[key]
            if not isinstance(v, list) or len(v) != len(slots):
                raise ParamError(f"{join(path, key)}: expected an array of {len(slots)} numbers")
            for f, rest in slots:
                at = int(rest[len(key) + 1 : -1])
                out[f.name] = [number(v[at], f"{join(path, key)}[{at}]")]
    return out


def values(fields: tuple[Field, ...], got: dict[str, list[float]]) -> dict[str, Any]:
    """The drive's fields of a group, as C initialiser values."""

    def shaped(v: list[float], count: int) -> Any:
        return v[0] if count == 1 else v if count == 3 else [v[0:3], v[3:6], v[6:9]]

    return {f.name: shaped(got[f.name], f.count) for f in fields if f.drive}


def machine(j: Any) -> dict[str, Any]:
    """The drive's machine (pm3r_machine) of a parsed JSON file, every key checked."""
    top = read_object(
        j,
        "",
        [(f, f.json) for f in group("params")],
        frozenset({CHAINS_KEY, LIMITS_KEY}),
        frozenset(OPTIONAL_TOP),
    )
    if "description" in j and not isinstance(j["description"], str):
        raise ParamError("description: expected a string")
    m = values(group("params"), top)
    chains = j[CHAINS_KEY]
    if not isinstance(chains, list) or len(chains) != CHAINS:
        raise ParamError(f"chains: expected an array of {CHAINS} chains")
    m["chain"] = []
    for i, chain in enumerate(chains):
        got = read_object(chain, f"chains[{i}]", [(f, f.json) for f in group("chain")])
        m["chain"].append(values(group("chain"), got))
    lim = read_object(j[LIMITS_KEY], "limits", [(f, f.json) for f in group("limits")])
    m["limits"] = values(group("limits"), lim)
    return m


def c_value(v: Any) -> str:
    if isinstance(v, list):
        return "{" + ", ".join(c_value(x) for x in v) + "}"
    if isinstance(v, dict):
        return "{" + ", ".join(f".{k} = {c_value(x)}" for k, x in v.items()) + "}"
    text = repr(float(v))
    if float(text) != v:
        raise AssertionError(text)
    return text


def c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("files", type=Path, nargs="+")
    args = ap.parse_args()
    entries = []
    for path in args.files:
        data = path.read_bytes()
        try:
            m = machine(json.loads(data))
        except (ParamError, ValueError) as error:
            print(f"gen_machine: {path}: {error}", file=sys.stderr)
            return 1
        try:
            source = path.resolve().relative_to(TOP).as_posix()
        except ValueError:
            source = path.as_posix()
        entries.append(
            f"    {{.name = {c_string(path.stem)},\n"
            f"     .source = {c_string(source)},\n"
            f"     .source_size = {len(data)}u,\n"
            f"     .source_fnv1a = UINT64_C(0x{fnv1a64(data):016x}),\n"
            f"     .machine = {c_value(m)}}},\n"
        )
    text = (
        "/* pm3r_machine_table.c: GENERATED by tools/gen_machine.py from "
        + ", ".join(p.as_posix() for p in args.files)
        + ".\n * The drive's built-in machines (pm3r_machine_entry, pm3r/pm3r_drive.h)."
        " Do not edit. */\n"
        '#include "pm3r/pm3r_drive.h"\n\n'
        "const pm3r_machine_entry pm3r_machine_table[] = {\n"
        + "".join(entries)
        + "};\n\nconst size_t pm3r_machine_table_len"
        " = sizeof pm3r_machine_table / sizeof pm3r_machine_table[0];\n"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
