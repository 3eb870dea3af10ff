"""Lockstep is deterministic: the same input twice gives byte-identical canonical logs.

The drives run with --no-timing (compute_ns 0, the one field that measures the machine); the
canonical log's order and time stamps are functions of the exchange (pm3r_hil.run.runner.Link).
"""

from __future__ import annotations

from pathlib import Path

from conftest import Hil

from pm3r_hil.can.candump import read_candump
from pm3r_hil.can.protocol import Variant
from pm3r_hil.run.exchange import write_logs


def test_two_lockstep_runs_give_identical_logs(hil: Hil, tmp_path: Path) -> None:
    logs = []
    for k in range(2):
        out = tmp_path / str(k)
        run = hil.run(
            hil.config("random_sines", Variant.F32, 250.0, duration=0.4),
            out,
            drive_args=("--no-timing",),
        )
        assert run.verdict.passed, "\n" + run.table
        assert all(s.compute_ns == 0 for n in run.record.nodes.values() for s in n.status.values())
        write_logs(run.record, out)
        logs.append(out / "bus-canonical.log")
    assert logs[0].read_bytes() == logs[1].read_bytes()
    frames = read_candump(logs[0])
    # Not trivially equal: 101 setpoints and their 303 statuses are in it.
    ids = [f.arbitration_id for f in frames]
    assert ids.count(0x080) == 101
    assert sum(ids.count(0x100 + n) for n in (1, 2, 3)) == 303
