"""The bridge's real-time lead and watchdog (pm3r_hil.run.realtime): hand-derived values from the
rules in its docstring, the refusals with their reasons, and what the runner sends and starts
with them."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import pytest
from programs import DEFAULT_MACHINE
from status_records import status_record

from pm3r_hil.can.protocol import (
    Command,
    DriveState,
    Fault,
    FaultCode,
    Protocol,
    Status,
)
from pm3r_hil.check.checker import _stream_end_counts
from pm3r_hil.run import records, runner
from pm3r_hil.run.realtime import (
    DRIVE_KNOTS,
    ENCODER_HOLD_MAX,
    JITTER_MS_NATIVE,
    JITTER_MS_VM,
    TimingError,
    default_timing,
    guest_cycle_us,
    in_uml_guest,
    realtime_timing,
)
from pm3r_hil.run.records import RunConfig, RunError
from pm3r_hil.run.runner import realtime_of

PARAMS = DEFAULT_MACHINE


def test_1khz_native_by_hand() -> None:
    # T = 1 ms, jitter 3 ms: lead max(2 T, T + 3 ms) = 4 ms (<= 6 T = 6 ms); watchdog
    # 2 T + 3 ms = 5 ms; group stop (3 ms + T) / T = 4 periods.
    rt = realtime_timing(1000.0, 100, 3.0)
    assert (rt.lead_ms, rt.watchdog_ms, rt.peer_periods) == (4, 5, 4)
    assert rt.lead_us == 4000


def test_vm_100hz_by_hand() -> None:
    # T = 10 ms, jitter 40 ms, cycle 1 ms: lead 50 ms, up to the wire's 4 ms step 52 ms
    # (<= 60 ms), watchdog 60 ms, group stop 5.
    rt = realtime_timing(100.0, 1000, 40.0)
    assert (rt.lead_ms, rt.watchdog_ms, rt.peer_periods) == (52, 60, 5)
    assert rt.drive_args() == ("--cycle-rate", "1000", "--peer-timeout-periods", "5")


def test_slow_rate_keeps_two_periods_of_lead() -> None:
    # 10 Hz, no jitter: lead 2 T = 200 ms, watchdog 2 T = 200 ms.
    rt = realtime_timing(10.0, 100, 0.0)
    assert (rt.lead_ms, rt.watchdog_ms, rt.peer_periods) == (200, 200, 3)


def test_lead_rounded_up_to_whole_cycles() -> None:
    # T = 3333.3 us, 2 ms cycles, jitter 0: lead 2 T = 6667 us -> 7 ms, not whole cycles ->
    # 8 ms (<= 6 T = 20 ms).
    rt = realtime_timing(300.0, 2000, 0.0)
    assert rt.lead_ms == 8


@pytest.mark.parametrize(
    ("rate", "cycle", "jitter", "reason"),
    [
        # 1 kHz, 40 ms late: lead T + 40 ms = 41 ms, in 4 ms steps 44 ms > 30 T = 30 ms.
        (1000.0, 1000, 40.0, "the drives buffer 32 setpoints"),
        # 1 kHz, 28 ms late: lead 29 ms -> 32 ms > 30 ms.
        (1000.0, 1000, 28.0, "the lead can be at most 30 periods"),
        # More setpoints than control cycles.
        (2000.0, 1000, 0.0, "more than one per control cycle"),
        # A 0.1 Hz stream would need a lead of 20 s.
        (0.1, 100, 0.0, "above the drives' 1020 ms"),
        # A cycle the whole-ms lead cannot be made of.
        (100.0, 300, 3.0, "the cycle must divide 4 ms"),
        (0.0, 100, 3.0, "expected a positive number"),
        (float("nan"), 100, 3.0, "expected a positive number"),
        (100.0, 100, -1.0, "expected a number >= 0"),
    ],
)
def test_refusals_say_why(rate: float, cycle: int, jitter: float, reason: str) -> None:
    with pytest.raises(TimingError, match=reason):
        realtime_timing(rate, cycle, jitter)


def test_every_accepted_timing_fits_the_drive() -> None:
    # Invariants over a sweep: the lead fits the buffer and covers the jitter, whole ms and
    # whole cycles; the watchdog covers two steps and the jitter, at least two cycles.
    accepted = 0
    for cycle in (100, 500, 1000):
        for jitter in (0.0, 3.0, 10.0, 40.0):
            for rate in (5.0, 20.0, 50.0, 100.0, 125.0, 200.0, 500.0, 1000.0, 2000.0):
                try:
                    rt = realtime_timing(rate, cycle, jitter)
                except TimingError:
                    continue
                accepted += 1
                period = 1e6 / rate
                assert rt.lead_us <= (DRIVE_KNOTS - 2) * period + 1e-6
                assert rt.lead_us >= period + jitter * 1000.0 - 1e-6
                assert rt.lead_us % cycle == 0
                assert rt.lead_ms % 4 == 0
                assert rt.watchdog_ms * 1000 >= 2 * period + jitter * 1000.0 - 1e-6
                assert rt.watchdog_ms * 1000 >= 2 * cycle
                assert rt.peer_periods * period >= jitter * 1000.0 + period - 1e-6
    assert accepted > 20


def test_the_refusals_rate_is_served_and_below_the_refused_one() -> None:
    # The rate a refusal names is lower than the refused one and accepted with the same cycle
    # and jitter (the 4 ms steps once made it contradict itself: "8 ms ... at most about
    # 1000 Hz", refusing 1000 Hz).
    for cycle, jitter, rate in ((1000, 40.0, 1000.0), (1000, 28.0, 1000.0), (100, 300.0, 200.0)):
        with pytest.raises(TimingError) as exc:
            realtime_timing(rate, cycle, jitter)
        named = float(str(exc.value).rsplit(": ", 1)[1].removesuffix(" Hz"))
        assert named < rate
        realtime_timing(named, cycle, jitter)


def test_the_drive_buffer_depth_is_the_headers() -> None:
    header = Path(__file__).parents[2] / "firmware/include/pm3r/pm3r_drive.h"
    m = re.search(r"^#define PM3R_DRIVE_KNOTS (\d+)u$", header.read_text(), re.MULTILINE)
    assert m is not None
    assert int(m.group(1)) == DRIVE_KNOTS


def test_the_encoder_hold_bound_is_the_headers() -> None:
    header = Path(__file__).parents[2] / "firmware/include/pm3r/pm3r_drive.h"
    m = re.search(r"^#define PM3R_DRIVE_ENCODER_HOLD_MAX (\d+)u$", header.read_text(), re.MULTILINE)
    assert m is not None
    assert int(m.group(1)) == ENCODER_HOLD_MAX


def test_the_encoder_hold_is_the_jitter_in_cycles() -> None:
    # By hand: 20 ms at 1 ms cycles is 20 cycles; 3 ms at 100 us, 30; 2.5 ms at 1 ms, 3 (a
    # part cycle is a whole one); 20 ms at 100 us would be 200, held to the drives' 100.
    assert realtime_timing(1000.0, 1000, 20.0).encoder_hold_cycles == 20
    assert realtime_timing(1000.0, 100, 3.0).encoder_hold_cycles == 30
    assert realtime_timing(100.0, 1000, 2.5).encoder_hold_cycles == 3
    assert realtime_timing(100.0, 100, 20.0).encoder_hold_cycles == ENCODER_HOLD_MAX


def test_1khz_in_the_guest_by_hand() -> None:
    # The guest: 1 ms cycles, 20 ms late at most. T = 1 ms: lead T + 20 ms = 21 ms -> 24 ms
    # (<= 30 T); watchdog 2 T + 20 ms = 22 ms; group stop (20 + 1) / 1 = 21 periods.
    rt = default_timing(1000.0, vm=True)
    assert (rt.cycle_us, rt.lead_ms, rt.watchdog_ms, rt.peer_periods) == (1000, 24, 22, 21)


def test_a_uml_kernel_is_a_guest(tmp_path: Path) -> None:
    uml = tmp_path / "uml"
    uml.write_text("processor\t: 0\nvendor_id\t: User Mode Linux\nmodel name\t: UML\n")
    other = tmp_path / "other"
    other.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\n")
    assert in_uml_guest(str(uml))
    assert not in_uml_guest(str(other))
    assert not in_uml_guest(str(tmp_path / "none"))


def test_defaults_by_place() -> None:
    assert default_timing(1000.0, vm=False).jitter_ms == JITTER_MS_NATIVE
    assert default_timing(1000.0, vm=False).cycle_us == 100
    assert default_timing(10.0, vm=True).jitter_ms == JITTER_MS_VM
    assert default_timing(10.0, vm=True).cycle_us == 1000
    assert default_timing(50.0, vm=True, jitter_ms=10.0).jitter_ms == 10.0


def _cfg(rate: float, jitter: float | None = None) -> RunConfig:
    return RunConfig(
        trajectory="coning", params=PARAMS, rate_hz=rate, timing="realtime", jitter_ms=jitter
    )


def test_runner_refuses_with_the_place_and_reason() -> None:
    # 2 kHz in the guest: a 500 us cycle serves the rate, but 20 ms of lateness needs a lead
    # of 24 ms, more than the 30 periods (15 ms) the buffer holds.
    with pytest.raises(RunError, match=r"in the guest: rate 2000 Hz: the drives buffer 32"):
        realtime_of(_cfg(2000.0), vm=True)
    with pytest.raises(RunError, match=r"on a native bus: rate 20000 Hz: .* more than one per"):
        realtime_of(_cfg(20000.0), vm=False)
    with pytest.raises(RunError, match=r"in the guest: rate 1000 Hz: the drives buffer"):
        realtime_of(_cfg(1000.0, jitter=40.0), vm=True)
    assert realtime_of(_cfg(1000.0), vm=False).lead_ms == 4
    # 500 Hz on the guest's 1 ms cycle, 1 ms late at most: lead max(2 T, T + 1 ms) = 4 ms.
    assert realtime_of(_cfg(500.0, jitter=1.0), vm=True).lead_ms == 4


@pytest.mark.parametrize(
    ("rate", "cycle"),
    [
        # By hand: the guest's 1 ms up to 1 kHz; faster, the slowest whole-us cycle dividing
        # the period and 4 ms (2.5 kHz: 400 us; 2 kHz: 500; 5 kHz: 200); 3 kHz has no
        # whole-us period, so the drives' own 100 us.
        (10.0, 1000),
        (1000.0, 1000),
        (2000.0, 500),
        (2500.0, 400),
        (5000.0, 200),
        (3000.0, 100),
    ],
)
def test_the_guest_cycle_and_its_reason(rate: float, cycle: int) -> None:
    got, why = guest_cycle_us(rate)
    assert got == cycle
    assert why.startswith("in the guest: its one CPU carries three drives")
    assert f"{rate:g} Hz" in why


def test_guest_drives_do_not_time_their_steps() -> None:
    # In the guest a clock read is a system call (about 30 us), so the drives report no
    # compute_ns there; natively they do.
    assert default_timing(1000.0, vm=True).drive_args()[-1] == "--no-timing"
    assert "--no-timing" not in default_timing(1000.0, vm=False).drive_args()


def test_the_cycle_reason_is_printed() -> None:
    rt = default_timing(1000.0, vm=True)
    assert "cycle 1000 us (in the guest: its one CPU carries three drives" in rt.describe()
    assert "cycle 100 us (the drives' own)" in default_timing(1000.0, vm=False).describe()
    # 2.5 kHz compact in the guest with 11 ms allowed: the lead is 12 ms, 30 periods, all the
    # buffer holds, on a 400 us cycle.
    rt = default_timing(2500.0, vm=True, jitter_ms=11.0)
    assert (rt.cycle_us, rt.lead_ms) == (400, 12)


def test_started_drives_get_the_cycle_and_group_stop(tmp_path: Path) -> None:
    cfg = _cfg(100.0, jitter=40.0)
    procs = runner.DriveProcesses(
        records.DriveLaunch(Path("/bin/true"), ("--no-timing",)), cfg, tmp_path
    )
    procs.realtime = realtime_of(cfg, vm=True)
    argv = procs.argv(2)
    i = argv.index("--cycle-rate")
    assert argv[i + 1] == "1000"
    assert argv[argv.index("--peer-timeout-periods") + 1] == "5"
    assert argv[-1] == "--no-timing"  # extra arguments last: they win


def test_set_mode_frame_carries_the_timing() -> None:
    proto = Protocol()
    msg = proto.set_mode_frame(3, 9, False, (60, 52))
    decoded = proto.command[3].decode(bytes(msg.data), decode_choices=False)
    assert isinstance(decoded, dict)
    assert decoded["command"] == int(Command.SET_MODE)
    assert decoded["watchdog_ms"] == 60
    assert decoded["lead_ms"] == 52
    assert msg.arbitration_id == 0x023


def _record(
    timing: records.Timing, statuses: dict[int, Status], end_fault: bool
) -> records.RunRecord:
    cfg = RunConfig(trajectory="coning", params=PARAMS, timing=timing, nodes=(1,))
    plan = records.Plan(
        config=cfg, time_us=(0, 1000, 2000), frames=(), guard_index=None, guard_status=0
    )
    node = records.NodeRecord(1, status=dict(statuses))
    if end_fault:
        node.faults.append(Fault(1, FaultCode.WATCHDOG, 0, DriveState.ENABLED, 2, 7000, 5000))
    return records.RunRecord(plan=plan, nodes={1: node}, sent=3)


def test_stream_end_excuses_only_what_the_end_makes() -> None:
    moved = {"underrun": 40, "refused": 1}
    full = {k: status_record(1, k) for k in range(3)}
    # Real time, every status there and none flagged: the underruns came after the last one;
    # the one refusal is the DISABLE after the end's watchdog fault.
    assert _stream_end_counts(_record("realtime", full, True), 1, moved) == {"underrun", "refused"}
    # Without the end's fault a refusal is a refusal.
    assert _stream_end_counts(_record("realtime", full, False), 1, moved) == {"underrun"}
    # Two refusals are more than the DISABLE.
    assert "refused" not in _stream_end_counts(_record("realtime", full, True), 1, {"refused": 2})
    # An underrun flagged in a status happened mid-stream: nothing excused.
    flagged = {**full, 1: replace(status_record(1, 1), flag_underrun=True)}
    assert _stream_end_counts(_record("realtime", flagged, False), 1, moved) == set()
    # A missing status: nothing excused; lockstep: never.
    assert _stream_end_counts(_record("realtime", {0: full[0]}, True), 1, moved) == set()
    assert _stream_end_counts(_record("lockstep", full, True), 1, moved) == set()
