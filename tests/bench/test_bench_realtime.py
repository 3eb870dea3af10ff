"""make bench's real-time section (tools/bench_realtime.py) rendered from a hand-made document:
the figures in ms, the goal-0 counts flagged when they miss, the missing parts said."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))

import bench_realtime as br


def _stats(p50: float, p99: float, mx: float) -> dict[str, float]:
    return {"p50": p50, "p99": p99, "max": mx, "count": 2001}


def _doc(late: int, missed: int) -> dict[str, object]:
    return {
        "realtime": {
            "measured": True,
            "passed": late == 0 and missed == 0,
            "in_vm": True,
            "timing": {"rate_hz": 1000.0, "cycle_us": 1000, "lead_ms": 24, "jitter_ms": 20.0},
            "figures": {
                "departure_late": _stats(0.0011, 0.0032, 0.0051),
                "arrival_jitter": _stats(0.0002, 0.001, 0.002),
                "status_late": {"1": _stats(0.0004, 0.002, 0.003)},
                "late": late,
                "late_allowed": 0.023,
                "missed": missed,
                "record_drops": 0,
            },
            "setpoints": 2001,
            "group_stop": {"periods": 21, "drive_clock_us_after_last_status": {"1": 22000}},
            "capacity": {"c": {"frames_per_s": 25000.0, "received": 20000, "sent": 20000}},
            "load": "1.00",
        }
    }


def test_the_section_gives_every_figure() -> None:
    text = "\n".join(br.render(_doc(0, 0)))
    assert "| setpoint departure lateness | 1.10 | 3.20 | 5.10 |" in text
    assert "| drive 1 status lateness | 0.40 | 2.00 | 3.00 |" in text
    assert "lead - T = 23 ms): 0;" in text
    assert "missed (not answered by every drive): 0 of 2001" in text
    assert "{'1': 22000} us after" in text
    assert "25,000 CAN FD frames/s" in text
    assert "goal 0" not in text


def test_misses_are_flagged_and_absent_parts_said() -> None:
    text = "\n".join(br.render(_doc(3, 1)))
    assert "3 **(goal 0)**" in text
    assert "1 **(goal 0)** of 2001" in text
    assert "checks **failed**" in text
    assert br.render({"realtime": {"measured": False, "reason": "no drive"}}) == [
        "**Real time**: not measured: no drive.",
        "",
    ]
    assert br.render({}) == []
