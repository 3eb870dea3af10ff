"""tests/bench/closed_loop_sim (the closed loop without CAN that `make bench` measures the 10 kHz
goals with) on a short run, so that it cannot rot: its accounting against what the run must
give by construction, and its refusals. The figures themselves are the benchmark's."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

TOP = Path(__file__).resolve().parents[2]
SIM = Path(os.environ.get("PM3R_CL_SIM", TOP / "build" / "tests" / "bench" / "closed_loop_sim"))
PARAMS = TOP / "host" / "params" / "default.json"

pytestmark = pytest.mark.skipif(not SIM.is_file(), reason=f"{SIM} not built (make bench)")


def _sim(*args: str) -> tuple[int, dict[str, Any], str]:
    proc = subprocess.run(
        [str(SIM), "--params", str(PARAMS), *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    doc = json.loads(proc.stdout) if proc.stdout.strip() else {}
    return proc.returncode, doc, proc.stderr


@pytest.mark.parametrize("ff", ["off", "on"])
def test_a_short_run_accounts_for_every_setpoint_and_cycle(ff: str) -> None:
    # 50 ms at 1 kHz: 51 setpoints; cycles on the 100 us grid from t = 0 to 50 ms inclusive.
    code, doc, err = _sim("--duration", "0.05", "--ff", ff, "--settle", "0.02")
    assert code == 0, err
    assert doc["ff"] == ff
    assert doc["setpoints"] == doc["used"] == 51
    assert doc["cycles"] == 501
    assert doc["cycle_us"] == 100
    assert doc["faults"] == [] and doc["error"] is None and doc["ff_flags_wrong"] == 0
    full, settled = doc["following_error_rad"], doc["following_error_settled_rad"]
    for axis in range(3):
        assert 0.0 < full["rms"][axis] <= full["max"][axis]
        assert settled["max"][axis] <= full["max"][axis]
    assert 0.0 <= doc["platform_error_rad"]["rms"] <= doc["platform_error_rad"]["max"]


@pytest.mark.parametrize(
    "args",
    [
        ("--cycle-rate", "3000"),  # 333.3 us: not whole microseconds
        ("--rate", "1000", "--cycle-rate", "1500"),  # not whole cycles per setpoint
        ("--ff", "maybe"),
        ("--trajectory", "no_such_trajectory"),
        ("--plant-params", "/no/such/file.json"),
    ],
)
def test_bad_options_are_refused_with_exit_2(args: tuple[str, ...]) -> None:
    code, doc, err = _sim(*args)
    assert code == 2 and doc == {}
    assert err.strip()


@pytest.mark.parametrize(
    ("variant", "params"), [("f32", "default"), ("q31", "asymmetric")], ids=["f32", "q31"]
)
def test_arming_on_a_moving_axis_is_bumpless(variant: str, params: str) -> None:
    # The plant starts at coning's first sample, at its speed (the motors at up to 145 rad/s);
    # the drives arm on it with their speed estimate and integral seeded (pm3r_servo_arm). The
    # whole run's RMS following error must be within 2x of that from 0.1 s on (before the
    # seeding it was 85x: the first cycles' estimate of 0 kicked the torque to its limit).
    machine = TOP / "host" / "params" / f"{params}.json"
    code, doc, err = _sim(
        "--params", str(machine), "--trajectory", "coning", "--duration", "0.3",
        "--ff", "on", "--variant", variant, "--settle", "0.1",
    )  # fmt: skip
    assert code == 0, err
    whole, settled = doc["following_error_rad"]["rms"], doc["following_error_settled_rad"]["rms"]
    assert all(w <= 2.0 * s for w, s in zip(whole, settled, strict=True)), (whole, settled)
    # ... and the loop follows at all (not a vacuous ratio of two large errors): within 50
    # encoder counts (2 pi / 2^20 rad each) over the whole run.
    assert max(whole) < 50 * 6.0e-6, whole
