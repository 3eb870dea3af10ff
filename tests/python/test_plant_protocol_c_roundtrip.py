"""Every frame of the plant bus's DBC (firmware/protocol/pm3r_plant.dbc), Python -> C -> Python:
cantools encodes, the generated build/gen/protocol/pm3r_plant_can.c (what pm3r-plant and the
drives' plant port link) unpacks, decodes each signal and packs again; Python checks the C's
values and bytes. The same echo program and value sets as test_protocol_c_roundtrip.py's.
"""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Message
from test_protocol_c_roundtrip import GEN, build_echo, check_echo, echo_cases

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
    assert all(msg.is_fd and not msg.is_extended_frame for msg in msgs)
    # PlantTorque_1..3, PlantEncoder, PlantQuery.
    assert sorted(m.frame_id for m in msgs) == [0x201, 0x202, 0x203, 0x210, 0x21F]
    exe = build_echo(msgs, tmp_path, PREFIX)
    check_echo(exe, echo_cases(msgs, random.Random(20261217)))
