#!/usr/bin/env python3
"""Writes the drive's const machine table (pm3r_machine_entry, firmware/include/pm3r/pm3r_drive.h)
from machine parameter files in the reference's JSON format (host/params/*.json).

    python3 tools/gen_machine.py --out build/gen/pm3r_machine_table.c host/params/default.json ...

The drive carries no JSON parser: this table is what a firmware image holds. Each value is
written with repr(), which round-trips, so the C compiler reads back exactly the double the
JSON text denotes (as the reference's parser does). The structure is checked as strictly as the
reference checks it (host/src/params.cpp: unknown or missing keys, wrong types and non-finite
numbers are refused, naming the key); the values' ranges are checked by the core's init when a
drive starts. Keys the drive has no use for (description, home, platform.mass, the continuous
torque rating) are checked and left out; the friction and the peak torque are kept for the
servo's friction feedforward and torque limit. Each entry records the file's size and FNV-1a 64
hash, so that pm3r-drive --params FILE can tell which entry a file is.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

TOP = Path(__file__).resolve().parent.parent


class ParamError(Exception):
    pass


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for byte in data:
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def obj(
    j: Any, path: str, required: set[str], optional: frozenset[str] = frozenset()
) -> dict[str, Any]:
    if not isinstance(j, dict):
        raise ParamError(f"{path or '(top level)'}: expected an object")
    for key in j:
        if key not in required and key not in optional:
            raise ParamError(f"{join(path, key)}: unknown key")
    for key in required:
        if key not in j:
            raise ParamError(f"{join(path, key)}: missing")
    return j


def join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def number(j: Any, path: str) -> float:
    if isinstance(j, bool) or not isinstance(j, (int, float)):
        raise ParamError(f"{path}: expected a number")
    x = float(j)
    if not math.isfinite(x):
        raise ParamError(f"{path}: expected a finite number")
    return x


def vector(j: Any, path: str, n: int = 3) -> list[float]:
    if not isinstance(j, list) or len(j) != n:
        raise ParamError(f"{path}: expected an array of {n} numbers")
    return [number(x, f"{path}[{i}]") for i, x in enumerate(j)]


def machine(j: Any) -> dict[str, Any]:
    top = obj(
        j, "", {"gravity", "home", "platform", "chains", "limits"}, frozenset({"description"})
    )
    if "description" in top and not isinstance(top["description"], str):
        raise ParamError("description: expected a string")
    vector(top["home"], "home")
    plat = obj(top["platform"], "platform", {"center", "mass", "inertia"})
    number(plat["mass"], "platform.mass")
    inertia = plat["inertia"]
    if not isinstance(inertia, list) or len(inertia) != 3:
        raise ParamError("platform.inertia: expected a 3x3 array")
    m: dict[str, Any] = {
        "h": vector(plat["center"], "platform.center"),
        "platform_inertia": [
            vector(row, f"platform.inertia[{r}]") for r, row in enumerate(inertia)
        ],
        "gravity": vector(top["gravity"], "gravity"),
        "chain": [],
    }
    chains = top["chains"]
    if not isinstance(chains, list) or len(chains) != 3:
        raise ParamError("chains: expected an array of 3 chains")
    for i, chain in enumerate(chains):
        at = f"chains[{i}]"
        c = obj(chain, at, {"a", "b", "d", "e", "strut", "slider", "screw", "motor", "friction"})
        strut = obj(
            c["strut"],
            f"{at}.strut",
            {"length", "mass", "com", "inertia_transverse", "inertia_axial"},
        )
        slider = obj(c["slider"], f"{at}.slider", {"mass", "stroke"})
        screw = obj(c["screw"], f"{at}.screw", {"lead", "inertia"})
        motor = obj(
            c["motor"], f"{at}.motor", {"rotor_inertia", "torque_continuous", "torque_peak"}
        )
        number(motor["torque_continuous"], f"{at}.motor.torque_continuous")
        friction = obj(c["friction"], f"{at}.friction", {"coulomb", "viscous", "smoothing_speed"})
        stroke = vector(slider["stroke"], f"{at}.slider.stroke", 2)
        m["chain"].append(
            {
                "a": vector(c["a"], f"{at}.a"),
                "b": vector(c["b"], f"{at}.b"),
                "d": vector(c["d"], f"{at}.d"),
                "e": vector(c["e"], f"{at}.e"),
                "strut_length": number(strut["length"], f"{at}.strut.length"),
                "strut_mass": number(strut["mass"], f"{at}.strut.mass"),
                "strut_com": number(strut["com"], f"{at}.strut.com"),
                "strut_inertia_t": number(
                    strut["inertia_transverse"], f"{at}.strut.inertia_transverse"
                ),
                "strut_inertia_a": number(strut["inertia_axial"], f"{at}.strut.inertia_axial"),
                "slider_mass": number(slider["mass"], f"{at}.slider.mass"),
                "lead": number(screw["lead"], f"{at}.screw.lead"),
                "screw_inertia": number(screw["inertia"], f"{at}.screw.inertia"),
                "rotor_inertia": number(motor["rotor_inertia"], f"{at}.motor.rotor_inertia"),
                "stroke_min": stroke[0],
                "stroke_max": stroke[1],
                "friction_coulomb": number(friction["coulomb"], f"{at}.friction.coulomb"),
                "friction_viscous": number(friction["viscous"], f"{at}.friction.viscous"),
                "friction_omega_s": number(
                    friction["smoothing_speed"], f"{at}.friction.smoothing_speed"
                ),
                "torque_peak": number(motor["torque_peak"], f"{at}.motor.torque_peak"),
            }
        )
    keys = (
        "inverse_index_min",
        "direct_index_min",
        "phi_max",
        "dphi_max",
        "ddphi_max",
        "dddphi_max",
        "force_max",
        "moment_max",
        "point_max",
    )
    lim = obj(top["limits"], "limits", set(keys))
    m["limits"] = {k: number(lim[k], f"limits.{k}") for k in keys}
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
