"""Real time end to end: `pm3r-hil run --realtime`'s own steps (plan, the lead and watchdog from
the rate, SET_MODE, the stream by the host's clock, check) through the three real drives, every
check of the table passing.

In the VM (TCG on a loaded host) the rate is VM_RATE_HZ, under the highest the bridge's rule
accepts there (pm3r_hil.realtime: about 16 Hz with its 300 ms jitter allowance; docs/protocol.md
has the runs that measured it), so a VM pause does not turn into a failure. Where the kernel
has vcan the 1 kHz run must pass; in the VM that one is skipped with its reason (the bridge
refuses 1 kHz there: tests/allowed_skips.txt lists it).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import Hil

from pm3r_hil.bus import in_vm
from pm3r_hil.protocol import Variant
from pm3r_hil.realtime import default_timing

VM_RATE_HZ = 10.0
VM_DURATION_S = 2.0
NATIVE_RATE_HZ = 1000.0
NATIVE_DURATION_S = 2.0


def _run_and_check(hil: Hil, tmp_path: Path, rate: float, duration: float) -> None:
    cfg = hil.config("coning", Variant.F32, rate, duration, timing="realtime")
    run = hil.run(cfg, tmp_path)
    rt = run.record.realtime
    assert rt is not None
    assert rt == default_timing(rate, vm=in_vm())
    assert run.verdict.passed, f"{rt.describe()}\n{run.table}"
    # Every setpoint streamed, each answered once by every drive, at its time.
    assert run.record.sent == run.plan.count == round(duration * rate) + 1
    for node in run.record.nodes.values():
        assert sorted(node.status) == list(range(run.plan.count)), node.node


def test_realtime_run_passes(hil: Hil, tmp_path: Path) -> None:
    if in_vm():
        _run_and_check(hil, tmp_path, VM_RATE_HZ, VM_DURATION_S)
    else:
        _run_and_check(hil, tmp_path, NATIVE_RATE_HZ, NATIVE_DURATION_S)


def test_realtime_1khz_native(hil: Hil, tmp_path: Path) -> None:
    if in_vm():
        pytest.skip(
            "1 kHz real time needs native vcan: in the VM the bridge refuses it (the drives' "
            "8-setpoint buffer holds 6 ms of lead, the VM stalls for tens of ms)"
        )
    _run_and_check(hil, tmp_path, NATIVE_RATE_HZ, NATIVE_DURATION_S)
