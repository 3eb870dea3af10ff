"""Every frame of the plant bus's DBC (firmware/protocol/pm3r_plant.dbc), Python -> C -> Python:
cantools encodes, the generated build/gen/protocol/pm3r_plant_can.c (what pm3r-plant and the
drives' plant port link) unpacks, decodes each signal and packs again; Python checks the C's
values and bytes. The same echo program and value sets as test_protocol_c_roundtrip.py's.
"""

from __future__ import annotations

import random
import shutil
import subprocess
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Message
from test_protocol_c_roundtrip import CWARN, GEN, echo_source, value_sets

TOP = Path(__file__).resolve().parents[2]
DBC = TOP / "firmware" / "protocol" / "pm3r_plant.dbc"
PREFIX = "pm3r_plant_can"

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None or not (GEN / f"{PREFIX}.c").is_file(),
    reason="no C compiler, or the generated plant protocol C is missing",
)


def messages() -> list[Message]:
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)
    return list(db.messages)


def test_every_plant_frame_python_c_python(tmp_path: Path) -> None:
    msgs = messages()
    src = tmp_path / "echo.c"
    src.write_text(echo_source(msgs, PREFIX))
    exe = tmp_path / "echo"
    build = subprocess.run(
        [
            "cc",
            *CWARN,
            "-O1",
            f"-I{GEN}",
            str(src),
            str(GEN / f"{PREFIX}.c"),
            "-o",
            str(exe),
            "-lm",
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr
    rng = random.Random(20261217)
    cases: list[tuple[Message, dict[str, float | int], bytes]] = []
    for msg in msgs:
        assert msg.is_fd and not msg.is_extended_frame
        for values in value_sets(msg, rng):
            cases.append((msg, values, bytes(msg.encode(values, strict=True))))
    stdin = "".join(f"{m.frame_id:x} {data.hex()}\n" for m, _, data in cases)
    proc = subprocess.run(
        [str(exe)], input=stdin, capture_output=True, text=True, check=True, timeout=60
    )
    lines = proc.stdout.splitlines()
    assert len(lines) == len(cases)
    # PlantTorque_1..3, PlantEncoder, PlantQuery.
    assert sorted(m.frame_id for m in msgs) == [0x201, 0x202, 0x203, 0x210, 0x21F]
    for (msg, values, data), line in zip(cases, lines, strict=True):
        assert not line.startswith("ERROR"), f"{msg.name}: the C refused {data.hex()}"
        hex_out, *fields = line.split(" ")
        assert bytes.fromhex(hex_out) == data, f"{msg.name}: C repacked different bytes"
        c_values = {k: float(v) for k, v in (f.split("=", 1) for f in fields)}
        py_values = msg.decode(data, decode_choices=False)
        assert isinstance(py_values, dict)
        assert set(c_values) == {s.name for s in msg.signals}
        for sig in msg.signals:
            py_value = py_values[sig.name]
            assert isinstance(py_value, int | float)
            assert c_values[sig.name] == float(py_value), (msg.name, sig.name)
            assert abs(c_values[sig.name] - float(values[sig.name])) <= 0.5 * sig.scale
