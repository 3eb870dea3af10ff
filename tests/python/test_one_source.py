"""Lists written in more than one language agree with their one source.

Status codes: the firmware's pm3r_status (firmware/include/pm3r/pm3r_status.h) is the source of
the guard's verdicts; the reference's return codes (host/include/pm3r_params.h) use the same
numbers under the same names, the Python binding names every reference code
(pm3r_hil.reference.CODES), and the DBC's core_status signal spans every pm3r_status.
Frame IDs: the DBC (firmware/protocol/pm3r.dbc) is the source; the drive's bases
(PM3R_DRIVE_ID_* in pm3r_drive.h), the protocol generator's, the bench's and the fault
injector's IDs agree with it. In C, firmware/src/app/pm3r_protocol_ids.c holds the drive's IDs and
value tables to the generated code at compile time.
Each check is also run on a copy with one number changed, to show that it can fail.
"""

from __future__ import annotations

import re
from pathlib import Path

import cantools
from programs import load_tool

from pm3r_hil import faults
from pm3r_hil.reference import CODES

TOP = Path(__file__).resolve().parents[2]
DBC = TOP / "firmware/protocol/pm3r.dbc"


def load_dbc() -> cantools.database.can.Database:
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)
    return db


def c_enum(text: str, prefix: str) -> dict[str, int]:
    """NAME = value pairs of a C enum whose names start with prefix."""
    return {
        m.group(1): int(m.group(2)) for m in re.finditer(rf"\b({prefix}\w+)\s*=\s*(-?\d+)", text)
    }


def c_defines(text: str, prefix: str) -> dict[str, int]:
    return {
        m.group(1): int(m.group(2), 16)
        for m in re.finditer(rf"#define ({prefix}\w+) (0x[0-9a-fA-F]+)u", text)
    }


def status_problems(status_h: str, params_h: str, codes: dict[int, str]) -> list[str]:
    status = c_enum(status_h, "PM3R_ERR_")
    ref = c_enum(params_h, "PM3R_REF_")
    out = []
    for name, value in status.items():
        twin = name.replace("PM3R_ERR_", "PM3R_REF_ERR_")
        if twin in ref and ref[twin] != value:
            out.append(f"{twin} = {ref[twin]}, but {name} = {value}")
        if twin not in ref and value in ref.values():
            out.append(f"{name} = {value} means something else in the reference")
    if set(codes) != set(ref.values()):
        out.append(f"reference.CODES {sorted(codes)} != pm3r_params.h {sorted(ref.values())}")
    return out


def test_status_codes_agree() -> None:
    status_h = (TOP / "firmware/include/pm3r/pm3r_status.h").read_text()
    params_h = (TOP / "host/include/pm3r_params.h").read_text()
    assert status_problems(status_h, params_h, dict(CODES)) == []
    guard = ("NOT_FINITE", "INPUT_LIMIT", "UNREACHABLE", "STROKE", "INVERSE_SINGULAR")
    for name in (*guard, "DIRECT_SINGULAR"):
        assert f"PM3R_REF_ERR_{name}" in c_enum(params_h, "PM3R_REF_")
    # Can fail: one number moved, one code unnamed in Python.
    moved = params_h.replace("PM3R_REF_ERR_STROKE = -5", "PM3R_REF_ERR_STROKE = -9")
    assert status_problems(status_h, moved, dict(CODES)) != []
    fewer = {k: v for k, v in CODES.items() if k != -23}
    assert status_problems(status_h, params_h, fewer) != []
    # The DBC's core_status spans every pm3r_status.
    db = load_dbc()
    least = min(c_enum(status_h, "PM3R_ERR_").values())
    for msg in db.messages:
        for sig in msg.signals:
            if sig.name == "core_status":
                assert sig.minimum == least and sig.maximum == 0, msg.name


def dbc_stem(define: str) -> str:
    """PM3R_DRIVE_ID_SETPOINT_COMPACT -> SetpointCompact, the DBC's name for it."""
    return "".join(w.capitalize() for w in define.removeprefix("PM3R_DRIVE_ID_").split("_"))


def id_problems(db: cantools.database.can.Database, drive_h: str) -> list[str]:
    bases = c_defines(drive_h, "PM3R_DRIVE_ID_")
    by_name = {m.name: m.frame_id for m in db.messages}
    out = []
    for name, base in bases.items():
        stem = dbc_stem(name)
        if stem in by_name:
            if by_name[stem] != base:
                out.append(f"{name} {base:#x}, DBC {stem} {by_name[stem]:#x}")
            continue
        for node in (1, 2, 3):
            got = by_name.get(f"{stem}_{node}")
            if got != base + node:
                out.append(f"{name} {base:#x} + {node}, DBC {stem}_{node} {got}")
    known = {dbc_stem(n) for n in bases}
    for msg in db.messages:
        if msg.name.rsplit("_", 1)[0] not in known and msg.name not in known:
            out.append(f"{msg.name}: no PM3R_DRIVE_ID_ base in pm3r_drive.h")
    return out


def test_frame_ids_agree_with_the_dbc() -> None:
    db = load_dbc()
    drive_h = (TOP / "firmware/include/pm3r/pm3r_drive.h").read_text()
    assert id_problems(db, drive_h) == []
    moved = drive_h.replace(
        "#define PM3R_DRIVE_ID_DECOMP 0x110u", "#define PM3R_DRIVE_ID_DECOMP 0x114u"
    )
    assert id_problems(db, moved) != []
    # The protocol generator's expectations and the bench's IDs.
    spec = load_tool("gen_pm3r_can").PROTOCOLS["pm3r"]
    by_name = {m.name: m.frame_id for m in db.messages}
    for stem, base in spec.node_families.items():
        assert by_name[f"{stem}_1"] == base + 1, stem
    for name, fid in spec.broadcast.items():
        assert by_name[name] == fid, name
    bench = load_tool("bench_run")
    assert by_name["Setpoint"] == bench.HIL_SETPOINT_ID
    assert tuple(bench.HIL_STATUS_IDS) == tuple(by_name[f"Status_{n}"] for n in (1, 2, 3))
    # The fault injector's: the frames it picks by ID, and two IDs it needs outside the DBC (a
    # babbler below every frame, a Status of a fourth node).
    assert by_name["Setpoint"] == faults.SETPOINT_ID
    assert frozenset(by_name[f"Status_{n}"] for n in (1, 2, 3)) == faults.STATUS_IDS
    assert min(by_name.values()) > faults.BABBLE_ID
    assert by_name["Status_3"] + 1 == faults.UNKNOWN_DRIVE_ID
    assert faults.UNKNOWN_DRIVE_ID not in by_name.values()
