"""The machine schema (tools/machine_schema.py) is the one list of parameters.

The files generated from it are committed: each must be what tools/gen_params.py writes now
(the drift test), and the check must fail on a tree where one differs. The built-in machine
table's generator (tools/gen_machine.py) reads the files by the same schema: every key of a
machine file is one of its fields, and a file with a key it does not know, or without one,
is refused naming the key.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from programs import load_tool

TOP = Path(__file__).resolve().parents[2]
TOOLS = TOP / "tools"


gen_machine = load_tool("gen_machine")
gen_params = load_tool("gen_params")
machine_schema = load_tool("machine_schema")


def check(top: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(TOOLS / "gen_params.py"), "--check", "--top", str(top)],
        capture_output=True,
        text=True,
        check=False,
    )


def test_committed_files_are_generated_from_the_schema() -> None:
    done = check(TOP)
    assert done.returncode == 0, done.stderr


def test_check_names_a_file_that_differs(tmp_path: Path) -> None:
    for rel in gen_params.OUTPUTS:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(TOP / rel, tmp_path / rel)
    assert check(tmp_path).returncode == 0
    edited = tmp_path / "firmware/include/pm3r/pm3r_machine.h"
    edited.write_text(
        edited.read_text().replace("X(lead, 1, , PM3R_QF_LEN)", "X(lead_m, 1, , PM3R_QF_LEN)")
    )
    done = check(tmp_path)
    assert done.returncode == 1
    assert "firmware/include/pm3r/pm3r_machine.h" in done.stderr
    assert "pm3r_params.h" not in done.stderr


def leaves(j: object, path: str = "") -> set[str]:
    """The dotted places of every number-holding key of a machine file (arrays as one leaf)."""
    if isinstance(j, dict):
        return {p for k, v in j.items() for p in leaves(v, f"{path}.{k}" if path else k)}
    return {path}


def test_every_key_of_the_default_machine_is_a_schema_field() -> None:
    j = json.loads((TOP / "host/params/default.json").read_text())
    top = leaves({k: v for k, v in j.items() if k not in ("chains", "limits", "description")})
    chain = leaves(j["chains"][0])
    limits = leaves(j["limits"])

    def places(group: str) -> set[str]:
        return {f.json.split("[")[0] for f in machine_schema.group(group)}

    assert top == places("params")
    assert chain == places("chain")
    assert limits == places("limits")


def test_machine_table_reader_refuses_by_key() -> None:
    j = json.loads((TOP / "host/params/default.json").read_text())
    m = gen_machine.machine(j)
    assert m["chain"][2]["stroke_max"] == j["chains"][2]["slider"]["stroke"][1]
    assert m["platform_inertia"][2][2] == j["platform"]["inertia"][2][2]
    assert "home" not in m and "torque_continuous" not in m["chain"][0]
    j["chains"][1]["motor"]["brake"] = 1.0
    with pytest.raises(gen_machine.ParamError, match=r"chains\[1\]\.motor\.brake: unknown key"):
        gen_machine.machine(j)
    del j["chains"][1]["motor"]["brake"]
    del j["limits"]["point_max"]
    with pytest.raises(gen_machine.ParamError, match=r"limits\.point_max: missing"):
        gen_machine.machine(j)
    j["limits"]["point_max"] = 0.5
    j["chains"][0]["slider"]["stroke"] = [0.0]
    with pytest.raises(gen_machine.ParamError, match=r"chains\[0\]\.slider\.stroke: expected an"):
        gen_machine.machine(j)
