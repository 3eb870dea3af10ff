"""The HIL suite: the real pm3r-drive programs on a real SocketCAN bus.

It runs where a CAN interface is up: inside the User-mode Linux guest of `make test-hil`, which
boots once for the whole session (pm3r-hil vm), or directly on a machine with native vcan.
Without a bus every test fails with that reason rather than being skipped: this suite exists
only to run on one.

Paths come from the environment `make test-hil` sets: PM3R_DRIVE (the drive program),
PM3R_REF_LIB (the reference library); the DBC and the machine are this tree's.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from pm3r_hil.can.protocol import Command, Fault, Heartbeat, Protocol, Status, Variant
from pm3r_hil.check.checker import Verdict, check, format_table
from pm3r_hil.cli.run import ClosedLoopAnalysis, Prepared, analyse_closed_loop
from pm3r_hil.model.reference import (
    Expected,
    ParamsStruct,
    Reference,
    Setpoint,
    default_library_path,
)
from pm3r_hil.run.exchange import exchange
from pm3r_hil.run.planning import SetpointsEvaluator, expected_at, make_plan
from pm3r_hil.run.realtime import in_uml_guest
from pm3r_hil.run.records import DriveLaunch, NodeRecord, Plan, RunConfig, RunRecord, Timing
from pm3r_hil.run.runner import DriveProcesses, Link, collect_frames, command_all, open_session
from pm3r_hil.testbed.guest import channel_is_can, channel_is_up, in_vm

CHANNEL = os.environ.get("PM3R_HIL_CHANNEL", "vcan0")
TOP = Path(__file__).resolve().parents[2]
PARAMS = TOP / "host" / "params" / "default.json"

#: The 1 kHz real-time runs are not kept in the User-mode Linux guest: its processes run under
#: ptrace, a system call costs 36 to 48 us there, and three drives, the player and the recorder
#: on its one CPU leave statuses up to 25 ms late now and then (docs/protocol.md, "Measured in
#: the guest"). Measured here: the 1 kHz run passed 1 of 4 times, the 1 kHz group stop 4 of 5.
#: They run wherever the bus is native vcan (tests/allowed_skips.txt lists them for CI).
SKIP_REALTIME_IN_GUEST = pytest.mark.skipif(
    in_vm() or in_uml_guest(),
    reason="1 kHz real time is not robust in the User-mode Linux guest (system calls cost "
    "36-48 us under ptrace: 1 of 4 runs passed); it runs on a native vcan bus",
)


def _drive_program() -> Path:
    env = os.environ.get("PM3R_DRIVE")
    return Path(env) if env else TOP / "build" / "drive" / "pm3r-drive"


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    # "trajectory" is every built-in trajectory of the reference library, by its own list.
    if "trajectory" in metafunc.fixturenames:
        lib = default_library_path()
        names = [name for name, _ in Reference(lib).trajectory_names()] if lib.is_file() else []
        metafunc.parametrize("trajectory", names or ["(no reference library)"])


@dataclass
class Run:
    plan: Plan
    expected: Expected
    record: RunRecord
    verdict: Verdict
    closed: ClosedLoopAnalysis | None = None  # closed-loop runs: the figures and the hold

    @property
    def table(self) -> str:
        text = format_table(self.verdict)
        if self.closed is not None:
            text += "\n" + self.closed.table(self.record)
        return text


@dataclass
class Session:
    """A lockstep or real-time session with three started drives, enabled, for scenario tests
    that send their own frames. Frames received are filed in record (runner.store_frame)."""

    link: Link
    record: RunRecord
    drives: DriveProcesses
    protocol: Protocol

    def send(self, frame: can.Message, k: int) -> None:
        """Sends a frame that stands for setpoint index k (statuses are filed under k)."""
        self.link.epoch = k
        self.link.send(frame)
        self.record.sent = max(self.record.sent, k + 1)

    def collect(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        """Files what arrives for that long, or until `until()` holds."""
        collect_frames(self.record, self.link, seconds, until)

    def step(self, frame: can.Message, k: int, timeout_s: float = 5.0) -> dict[int, Status]:
        """Sends setpoint k and waits for every drive's status of it; returns those that came."""
        self.send(frame, k)
        nodes = self.record.nodes.values()
        self.collect(timeout_s, lambda: all(k in n.status for n in nodes))
        return {n.node: n.status[k] for n in nodes if k in n.status}

    def ping(self) -> dict[int, Heartbeat]:
        return command_all(self.record, self.link, Command.PING)

    def faults(self) -> dict[int, list[Fault]]:
        return {n.node: list(n.faults) for n in self.record.nodes.values()}


class Hil:
    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.ref = Reference()
        self.params: ParamsStruct = self.ref.load_params(PARAMS)
        self.protocol = Protocol()
        self.drive = _drive_program()
        if not os.access(self.drive, os.X_OK):
            pytest.fail(f"{self.drive}: no drive program (make drive; make test-hil sets it)")

    def config(
        self,
        trajectory: str,
        variant: Variant,
        rate: float,
        duration: float | None = None,
        timing: Timing = "lockstep",
    ) -> RunConfig:
        return RunConfig(
            trajectory=trajectory,
            params=PARAMS,
            rate_hz=rate,
            duration_s=duration,
            variant=variant,
            timing=timing,
            channel=self.channel,
            step_timeout_s=5.0,
        )

    def run(
        self,
        cfg: RunConfig,
        out_dir: Path,
        drive_args: tuple[str, ...] = (),
        drive_params: Path | None = None,
    ) -> Run:
        """`pm3r-hil run`'s own steps: plan, exchange with started drives, check. The reference
        runs on cfg.params' machine, the drives on drive_params' (default: theirs)."""
        params = self.params if cfg.params == PARAMS else self.ref.load_params(cfg.params)
        plan, expected = make_plan(self.ref, params, self.protocol, cfg)
        out_dir.mkdir(parents=True, exist_ok=True)
        launch = DriveLaunch(self.drive, drive_args, drive_params)
        record = exchange(plan, self.protocol, launch, out_dir, progress=False)

        def reference_at(times: Sequence[float]) -> Expected:
            with self.ref.trajectory(cfg.trajectory) as traj:
                return expected_at(self.ref, params, traj, times, cfg.wrench)

        if cfg.closed_loop is None:
            return Run(plan, expected, record, check(record, expected, reference_at))
        # Closed loop: `pm3r-hil run --closed-loop`'s analysis of the plant's log.
        plant_params = self.ref.load_params(cfg.closed_loop.plant_params)
        prep = Prepared(self.ref, params, self.protocol, plan, expected, plant_params)
        closed = analyse_closed_loop(prep, record)
        setpoints_at = SetpointsEvaluator(self.ref, params, cfg.wrench)
        verdict = check(record, expected, reference_at, closed.dynamics, setpoints_at)
        return Run(plan, expected, record, verdict, closed)

    def coning_frames(self, count: int, rate: float) -> tuple[list[can.Message], Expected]:
        """Setpoints 0..count-1 of coning at `rate`, encoded, and the reference at them."""
        us = [round(k * 1e6 / rate) for k in range(count)]
        with self.ref.trajectory("coning") as traj:
            exp = self.ref.expected(self.params, traj, [u / 1e6 for u in us])
        frames = [self.protocol.setpoint_frame(k, us[k], setpoint_of(exp, k)) for k in range(count)]
        return frames, exp

    @contextmanager
    def session(
        self,
        out_dir: Path,
        variant: Variant = Variant.F32,
        timing: Timing = "lockstep",
        drive_args: tuple[str, ...] = (),
    ) -> Iterator[Session]:
        cfg = RunConfig(
            trajectory="coning", params=PARAMS, variant=variant, timing=timing, channel=self.channel
        )
        plan = Plan(config=cfg, time_us=(), frames=(), guard_index=None, guard_status=0)
        record = RunRecord(plan=plan, nodes={n: NodeRecord(n) for n in cfg.nodes})
        drives = DriveProcesses(DriveLaunch(self.drive, drive_args), cfg, out_dir)
        with can.Bus(interface="socketcan", channel=self.channel, fd=True) as bus:
            link = Link(bus, self.protocol, record.nodes)
            try:
                open_session(record, link, drives, variant)
                yield Session(link, record, drives, self.protocol)
            finally:
                drives.stop()


def setpoint_of(exp: Expected, k: int) -> Setpoint:
    return Setpoint(exp.phi[k], exp.dphi[k], exp.ddphi[k], exp.dddphi[k])


@pytest.fixture(scope="session")
def channel() -> str:
    if not (channel_is_can(CHANNEL) and channel_is_up(CHANNEL)):
        pytest.fail(f"no CAN interface {CHANNEL} up here: run this suite with `make test-hil`")
    return CHANNEL


@pytest.fixture(scope="session")
def hil(channel: str) -> Hil:
    return Hil(channel)
