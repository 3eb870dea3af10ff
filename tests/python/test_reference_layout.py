"""The ctypes mirrors of the reference's C structs (pm3r_hil.model.reference,
pm3r_hil.model.params_layout) agree with host/include/pm3r_ref.h field by field: the same names in
the same places (offsetof), of the same type (the C compiler is asked whether each field's type is
the one the mirror declares) and the same size. A mirror with two double[3] fields swapped, a field
of another type or one left out fails here, where comparing whole sizes would not see it.

The C side is a small program generated from the mirrors and compiled against the header; a
field name the header does not have stops the compile with the compiler's message."""

from __future__ import annotations

import ctypes
import inspect
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from pm3r_hil.model import params_layout, reference

TOP = Path(__file__).resolve().parents[2]
CC = shutil.which("cc")

# The C fundamental types a ctypes scalar can stand for. ctypes makes some of them one class
# (on LP64, c_ulonglong and c_size_t are c_ulong): such a field may be either, nothing else.
FUNDAMENTAL: tuple[tuple[Any, str], ...] = (
    (ctypes.c_double, "double"),
    (ctypes.c_float, "float"),
    (ctypes.c_char, "char"),
    (ctypes.c_byte, "signed char"),
    (ctypes.c_ubyte, "unsigned char"),
    (ctypes.c_short, "short"),
    (ctypes.c_ushort, "unsigned short"),
    (ctypes.c_int, "int"),
    (ctypes.c_uint, "unsigned int"),
    (ctypes.c_long, "long"),
    (ctypes.c_ulong, "unsigned long"),
    (ctypes.c_longlong, "long long"),
    (ctypes.c_ulonglong, "unsigned long long"),
)


def _c_name(struct: type[ctypes.Structure]) -> str:
    """The C typedef a mirror stands for: its docstring's first word (e.g. "pm3r_ref_output.")."""
    m = re.match(r"\s*(pm3r_ref_\w+)", struct.__doc__ or "")
    return m.group(1) if m else ""


def mirrors() -> list[type[ctypes.Structure]]:
    found: dict[str, type[ctypes.Structure]] = {}
    for module in (reference, params_layout):
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, ctypes.Structure) and _c_name(obj).startswith("pm3r_ref_"):
                found[_c_name(obj)] = obj
    return [found[k] for k in sorted(found)]


def _c_pointer_types(ctype: Any) -> list[str]:
    """The C types a pointer to a field of this ctypes type may have, e.g. double (*)[4][3]."""
    dims = ""
    while issubclass(ctype, ctypes.Array):
        dims += f"[{ctype._length_}]"
        ctype = ctype._type_
    if issubclass(ctype, ctypes.Structure):
        bases = [_c_name(ctype)]
    else:
        bases = [c for t, c in FUNDAMENTAL if t is ctype]
    assert bases, f"no C type for {ctype!r}: add it to FUNDAMENTAL"
    return [f"{b} (*){dims}" if dims else f"{b} *" for b in bases]


def _program(structs: list[type[ctypes.Structure]]) -> str:
    lines = [
        "#include <stddef.h>",
        "#include <stdint.h>",
        "#include <stdio.h>",
        '#include "pm3r_ref.h"',
        "int main(void) {",
    ]
    for s in structs:
        c = _c_name(s)
        lines.append(f'    printf("{c} - %zu 1\\n", sizeof({c}));')
        for name, ctype, *_ in s._fields_:
            cases = "".join(f"{t}: 1, " for t in _c_pointer_types(ctype))
            same = f"_Generic(&((({c} *)0)->{name}), {cases}default: 0)"
            lines.append(
                f'    printf("{c} {name} %zu %zu %d\\n", offsetof({c}, {name}), '
                f"sizeof((({c} *)0)->{name}), {same});"
            )
    lines += ["    return 0;", "}"]
    return "\n".join(lines) + "\n"


def _c_layout(structs: list[type[ctypes.Structure]], work: Path) -> dict[tuple[str, str], Any]:
    src, exe = work / "layout.c", work / "layout"
    src.write_text(_program(structs))
    cmd = [str(CC), "-std=c11", "-Wall", "-Werror", f"-I{TOP / 'host' / 'include'}", str(src)]
    done = subprocess.run(
        [*cmd, "-o", str(exe)], capture_output=True, text=True, check=False, timeout=120
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    layout: dict[tuple[str, str], Any] = {}
    for line in out.splitlines():
        struct, field, *values = line.split()
        layout[struct, field] = tuple(int(v) for v in values)
    return layout


def _py_layout(structs: list[type[ctypes.Structure]]) -> dict[tuple[str, str], Any]:
    layout: dict[tuple[str, str], Any] = {}
    for s in structs:
        layout[_c_name(s), "-"] = (ctypes.sizeof(s), 1)
        for name, ctype, *_ in s._fields_:
            layout[_c_name(s), name] = (getattr(s, name).offset, ctypes.sizeof(ctype), 1)
    return layout


@pytest.mark.skipif(CC is None, reason="no C compiler (make deps: group host)")
def test_mirrors_match_the_header_field_by_field(tmp_path: Path) -> None:
    structs = mirrors()
    names = {_c_name(s) for s in structs}
    assert {"pm3r_ref_input", "pm3r_ref_output", "pm3r_ref_params", "pm3r_ref_chain"} <= names
    ours, theirs = _py_layout(structs), _c_layout(structs, tmp_path)
    wrong = [
        f"{s}.{f}: C (offset, size, same type) {theirs[s, f]}, ctypes {ours[s, f]}"
        for s, f in ours
        if theirs[s, f] != ours[s, f]
    ]
    assert not wrong, "\n".join(wrong)


class _Swapped(ctypes.Structure):
    """pm3r_ref_output, with q and qd swapped: the check above must refuse it."""

    _fields_ = tuple(
        {"q": ("qd", f[1]), "qd": ("q", f[1])}.get(f[0], (f[0], f[1]))
        for f in reference.OutputStruct._fields_
    )


@pytest.mark.skipif(CC is None, reason="no C compiler (make deps: group host)")
def test_swapped_fields_are_found(tmp_path: Path) -> None:
    # Same size and the same types everywhere: only the offsets tell the two apart.
    assert ctypes.sizeof(_Swapped) == ctypes.sizeof(reference.OutputStruct)
    ours, theirs = _py_layout([_Swapped]), _c_layout([_Swapped], tmp_path)
    assert {f for (_, f) in ours if theirs["pm3r_ref_output", f] != ours["pm3r_ref_output", f]} == {
        "q",
        "qd",
    }
