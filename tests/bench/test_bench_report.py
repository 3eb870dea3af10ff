"""make bench (tools/bench_run.py, its parts in tools/bench/): the HIL log reading, the one
percentile rule and the callgrind parsing on hand-made inputs, the safety part from hand-made
files, and the report the smoke run of `make test-bench-smoke` just wrote ($BENCH_SMOKE_DIR)."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pm3r_hil.check.report import percentile

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))

from bench import collect, render
from bench.common import IMPLS


def _status(node: int, seq: int) -> str:
    return f"10{node}##1{seq.to_bytes(2, 'little').hex().upper()}" + "00" * 46


def _setpoint(seq: int) -> str:
    return f"080##1{seq.to_bytes(2, 'little').hex().upper()}" + "00" * 62


def test_latency_from_a_hand_made_log(tmp_path: Path) -> None:
    """Setpoint 0 sent at 1.000 s, its statuses at 1.001, 1.003, 1.002: round trip 3 ms.
    Setpoint 1 at 2.000 s, statuses at 2.005 and 2.001 only (drive 3's lost): not a round trip,
    one status missing. Setpoint 2 at 3.000, statuses 3.001 x3: 1 ms. Heartbeats ignored.
    Round trips {1, 3} ms sorted: p50 at index round(0.5 x 1) = 0 (half to even): 1 ms; p99 at
    round(0.99 x 1) = 1: 3 ms."""
    lines = [
        f"(1.000000) vcan0 {_setpoint(0)}",
        f"(1.001000) vcan0 {_status(1, 0)}",
        f"(1.003000) vcan0 {_status(2, 0)}",
        f"(1.002000) vcan0 {_status(3, 0)}",
        "(1.500000) vcan0 701##1" + "00" * 32,
        f"(2.000000) vcan0 {_setpoint(1)}",
        f"(2.005000) vcan0 {_status(1, 1)}",
        f"(2.001000) vcan0 {_status(2, 1)}",
        f"(3.000000) vcan0 {_setpoint(2)}",
        *(f"(3.001000) vcan0 {_status(n, 2)}" for n in (1, 2, 3)),
    ]
    log = tmp_path / "bus.log"
    log.write_text("\n".join(lines) + "\n", encoding="ascii")
    lat = collect.latency_from_log(log)
    assert lat["setpoints_logged"] == 3
    assert lat["statuses_matched"] == 8
    assert lat["statuses_missing"] == 1
    assert lat["count"] == 2
    assert lat["p50_s"] == pytest.approx(1e-3, abs=1e-9)
    assert lat["p99_s"] == pytest.approx(3e-3, abs=1e-9)


def test_one_percentile_rule() -> None:
    """The bridge's reports' rule (pm3r_hil.check.report.percentile), which the bench uses too: the
    sorted value at index round(p / 100 x (n - 1)), halves to the even index."""
    values = [float(v) for v in range(100, 0, -1)]  # sorted: 1..100, index i holds i + 1
    assert percentile(values, 50) == 51.0  # round(49.5) = 50 (even)
    assert percentile(values, 99) == 99.0  # round(98.01) = 98
    assert percentile(values, 0) == 1.0 and percentile(values, 100) == 100.0
    assert percentile([float(v) for v in range(1, 11)], 99) == 10.0  # round(8.91) = 9
    assert percentile([1.0, 2.0, 3.0, 4.0], 50) == 3.0  # round(1.5) = 2 (even)
    assert percentile([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 50) == 3.0  # round(2.5) = 2 (even)
    # The same as numpy's "nearest" method, on lengths 1 to 40.
    rng = np.random.default_rng(7)
    for n in range(1, 41):
        sample = [float(x) for x in rng.normal(size=n)]
        for p in (0.0, 10.0, 50.0, 90.0, 99.0, 100.0):
            assert percentile(sample, p) == float(np.percentile(sample, p, method="nearest"))


def test_callgrind_dumps_are_paired(tmp_path: Path) -> None:
    (tmp_path / "callgrind.out.1").write_text(
        "desc: Trigger: Client Request: f32_full:0\nsummary: 40\n", encoding="utf-8"
    )
    (tmp_path / "callgrind.out.2").write_text(
        "desc: Trigger: Client Request: f32_full:1000\nsummary: 2000040\n", encoding="utf-8"
    )
    (tmp_path / "callgrind.out").write_text(
        "desc: Trigger: Program termination\nsummary: 0\n", encoding="utf-8"
    )
    assert collect.parse_callgrind_dumps(tmp_path) == {"f32_full": {0: 40, 1000: 2000040}}


def _smoke() -> dict[str, Any]:
    folder = os.environ.get("BENCH_SMOKE_DIR")
    if not folder:
        pytest.skip("BENCH_SMOKE_DIR is not set: run through `make test-bench-smoke`")
    doc: dict[str, Any] = json.loads((Path(folder) / "report.json").read_text(encoding="utf-8"))
    return doc


def test_smoke_report_has_every_part() -> None:
    doc = _smoke()
    assert doc["problems"] == []
    stats = doc["host"]["timing"]["stats"]
    for impl in IMPLS:
        assert math.isfinite(stats[impl]["median"]) and stats[impl]["median"] > 0
        assert stats[impl]["min"] <= stats[impl]["median"] <= stats[impl]["max"]
        cg = doc["callgrind"][impl]
        # the 0-step run is only the client requests' cost: tiny next to a pass of steps
        assert cg["ir_per_step"] > 0
        assert cg["ir_zero"] < cg["ir_steps"] / 100
    assert set(doc["accuracy"]) == {"f32_full", "f32_fast", "q31_full", "q31_fast"}
    for acc in doc["accuracy"].values():
        assert {"q", "qd", "qdd", "tau", "power"} <= set(acc["groups"])
    targets = doc["cortex_m"]["targets"]
    assert targets, "no Cortex-M target measured"
    for entry in targets.values():
        assert entry["icount"]["full"] > 0 and entry["icount"]["fast"] > 0
        assert entry["size"]["flash"] > 0 and entry["size"]["stack_full"] > 0
    assert doc["hil"]["measured"] is False
    assert doc["can"]["status"]["max_rate_hz"]["worst"] > 0
    # The compact profile carries fewer bytes per setpoint: a higher rate fits.
    can = doc["can"]
    assert can["compact"]["max_rate_hz"]["worst"] > can["status"]["max_rate_hz"]["worst"]
    assert set(can["goal"]) >= {"status", "compact", "rate_hz"}
    md = (Path(os.environ["BENCH_SMOKE_DIR"]) / "report.md").read_text(encoding="utf-8")
    for heading in (
        "**Host**",
        "**Cortex-M**",
        "**Accuracy**",
        "**HIL bridge**",
        "**CAN FD bus load**",
        "**Compact profile**",
        "## CAN FD bus load: the formulas",
    ):
        assert heading in md


def test_safety_figures_from_what_the_runs_left(tmp_path: Path) -> None:
    fuzz = tmp_path / "fuzz" / "test"
    fuzz.mkdir(parents=True)
    report = {
        "drive": {"execs": 1200, "seconds": 5.0, "crashes": 0, "regressions_replayed": 3},
        "plant": {"execs": 900, "seconds": 5.0, "crashes": 1, "regressions_replayed": 0},
    }
    (fuzz / "report.json").write_text(json.dumps(report))
    (fuzz / "drive.log").write_text("#1200 DONE\n")
    (fuzz / "plant.log").write_text("x.c:3:5: runtime error: signed integer overflow\n")
    hil = tmp_path / "hil-test"
    hil.mkdir()
    (hil / "results.jsonl").write_text(
        json.dumps({"group_stop": "lockstep", "periods_after_first_missed": 3})
        + "\n"
        + json.dumps({"other": 1})
        + "\n"
    )
    (hil / "san").mkdir()
    (hil / "san" / "sanitizer.json").write_text(
        json.dumps({"tests": ["a", "b"], "seconds": 61.5, "pytest_status": 0,
                    "sanitizer_findings": 2})
    )  # fmt: skip
    doc = collect.safety(tmp_path)
    assert doc["fuzz"]["source"] == "make test-fuzz"
    assert doc["sanitized_hil"] is not None
    assert doc["sanitized_hil"]["tests"] == 2 and doc["sanitized_hil"]["passed"] is True
    assert doc["sanitized_hil"]["sanitizer_findings"] == 2
    assert doc["fuzz"]["harnesses"]["plant"] == {
        "execs": 900, "seconds": 5.0, "crashes": 1, "sanitizer_findings": 1,
    }  # fmt: skip
    assert doc["fuzz"]["harnesses"]["drive"]["sanitizer_findings"] == 0
    assert doc["group_stop"] == [{"group_stop": "lockstep", "periods_after_first_missed": 3}]
    assert doc["faults"] is None
    text = "\n".join(render.render_safety({"safety": doc}))
    assert (
        "1 (goal 0)" in text and "3 setpoint periods" in text and "no report (make faults)" in text
    )
    assert "2 tests in 62 s, passed, 2 sanitizer findings (goal 0)" in text
    (hil / "san" / "sanitizer.json").unlink()
    text = "\n".join(render.render_safety({"safety": collect.safety(tmp_path)}))
    assert "HIL under UBSan: no report" in text
