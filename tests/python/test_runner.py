"""pm3r-hil run's bookkeeping, on python-can's virtual bus against the TEST DOUBLE drive.

The double (drive_double.py) answers from the reference model at the setpoint as decoded, so a
clean run must pass with errors no larger than the protocol's rounding; each injected fault
must fail exactly the rows it concerns. The real drives are checked over real vcan by the HIL
suite (tests/hil, `make test-hil`).
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import numpy as np
import pytest
from drive_double import DriveDouble, Injections

from pm3r_hil.can.candump import read_candump
from pm3r_hil.can.protocol import Profile, Protocol, Wrench
from pm3r_hil.check.goals import TOLERANCES
from pm3r_hil.cli.main import _build_parser
from pm3r_hil.cli.run import _config, conclude, prepare
from pm3r_hil.logs import configure
from pm3r_hil.model.params_layout import ParamsStruct
from pm3r_hil.model.reference import Reference, default_library_path
from pm3r_hil.run.records import RunError
from pm3r_hil.run.runner import execute
from pm3r_hil.testbed.guest import NativeVerdict

LIB = default_library_path()

pytestmark = pytest.mark.skipif(
    not LIB.is_file(), reason=f"{LIB} not built and PM3R_REF_LIB not set (run via make)"
)

_channels = itertools.count()


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return Protocol()


MakeDouble = Callable[..., DriveDouble]


@pytest.fixture
def make_double(
    channel: str, protocol: Protocol, ref: Reference, params: ParamsStruct
) -> MakeDouble:
    """The test double on this test's channel, given its Injections (none: a clean drive)."""

    def make(inj: Injections | None = None) -> DriveDouble:
        return DriveDouble(channel, protocol, ref, params, inj)

    return make


@pytest.fixture(autouse=True)
def _messages_on_stderr() -> None:
    # The tests that call run_command read its errors on stderr, where pm3r-hil's main puts
    # them; here, without main, as it would (else they depend on a test that ran main first).
    configure("pm3r-hil run")


@pytest.fixture
def channel() -> Iterator[str]:
    # A fresh virtual channel per test, so that no frame of one test reaches another.
    yield f"double-{os.getpid()}-{next(_channels)}"


# s: the wait for one setpoint's statuses. Only a lost frame waits it out, so it is generous
# (a loaded machine delays the double's answers), but for the tests that lose frames on purpose,
# which wait LOSS_TIMEOUT_S once a loss (LOSSY: the option that says so, after the default).
STEP_TIMEOUT_S = 5.0
LOSS_TIMEOUT_S = 1.5
LOSSY = ("--step-timeout", f"{LOSS_TIMEOUT_S:g}")


def _run(
    tmp_path: Path,
    channel: str,
    double: DriveDouble,
    *extra: str,
    trajectory: str = "coning",
    duration: str = "0.1",
) -> tuple[int, dict[str, object]]:
    argv = ["run", "--attach", "--quiet", "--no-plots", "--trajectory", trajectory]
    argv += ["--rate", "200", "--duration", duration, "--out", str(tmp_path / "out")]
    argv += ["--step-timeout", f"{STEP_TIMEOUT_S:g}", *extra]
    args = _build_parser().parse_args(argv)
    # `pm3r-hil run`'s own steps, with python-can's virtual bus in place of SocketCAN.
    prep = prepare(_config(args))
    (tmp_path / "out").mkdir(parents=True)
    with double, can.Bus(interface="virtual", channel=channel) as bus:
        record = execute(prep.plan, prep.protocol, bus, None, progress=False)
    status = conclude(args, prep, record, tmp_path / "out")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert isinstance(report, dict)
    return status, report


def _rows(report: dict[str, object]) -> dict[tuple[str, str], dict[str, object]]:
    rows = report["rows"]
    assert isinstance(rows, list)
    return {(str(r["drive"]), str(r["check"])): r for r in rows}


def test_clean_run_passes_within_the_protocol_rounding(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    status, report = _run(tmp_path, channel, make_double())
    assert status == 0
    assert report["passed"] is True
    rows = _rows(report)
    for node in "123":
        # The double's only error is rounding: the setpoint's (phi LSB 2^-31 rad times
        # dq/dphi <= 0.12 m/rad, three components, half an LSB each: 8.5e-11 m) plus q's own
        # half LSB (2^-32 m = 2.3e-10 m), so 3.2e-10 m at most; far inside 1e-7.
        q = rows[(node, "q")]
        assert isinstance(q["worst"], float)
        assert q["worst"] <= 3.2e-10
        assert rows[(node, "statuses")]["detail"] == "21/21 received"
        assert rows[(node, "counters")]["passed"] is True
    setpoints = report["setpoints"]
    assert isinstance(setpoints, dict)
    assert setpoints["sent"] == 21  # 0.1 s at 200 Hz: floor(20) + 1


def test_a_drive_off_by_more_than_the_tolerance_fails_that_row_only(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    inj = Injections(q_offset={2: 2e-7})  # twice the float tolerance of 1e-7 m
    status, report = _run(tmp_path, channel, make_double(inj))
    assert status == 1
    failed = {key for key, row in _rows(report).items() if not row["passed"]}
    assert failed == {("2", "q")}
    worst = _rows(report)[("2", "q")]["worst"]
    assert isinstance(worst, float)
    assert worst == pytest.approx(2e-7, abs=1e-9)


def test_a_lost_status_is_a_timeout(tmp_path: Path, channel: str, make_double: MakeDouble) -> None:
    inj = Injections(drop_status={3: {7}})
    status, report = _run(tmp_path, channel, make_double(inj), *LOSSY)
    assert status == 1
    rows = _rows(report)
    detail = str(rows[("3", "statuses")]["detail"])
    assert rows[("3", "statuses")]["passed"] is False
    assert "timeout: no status for setpoint 7" in detail
    setpoints = report["setpoints"]
    assert isinstance(setpoints, dict)
    assert setpoints["timeout_at"] == 7
    assert setpoints["sent"] == 8  # the stream stops at the timeout


def test_an_unexpected_fault_fails_and_stops_the_stream(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    inj = Injections(fault_at={1: 5})
    status, report = _run(tmp_path, channel, make_double(inj))
    assert status == 1
    rows = _rows(report)
    assert rows[("1", "faults")]["passed"] is False
    assert "CORE (pm3r_status -7) at seq 5" in str(rows[("1", "faults")]["detail"])
    assert rows[("2", "faults")]["passed"] is True
    setpoints = report["setpoints"]
    assert isinstance(setpoints, dict)
    assert setpoints["stopped_by_fault_at"] == 5


def test_the_guard_trip_the_reference_predicts_passes(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    # singularity_approach: the reference's guard refuses a sample before the end (README);
    # the double refuses the same one (it uses the reference's verdict), so the run passes
    # and stops there.
    status, report = _run(
        tmp_path,
        channel,
        make_double(),
        trajectory="singularity_approach",
        duration="2",
    )
    setpoints = report["setpoints"]
    assert isinstance(setpoints, dict)
    guard = setpoints["guard_index"]
    assert isinstance(guard, int)
    assert 0 < guard < 400
    assert setpoints["guard_status"] == -7  # the direct singularity
    assert setpoints["sent"] == guard + 1
    assert status == 0, json.dumps(report["rows"], indent=1)


def test_a_guard_trip_one_setpoint_early_fails(
    tmp_path: Path, channel: str, ref: Reference, params: ParamsStruct, make_double: MakeDouble
) -> None:
    with ref.trajectory("singularity_approach") as traj:
        exp = ref.expected(params, traj, [k / 200 for k in range(401)])
    guard = int(next(k for k in range(401) if exp.guard[k] != 0))
    inj = Injections(fault_at={2: guard - 1})
    status, report = _run(
        tmp_path,
        channel,
        make_double(inj),
        trajectory="singularity_approach",
        duration="2",
    )
    assert status == 1
    assert _rows(report)[("2", "faults")]["passed"] is False


def test_canonical_logs_of_two_runs_are_identical_and_readable(
    tmp_path: Path, protocol: Protocol, ref: Reference, params: ParamsStruct
) -> None:
    logs = []
    for k in range(2):
        ch = f"double-{os.getpid()}-twice-{k}"
        status, _ = _run(tmp_path / str(k), ch, DriveDouble(ch, protocol, ref, params))
        assert status == 0
        logs.append(tmp_path / str(k) / "out" / "bus-canonical.log")
    assert logs[0].read_bytes() == logs[1].read_bytes()
    frames = read_candump(logs[0])
    # 21 setpoints and 63 statuses, plus the commands and heartbeats around them.
    ids = [f.arbitration_id for f in frames]
    assert ids.count(0x080) == 21
    assert sum(ids.count(0x100 + n) for n in (1, 2, 3)) == 63
    assert all(f.is_fd and len(f.data) in (8, 32, 48, 64) for f in frames)
    capture = read_candump(tmp_path / "0" / "out" / "bus.log")
    assert sorted(bytes(f.data) for f in capture) == sorted(bytes(f.data) for f in frames)
    log2asc = shutil.which("log2asc")
    if log2asc is not None:
        # can-utils reads it too: its converter to Vector ASC, read back by python-can.
        asc = tmp_path / "bus.asc"
        with asc.open("w") as f:
            subprocess.run([log2asc, "-I", str(logs[0]), "vcan0"], stdout=f, check=True, timeout=30)
        assert len(list(can.ASCReader(str(asc)))) == len(frames)


def test_no_bus_and_no_vm_says_what_to_install(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from pm3r_hil.cli import run  # noqa: PLC0415

    monkeypatch.setattr(
        run,
        "provision_native",
        lambda ch: NativeVerdict(False, False, "this kernel has no vcan"),
    )
    monkeypatch.setattr(
        run, "find_vm", lambda: (None, ["linux.uml: apt-get install user-mode-linux"])
    )
    drive = tmp_path / "pm3r-drive"
    drive.write_text("#!/bin/sh\n")
    drive.chmod(0o755)
    args = _build_parser().parse_args(
        ["run", "--duration", "0.01", "--drive", str(drive), "--out", str(tmp_path / "out")]
    )
    assert run.run_command(args) == 3
    err = capsys.readouterr().err
    assert "this kernel has no vcan" in err
    assert "apt-get install user-mode-linux" in err
    assert "tools/ensure-deps.sh apt hil" in err
    assert "sudo ip link add dev vcan0 type vcan" in err
    assert not (tmp_path / "out" / "report.json").exists()


# --- The external wrench, the torque decomposition, the benchmark's report fields -----------

# A wrench that loads every chain: 20 N down at 5 cm from O' along u, and 0.5 N*m about z.
WRENCH_ARGS = ("--force", "0,0,-20", "--point", "0.05,0,0", "--moment", "0,0,0.5")


def test_a_wrench_changes_the_expected_torque_and_a_drive_with_it_passes(
    tmp_path: Path, channel: str, ref: Reference, params: ParamsStruct, make_double: MakeDouble
) -> None:
    # The reference with and without the wrench at the run's own times (0.1 s at 200 Hz):
    # the wrench's torque must dwarf the tau tolerance (1e-4 of the peak), or a drive ignoring
    # it could pass. 20 N at a 0.05 m arm is 1 N*m about the base frame, through the
    # struts' leverage (README: dtau/dforce up to 0.019 N*m/N at 0.5 m) hundreds of uN*m.
    times = [k / 200 for k in range(21)]
    wrench = Wrench(force=(0.0, 0.0, -20.0), point=(0.05, 0.0, 0.0), moment=(0.0, 0.0, 0.5))
    with ref.trajectory("coning") as traj:
        bare = ref.expected(params, traj, times)
        loaded = ref.expected(params, traj, times, wrench=wrench)
    tolerance = TOLERANCES["f32"].tau_rel * float(np.max(np.abs(loaded.tau)))
    assert float(np.max(np.abs(loaded.tau - bare.tau))) > 100.0 * tolerance
    # The wrench moves no kinematic quantity.
    assert np.array_equal(loaded.q, bare.q) and np.array_equal(loaded.qdd, bare.qdd)
    status, report = _run(tmp_path, channel, make_double(), *WRENCH_ARGS)
    assert status == 0, json.dumps(report["rows"], indent=1)
    config = report["config"]
    assert isinstance(config, dict)
    assert config["wrench"] == {
        "force": [0.0, 0.0, -20.0],
        "point": [0.05, 0.0, 0.0],
        "moment": [0.0, 0.0, 0.5],
    }
    # The Wrench frame went out once, before the first setpoint.
    ids = [f.arbitration_id for f in read_candump(tmp_path / "out" / "bus.log")]
    assert ids.count(0x081) == 1
    assert ids.index(0x081) < ids.index(0x080)


def test_a_drive_ignoring_the_wrench_fails_on_tau_only(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    inj = Injections(ignore_wrench={2})
    double = make_double(inj)
    status, report = _run(tmp_path, channel, double, *WRENCH_ARGS)
    assert status == 1
    failed = {key for key, row in _rows(report).items() if not row["passed"]}
    assert failed == {("2", "tau")}


def test_attached_drives_have_a_stale_wrench_cleared(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    # A double still holding an earlier run's wrench (as a drive keeps one in any state): a
    # run without one must clear it (an all-zero Wrench frame), else tau would fail by the
    # wrench's torque (the test above: hundreds of tolerances).
    double = make_double()
    double.wrench = {"force": (0.0, 0.0, -20.0), "point": (0.05, 0.0, 0.0)}
    status, report = _run(tmp_path, channel, double)
    assert status == 0, json.dumps(report["rows"], indent=1)
    frames = read_candump(tmp_path / "out" / "bus.log")
    wrenches = [f for f in frames if f.arbitration_id == 0x081]
    assert len(wrenches) == 1 and not any(wrenches[0].data)


def test_a_wrench_beyond_the_machine_limits_is_refused_before_the_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # default.json: force_max 5000 N. Nothing is written, nothing is sent.
    args = _build_parser().parse_args(
        ["run", "--attach", "--force", "0,6000,0", "--out", str(tmp_path / "out")]
    )
    from pm3r_hil.cli import run  # noqa: PLC0415

    assert run.run_command(args) == 3
    assert "force_y = 6000 N is beyond the machine's limit of 5000 N" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_bad_wrench_syntax_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _build_parser().parse_args(["run", "--moment", "1,2"])
    assert exc.value.code == 2
    assert "want three numbers X,Y,Z, got '1,2'" in capsys.readouterr().err


def test_decomposition_with_a_wrench_passes_on_every_part(
    tmp_path: Path, channel: str, ref: Reference, params: ParamsStruct, make_double: MakeDouble
) -> None:
    double = make_double()
    status, report = _run(tmp_path, channel, double, "--decomp", *WRENCH_ARGS)
    assert status == 0, json.dumps(report["rows"], indent=1)
    rows = _rows(report)
    parts = ("acc", "vel", "grav", "ext", "platform", "strut", "slider", "screw", "rotor")
    for node in "123":
        tau_tol = rows[(node, "tau")]["tolerance"]
        for part in parts:
            row = rows[(node, f"tau_{part}")]
            assert row["passed"] is True
            assert row["tolerance"] == tau_tol  # the tau tolerance, as the brief of the check
            # Only the protocol's rounding: half an LSB of 2^-27 N*m, 3.7e-9 N*m.
            assert isinstance(row["worst"], float) and row["worst"] <= 3.8e-9
        assert rows[(node, "decomps")]["detail"] == "21/21 received"
    # The ext part is the wrench's torque, not zero (else the check of it would be empty).
    with ref.trajectory("coning") as traj:
        exp = ref.expected(
            params,
            traj,
            [k / 200 for k in range(21)],
            wrench=Wrench((0.0, 0.0, -20.0), (0.05, 0.0, 0.0), (0.0, 0.0, 0.5)),
        )
    tol = rows[("1", "tau")]["tolerance"]
    assert isinstance(tol, float)
    assert float(np.min(np.abs(exp.tau_cause[:, 3, :]))) > 100.0 * tol
    # And the reference's parts are what the check assumes (docs/model.md): the causes sum to tau,
    # the bodies (their last row the external one, the same as the ext cause) too.
    assert np.allclose(exp.tau_cause.sum(axis=1), exp.tau, rtol=0.0, atol=1e-12)
    assert np.allclose(exp.tau_body.sum(axis=1), exp.tau, rtol=0.0, atol=1e-12)
    assert np.array_equal(exp.tau_body[:, 5, :], exp.tau_cause[:, 3, :])
    assert report["frames_lost"] == 0


@pytest.mark.parametrize(
    ("inj", "expected"),
    [
        # 1e-4 N*m on drive 1's strut part: coning's peak torque is far below 1 N*m, so the
        # tolerance (1e-4 of it) is far below the offset.
        (Injections(decomp_offset={1: ("strut", 1e-4)}), (("1", "tau_strut"), None, 0)),
        (
            Injections(drop_decomp={3: {4, 9}}),
            (("3", "decomps"), "19/21 received; 2 missing (setpoint 4, 9)", 2),
        ),
    ],
    ids=["wrong part fails that row only", "lost decomposition fails and counts as lost"],
)
def test_a_bad_decomposition_fails_its_row(
    tmp_path: Path,
    channel: str,
    make_double: MakeDouble,
    inj: Injections,
    expected: tuple[tuple[str, str], str | None, int],
) -> None:
    """The failed row (drive, check), its detail (None: the worst error is the offset) and
    the frames lost."""
    failed_row, detail, lost = expected
    lossy = LOSSY if lost else ()
    status, report = _run(tmp_path, channel, make_double(inj), "--decomp", *lossy)
    assert status == 1
    rows = _rows(report)
    assert {key for key, row in rows.items() if not row["passed"]} == {failed_row}
    if detail is None:
        assert rows[failed_row]["worst"] == pytest.approx(1e-4, abs=1e-8)
    else:
        assert rows[failed_row]["detail"] == detail
    assert report["frames_lost"] == lost


def test_report_carries_latency_frames_lost_and_where_the_bus_was(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    status, report = _run(tmp_path, channel, make_double())
    assert status == 0
    latency = report["latency_s"]
    assert isinstance(latency, dict)
    # One round trip per setpoint (21), each under the step timeout or it would have been a
    # timeout; percentiles ordered.
    assert latency["count"] == 21
    assert 0.0 < latency["p50"] <= latency["p99"] <= latency["max"] < STEP_TIMEOUT_S
    assert report["frames_lost"] == 0
    assert report["in_vm"] is False  # python-can's virtual bus, in this process


def test_frames_lost_counts_the_missing_statuses(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    # Drive 1 drops setpoint 3's status: the stream stops there (timeout), so of 4 setpoints
    # sent x 3 drives, exactly one status is missing.
    inj = Injections(drop_status={1: {3}})
    status, report = _run(tmp_path, channel, make_double(inj), *LOSSY)
    assert status == 1
    setpoints = report["setpoints"]
    assert isinstance(setpoints, dict) and setpoints["sent"] == 4
    assert report["frames_lost"] == 1


def test_the_compact_profile_checks_what_the_compact_frames_carry(
    tmp_path: Path, channel: str, make_double: MakeDouble
) -> None:
    """--profile compact: SetpointCompact out, Compact_N back, a full status every 5 setpoints;
    a clean double passes (the motor angle's 2^-20 rad is 7.6e-10 m of travel at a 5 mm lead,
    its half LSB far inside 1e-7 m) and a drive 2e-7 m off fails its q row only."""
    extra = ("--profile", "compact", "--full-status-every", "5")
    status, report = _run(tmp_path / "clean", channel, make_double(), *extra)
    assert status == 0, report
    rows = _rows(report)
    for node in "123":
        assert rows[(node, "statuses")]["detail"] == "21/21 received (5 full)"
        q = rows[(node, "q")]
        assert isinstance(q["worst"], float)
        assert q["worst"] <= 3.2e-10 + 2.0**-21 * 0.005 / (2.0 * np.pi)
    inj = Injections(q_offset={3: 2e-7})
    status, report = _run(tmp_path / "off", channel, make_double(inj), *extra)
    assert status == 1
    failed = {key for key, row in _rows(report).items() if not row["passed"]}
    assert failed == {("3", "q")}


def test_the_compact_profile_streams_at_2500_hz_on_an_asymmetric_machine(
    tmp_path: Path, channel: str, protocol: Protocol, ref: Reference
) -> None:
    """The compact profile's design rate (2.5 kHz: 400 us steps, the interpolation's h) in
    lockstep, on host/params/asymmetric.json (unequal chains and leads): 51 setpoints, every
    one answered, the checks passed against the reference at the decoded setpoints."""
    machine = Path(__file__).resolve().parents[2] / "host" / "params" / "asymmetric.json"
    double = DriveDouble(channel, protocol, ref, ref.load_params(machine))
    extra = ("--profile", "compact", "--full-status-every", "10", "--rate", "2500")
    status, report = _run(
        tmp_path, channel, double, *extra, "--params", str(machine), duration="0.02"
    )
    assert status == 0, report
    rows = _rows(report)
    for node in "123":
        assert rows[(node, "statuses")]["detail"] == "51/51 received (6 full)"
        assert rows[(node, "qd")]["passed"] is True


def test_the_compact_profile_is_open_loop_only(tmp_path: Path) -> None:
    argv = ["run", "--attach", "--quiet", "--trajectory", "coning", "--closed-loop"]
    argv += ["--profile", "compact", "--out", str(tmp_path)]
    with pytest.raises(RunError, match="open loop only"):
        prepare(_config(_build_parser().parse_args(argv)))


def test_the_compact_profile_runs_in_real_time_too(tmp_path: Path) -> None:
    argv = ["run", "--attach", "--quiet", "--trajectory", "coning", "--realtime"]
    argv += ["--profile", "compact", "--rate", "2500", "--out", str(tmp_path)]
    cfg = _config(_build_parser().parse_args(argv))
    assert (cfg.timing, cfg.profile, cfg.rate_hz) == ("realtime", Profile.COMPACT, 2500.0)
