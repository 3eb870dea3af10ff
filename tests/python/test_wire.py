"""The plan and the record cross the VM boundary as JSON (pm3r_hil.run.record_json): what is written
reads back equal, field for field and bit for bit; a file with anything else is refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import can
import pytest

from pm3r_hil.can.candump import LoggedFrame
from pm3r_hil.can.protocol import (
    CommandResult,
    DriveState,
    FaultCode,
    Heartbeat,
    OutputMode,
    Protocol,
    Variant,
    Wrench,
)
from pm3r_hil.model.reference import ParamsStruct, Reference
from pm3r_hil.run import record_json
from pm3r_hil.run.exchange import read_plan, read_record, write_json
from pm3r_hil.run.planning import make_plan
from pm3r_hil.run.records import ClosedLoop, NodeRecord, Plan, PlantRecord, RunConfig, RunRecord

TOP = Path(__file__).resolve().parents[2]


def _plan(ref: Reference, params: ParamsStruct) -> Plan:
    cfg = RunConfig(
        trajectory="coning",
        params=TOP / "host" / "params" / "default.json",
        duration_s=0.05,
        variant=Variant.Q31,
        wrench=Wrench(force=(0.0, 0.0, -20.0)),
        closed_loop=ClosedLoop(plant=Path("/x/pm3r-plant"), plant_params=Path("/y.json")),
    )
    return make_plan(ref, params, Protocol(), cfg)[0]


def _frames_equal(a: can.Message, b: can.Message) -> bool:
    return a.equals(b, timestamp_delta=0.0, check_channel=True, check_direction=True)


def test_plan_reads_back_equal(tmp_path: Path, ref: Reference, params: ParamsStruct) -> None:
    plan = _plan(ref, params)
    path = tmp_path / "plan.json"
    write_json(path, plan)
    back = read_plan(path)
    assert back.config == plan.config and back.time_us == plan.time_us
    assert (back.guard_index, back.guard_status, back.phi0) == (
        plan.guard_index,
        plan.guard_status,
        plan.phi0,
    )
    assert len(back.frames) == len(plan.frames) > 2
    assert all(_frames_equal(a, b) for a, b in zip(back.frames, plan.frames, strict=True))
    assert plan.wrench_frame is not None and back.wrench_frame is not None
    assert _frames_equal(back.wrench_frame, plan.wrench_frame)
    json.loads(path.read_text())  # plain JSON: no NaN literal, nothing but JSON


def test_record_reads_back_equal(tmp_path: Path, ref: Reference, params: ParamsStruct) -> None:
    plan = _plan(ref, params)
    hb = Heartbeat(
        1, DriveState.FAULT, OutputMode.FEEDFORWARD, True, Variant.F32, FaultCode(1), 0, 3,
        CommandResult.OK, 7, 123, {"setpoints": 5, "bad_length": 0},
    )  # fmt: skip
    node = NodeRecord(1, boot=hb, heartbeats=[hb], problems=["odd frame"])
    frame = LoggedFrame(1.5, plan.frames[0], sent=True)
    record = RunRecord(
        plan=plan,
        nodes={1: node},
        sent=2,
        capture=[frame],
        step_rtt_s=[0.1, math.nan, 1e-300],
        plant=PlantRecord(("a", "b"), 0, {"cycles": 10, "~odd": [1, 2]}),
        exited_early={2: -9},
    )
    path = tmp_path / "record.json"
    write_json(path, record)
    back = read_record(path)
    assert back.nodes[1] == node and back.exited_early == {2: -9}
    assert back.plant == record.plant and back.sent == 2
    assert back.step_rtt_s[0] == 0.1 and math.isnan(back.step_rtt_s[1])
    assert back.step_rtt_s[2] == 1e-300
    assert _frames_equal(back.capture[0].msg, frame.msg) and back.capture[0].sent


@pytest.mark.parametrize(
    "text",
    [
        '{"~dc": "Popen", "f": {"args": "rm"}}',  # only the registry's types are built
        '{"~enum": "Signals", "v": 9}',
        '{"~float": "1e999"}',
        '{"~weird": 1}',
        "[1, 2]",
        "not json",
    ],
)
def test_anything_else_is_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "plan.json"
    path.write_text(text)
    with pytest.raises(record_json.WireError, match="not a plan written by pm3r-hil run"):
        read_plan(path)
