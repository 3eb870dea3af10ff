"""Lists written in more than one language agree with their one source.

Status codes: the firmware's pm3r_status (firmware/include/pm3r/pm3r_status.h) is the source of
the guard's verdicts; the reference's return codes (host/include/pm3r_params.h) use the same
numbers under the same names, the Python binding names every reference code
(pm3r_hil.model.reference.CODES), and the DBC's core_status signal spans every pm3r_status.
Frame IDs: the DBC (firmware/protocol/pm3r.dbc) is the source; the drive's bases
(PM3R_DRIVE_ID_* in pm3r_drive.h), the protocol generator's and the fault injector's IDs agree
with it (the bench takes its IDs from the DBC through pm3r_hil.can.protocol). In C,
firmware/src/app/pm3r_protocol_ids.c holds the drive's IDs and value tables to the generated
code at compile time.
Tolerances and goals: hil/src/pm3r_hil/data/goals.toml is the source; no reader types one of its
numbers again, and the C header generated from it holds the same numbers.
Each check is also run on a copy with one number changed, to show that it can fail.
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import asdict
from pathlib import Path

import cantools
import pytest
from programs import load_tool

from pm3r_hil.check import goals
from pm3r_hil.faults import injector
from pm3r_hil.model.reference import CODES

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
    # The protocol generator's expectations.
    spec = load_tool("gen_pm3r_can").PROTOCOLS["pm3r"]
    by_name = {m.name: m.frame_id for m in db.messages}
    for stem, base in spec.node_families.items():
        assert by_name[f"{stem}_1"] == base + 1, stem
    for name, fid in spec.broadcast.items():
        assert by_name[name] == fid, name
    # The fault injector's: the frames it picks by ID, and two IDs it needs outside the DBC (a
    # babbler below every frame, a Status of a fourth node).
    assert by_name["Setpoint"] == injector.SETPOINT_ID
    assert frozenset(by_name[f"Status_{n}"] for n in (1, 2, 3)) == injector.STATUS_IDS
    assert min(by_name.values()) > injector.BABBLE_ID
    assert by_name["Status_3"] + 1 == injector.UNKNOWN_DRIVE_ID
    assert injector.UNKNOWN_DRIVE_ID not in by_name.values()


# --- Tolerances and goals: pm3r_hil/data/goals.toml ----------------------------------------
# Its readers: tests/support/vectors.c (through build/gen/pm3r_goals.h, tools/gen_goals.py),
# pm3r_hil.check.checker, pm3r_hil.cli.compare, tools/bench/goals.py and
# tests/hil/test_closed_loop.py (through pm3r_hil.check.goals). A reader that types a number of the
# table again is a copy.

# The names whose value is a tolerance or a goal, in Python (TOLERANCES, CL_GOAL, GOAL_RATIO,
# tol, ...) and in C (pm3r_vec_tol's fields).
GOAL_NAME = re.compile(r"tol|goal", re.IGNORECASE)
# Names that match but hold another fact: physfit's convergence test on its cost.
OTHER_FACTS = {("hil/src/pm3r_hil/ident/physfit.py", "COST_TOL")}
C_TOL_LITERAL = re.compile(
    r"\.(q_abs|kin_rel|tau_rel|band_q|band_index|band_input_rel)\s*=\s*[-+]?[0-9.]"
)


def table_values() -> set[float]:
    tolerances, closed_loop = goals.read_table(goals.table_text())
    out = {float(v) for t in tolerances.values() for v in asdict(t).values()}
    return out | {float(v) for v in asdict(closed_loop).values()}


def _literal(node: ast.expr) -> float | None:
    """The number a literal or an arithmetic of literals (1.0 / 20.0) stands for."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return None if isinstance(node.value, bool) else float(node.value)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _literal(node.operand)
        return None if v is None else -v
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div | ast.Mult):
        a, b = _literal(node.left), _literal(node.right)
        if a is None or b is None or (isinstance(node.op, ast.Div) and b == 0.0):
            return None
        return a / b if isinstance(node.op, ast.Div) else a * b
    return None


def python_copies(text: str, where: str, values: set[float]) -> list[str]:
    """Assignments to a tolerance or goal name whose value holds one of the table's numbers."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        names = [t.id if isinstance(t, ast.Name) else getattr(t, "attr", "") for t in targets]
        if not any(GOAL_NAME.search(n) and (where, n) not in OTHER_FACTS for n in names):
            continue
        for sub in ast.walk(value):
            v = _literal(sub) if isinstance(sub, ast.expr) else None
            if v is not None and any(math.isclose(v, x, rel_tol=1e-12) for x in values):
                out.append(f"{where}:{node.lineno}: {', '.join(names)} types {v:g} again")
                break
    return out


def c_copies(text: str, where: str) -> list[str]:
    return [
        f"{where}:{text.count(chr(10), 0, m.start()) + 1}: .{m.group(1)} typed as a number"
        for m in C_TOL_LITERAL.finditer(text)
    ]


def _sources(suffixes: tuple[str, ...], folders: tuple[str, ...]) -> list[Path]:
    return sorted(p for f in folders for p in (TOP / f).rglob("*") if p.suffix in suffixes)


def test_goals_have_one_table() -> None:
    values = table_values()
    own = TOP / "hil/src/pm3r_hil/check/goals.py"
    problems = []
    for path in _sources((".py",), ("hil/src", "tools", "tests")):
        if path != own:
            problems += python_copies(path.read_text(), str(path.relative_to(TOP)), values)
    for path in _sources((".c", ".h"), ("tests", "firmware", "host")):
        problems += c_copies(path.read_text(errors="replace"), str(path.relative_to(TOP)))
    assert problems == []
    # Can fail: the copies as they were typed before the table.
    assert python_copies('TOLERANCE: Final = {"f32": {"q": 1e-7}}\n', "x", values) != []
    assert python_copies("CL_GOAL: Final = 1.0 / 20.0\n", "x", values) != []
    assert python_copies("GOAL_MISMATCH = 1.0 / 4.0\n", "x", values) != []
    assert python_copies("TOLERANCES = {F32: Tolerance(q_m=5e-7)}\n", "x", values) != []
    assert python_copies("FAULT_WITHIN_S = 0.05\n", "x", values) == []  # not a goal's name
    assert c_copies("const pm3r_vec_tol t = {.q_abs = 1e-7};\n", "x") != []


def header_problems(header: str, text: str) -> list[str]:
    """The generated header's macros against the table's text, number by number."""
    tolerances, closed_loop = goals.read_table(text)
    want = {
        f"PM3R_GOAL_TOLERANCE_{v.upper()}_{k.upper()}": x
        for v, t in tolerances.items()
        for k, x in asdict(t).items()
    } | {f"PM3R_GOAL_CLOSED_LOOP_{k.upper()}": x for k, x in asdict(closed_loop).items()}
    got = {m.group(1): float(m.group(2)) for m in re.finditer(r"#define (\w+) (\S+)", header)}
    got.pop("PM3R_GOALS_H", None)
    return [
        f"{k}: header {got.get(k)}, table {want.get(k)}"
        for k in want.keys() | got.keys()
        if got.get(k) != want.get(k)
    ]


def test_goals_header_is_the_table() -> None:
    text = goals.table_text()
    header = load_tool("gen_goals").header(text)
    assert header_problems(header, text) == []
    # The readers see the table: the checker's f32 row, the bench's and compare's goals.
    from pm3r_hil.can.protocol import Variant  # noqa: PLC0415
    from pm3r_hil.check.checker import TOLERANCES  # noqa: PLC0415

    f32 = goals.TOLERANCES["f32"]
    assert TOLERANCES[Variant.F32].q_m == f32.q_abs_m
    assert TOLERANCES[Variant.Q31].qdd_rel == goals.TOLERANCES["q31"].kin_rel
    bench = load_tool("bench.goals")
    assert bench.TOLERANCE["q31"]["tau"] == goals.TOLERANCES["q31"].tau_rel
    assert goals.CLOSED_LOOP.ratio_mismatch == bench.CL_GOAL_MISMATCH
    # Can fail: a header made from another table disagrees with this one.
    moved = text.replace("q_abs_m = 1e-7", "q_abs_m = 2e-7")
    assert moved != text
    assert header_problems(load_tool("gen_goals").header(moved), text) != []
    # A malformed table is refused, naming the entry.
    with pytest.raises(ValueError, match="band_q_m"):
        goals.read_table(text.replace("band_q_m = 4e-7", "band_q_m = 0.0"))
