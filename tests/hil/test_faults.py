"""The fault injector's fast subset over vcan (the whole set is `make faults`): the relay of
pm3r_hil.faults.injector between the bridge's interface and a second one the drives sit on, and the
real drives in lockstep. Each scenario's expected outcome is written in
pm3r_hil.faults.scenarios.SCENARIOS and docs/safety.md; here every check of it must hold.

The drives' interface (vcan2) is created here when missing: the VM of make test-hil runs as
root; on a native bus without it, create it first (ip link add dev vcan2 type vcan, mtu 72).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import Hil

from pm3r_hil.faults.scenarios import SCENARIOS, Context, Scenario, run_scenario
from pm3r_hil.testbed.guest import provision_native

DRIVE_CHANNEL = "vcan2"
FAST = [s for s in SCENARIOS if s.fast]


@pytest.fixture(scope="module")
def drive_channel() -> str:
    verdict = provision_native(DRIVE_CHANNEL)
    if not verdict.usable:
        pytest.fail(f"the fault injector needs a second interface: {verdict.reason}")
    return DRIVE_CHANNEL


def test_the_fast_subset_is_small_and_covers_both_directions() -> None:
    names = {s.name for s in FAST}
    assert 3 <= len(FAST) <= 5, names
    assert "drive_frames" in names  # the bridge's own handling of the drives' frames
    assert "drop_burst" in names  # the group's common watchdog


@pytest.mark.parametrize("scenario", FAST, ids=lambda s: s.name)
def test_fault_scenario_survived(
    hil: Hil, drive_channel: str, scenario: Scenario, tmp_path: Path
) -> None:
    ctx = Context(
        hil.ref, hil.params, hil.protocol, hil.drive, hil.channel, drive_channel, tmp_path
    )
    out = run_scenario(ctx, scenario)
    failed = [what for what, ok in out.checks if not ok]
    assert out.error is None, out.error
    assert out.checks, "a scenario with no check"
    assert not failed, (
        f"{scenario.name}: expected {scenario.expected}; observed {out.observed}; "
        f"failed: {failed}; lost: {out.lost}"
    )
