"""Real time end to end: `pm3r-hil run --realtime --rate 1000`'s own steps (plan, the lead and
watchdog from the rate, SET_MODE, the stream by canplayer on its schedule recorded by candump,
check) through the three real drives, every check of the table passing, natively and in the
guest alike. In the guest (User-mode Linux, one CPU for everything) the bridge gives the
drives a 1 kHz control cycle and allows the host 20 ms of lateness (pm3r_hil.run.realtime; the
figures that chose them are in docs/protocol.md); natively 10 kHz and 3 ms.
"""

from __future__ import annotations

from pathlib import Path

from conftest import SKIP_REALTIME_IN_GUEST, Hil

from pm3r_hil.can.protocol import Variant
from pm3r_hil.run.realtime import default_timing, in_uml_guest
from pm3r_hil.testbed.guest import in_vm

RATE_HZ = 1000.0
DURATION_S = 2.0


@SKIP_REALTIME_IN_GUEST
def test_realtime_1khz_passes(hil: Hil, tmp_path: Path) -> None:
    cfg = hil.config("coning", Variant.F32, RATE_HZ, DURATION_S, timing="realtime")
    run = hil.run(cfg, tmp_path)
    rt = run.record.realtime
    assert rt is not None
    assert rt == default_timing(RATE_HZ, vm=in_vm() or in_uml_guest())
    assert run.verdict.passed, f"{rt.describe()}\n{run.table}"
    # Every setpoint streamed, each answered once by every drive, at its time.
    assert run.record.sent == run.plan.count == round(DURATION_S * RATE_HZ) + 1
    for node in run.record.nodes.values():
        assert sorted(node.status) == list(range(run.plan.count)), node.node
    # The schedule, from the record's kernel time stamps: no setpoint left later than the
    # lead allows (a period short of it), and the recorder lost nothing.
    late = run.record.departure_late_s
    assert len(late) == run.plan.count
    assert max(late) < (rt.lead_us - rt.period_us) / 1e6, max(late)
    assert run.record.record_drops == 0
