"""`python -m pm3r_hil.faults.scenarios`: the fault scenarios over vcan (`make faults`).

Each scenario starts three real pm3r-drive programs (float core, lockstep, so that every outcome
is decided on the stream's time and is exactly repeatable) on the drive-side interface, the
relay of pm3r_hil.faults.injector between it and the host-side interface, and streams coning at 1
kHz from the host side with the bridge's own Link (pm3r_hil.run.runner). What each scenario must do
is written in SCENARIOS (and, with the reasons, in docs/safety.md) before it is run; its checks
compare that with what came back and print one row: scenario, expected, observed, verdict.

Nothing lost: for every drive, the setpoint frames that reached it (sent, minus those the relay
dropped or could not deliver, plus the copies it made) equal the statuses it sent (received by
the bridge, or dropped on the way back by the relay) plus the setpoints it refused and counted
(cnt_refused, cnt_bad_range, cnt_bad_length). Every setpoint the bridge got no status for is
in its `lost` list with the reason found.

Exit status: 0 every scenario survived, 1 one or more did not, 2 bad command line, 3 the runs
could not be made (no bus, no drive program).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, TextIO

import can

from pm3r_hil.can.protocol import (
    Command,
    DriveState,
    FaultCode,
    Heartbeat,
    Protocol,
    Variant,
    package_data,
)
from pm3r_hil.check.goals import TOLERANCES as GOAL_TOLERANCES
from pm3r_hil.faults.injector import (
    SETPOINT_PHI_X_BIT,
    Direction,
    FaultPlan,
    Relay,
    babble,
)
from pm3r_hil.locations import LocationError, default_drive_path
from pm3r_hil.logs import add_verbosity_options, configure
from pm3r_hil.model.reference import Expected, ParamsStruct, Reference, Setpoint
from pm3r_hil.run import records, runner
from pm3r_hil.run.records import RunError
from pm3r_hil.run.runner import Link, close_session, collect_frames, command_all, open_session
from pm3r_hil.testbed.guest import in_vm

log = logging.getLogger(__name__)
PARAMS: Final = package_data("default.json")
RATE_HZ: Final = 1000.0  # setpoints per second: a period of 1 ms
COUNT: Final = 40  # setpoints per scenario (40 ms of coning)
WATCHDOG_US: Final = 5000  # the drives' default (--watchdog-ms 5)
PEER_PERIODS: Final = 3  # the drives' default group-stop silence (--peer-timeout-periods)
# Seconds the bridge waits for a setpoint's statuses before it reports them lost and goes on
# (the VM's round trip through the relay is tens of ms at worst; a status that comes later is
# still filed under its setpoint, and the closing PING is a barrier behind all of them).
WAIT_S: Final = 0.5
# Float core tolerances (pm3r-hil run's, from pm3r_hil/data/goals.toml: q in m, tau of the run's
# peak torque).
Q_TOL_M: Final = GOAL_TOLERANCES["f32"].q_abs_m
TAU_TOL_REL: Final = GOAL_TOLERANCES["f32"].tau_rel
EXIT_FAILED: Final = 1
EXIT_CANNOT_RUN: Final = 3


@dataclass
class Outcome:
    name: str
    expected: str
    observed: str = ""
    survived: bool = False
    checks: list[tuple[str, bool]] = field(default_factory=list)
    seconds: float = 0.0
    events: dict[str, int] = field(default_factory=dict)
    lost: dict[int, dict[int, str]] = field(default_factory=dict)  # node: {setpoint: why}
    error: str | None = None

    def check(self, what: str, ok: bool) -> bool:
        self.checks.append((what, bool(ok)))
        return bool(ok)

    def conclude(self, observed: str) -> None:
        self.observed = observed
        self.survived = self.error is None and all(ok for _, ok in self.checks)

    def as_json(self) -> dict[str, object]:
        return {
            "scenario": self.name,
            "expected": self.expected,
            "observed": self.observed,
            "verdict": "survived" if self.survived else "FAILED",
            "checks": [{"check": c, "ok": ok} for c, ok in self.checks],
            "seconds": round(self.seconds, 2),
            "injected": self.events,
            "lost": {str(n): {str(k): why for k, why in v.items()} for n, v in self.lost.items()},
            "error": self.error,
        }


@dataclass(frozen=True)
class Context:
    ref: Reference
    params: ParamsStruct
    protocol: Protocol
    drive: Path
    host_channel: str
    drive_channel: str
    out: Path


class Bench:
    """One scenario's set-up: three drives on the drive side, the relay, the bridge's Link on
    the host side; opened (drives enabled) on entry, stopped on exit."""

    def __init__(self, ctx: Context, name: str, extra_frames: int = 0) -> None:
        self.ctx = ctx
        self.dir = ctx.out / name
        self.dir.mkdir(parents=True, exist_ok=True)
        us = [round(k * 1e6 / RATE_HZ) for k in range(COUNT)]
        with ctx.ref.trajectory("coning") as traj:
            self.exp: Expected = ctx.ref.expected(ctx.params, traj, [u / 1e6 for u in us])
        # Frames beyond COUNT restart the trajectory's time (a new stream after ENABLE).
        frames = []
        times = []
        for k in range(COUNT + extra_frames):
            j = k % COUNT
            frames.append(ctx.protocol.setpoint_frame(k, us[j], self.setpoint(j)))
            times.append(us[j])
        self.cfg = records.RunConfig(
            trajectory="coning",
            params=PARAMS,
            rate_hz=RATE_HZ,
            variant=Variant.F32,
            timing="lockstep",
            channel=ctx.drive_channel,
        )
        self.plan = records.Plan(
            config=self.cfg,
            time_us=tuple(times),
            frames=tuple(frames),
            guard_index=None,
            guard_status=0,
        )
        self.record = records.RunRecord(
            plan=self.plan, nodes={n: records.NodeRecord(n) for n in self.cfg.nodes}
        )
        self.drives = runner.DriveProcesses(
            records.DriveLaunch(ctx.drive, ("--no-timing",)), self.cfg, self.dir
        )
        self.sent: list[int] = []  # setpoint indices sent after ENABLE, in order, with repeats
        self.answering: set[int] = set(self.cfg.nodes)  # nodes whose statuses are awaited
        # What decides that a drive stopped answering: its statuses from this setpoint index
        # on, and Fault frames beyond these counts (a new stream after a recovery: resume).
        self._since = 0
        self._faults_before = dict.fromkeys(self.cfg.nodes, 0)
        self.after_send: Callable[[int], None] | None = None
        self._buses: list[can.BusABC] = []
        self._extra_logs: list[TextIO] = []
        self.relay: Relay
        self.link: Link
        self.tau_tol = TAU_TOL_REL * float(abs(self.exp.tau).max())

    def setpoint(self, j: int) -> Setpoint:
        e = self.exp
        return Setpoint(e.phi[j], e.dphi[j], e.ddphi[j], e.dddphi[j])

    def bus(self, channel: str) -> can.BusABC:
        b = can.Bus(interface="socketcan", channel=channel, fd=True)
        self._buses.append(b)
        return b

    def __enter__(self) -> Bench:
        try:
            host = self.bus(self.ctx.host_channel)
            self.relay = Relay(
                self.bus(self.ctx.host_channel), self.bus(self.ctx.drive_channel), FaultPlan()
            ).start()
            self.link = Link(host, self.ctx.protocol, self.record.nodes)
            open_session(self.record, self.link, self.drives, Variant.F32)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.drives.stop()
        if hasattr(self, "relay"):
            self.relay.stop()
        for b in self._buses:
            b.shutdown()
        for f in self._extra_logs:
            f.close()
        self._buses.clear()

    # -- the stream ---------------------------------------------------------------------------

    def _note_stops(self) -> None:
        for n in list(self.answering):
            rec = self.record.nodes[n]
            newest = max((k for k in rec.status if k >= self._since), default=None)
            if len(rec.faults) > self._faults_before[n] or (
                newest is not None and rec.status[newest].state != DriveState.ENABLED
            ):
                self.answering.discard(n)

    def resume(self, first: int) -> None:
        """Every drive answering again, for a new stream from setpoint index `first` (after
        CLEAR_FAULT and ENABLE): the faults and statuses before it no longer say it stopped.
        Counting them made stream() wait for no one and send the new stream without lockstep's
        pacing, and the drives then judged each other silent (make faults, drive_restart)."""
        self.answering = set(self.cfg.nodes)
        self._since = first
        self._faults_before = {n: len(rec.faults) for n, rec in self.record.nodes.items()}

    def collect(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        collect_frames(self.record, self.link, seconds, until)

    def stream(self, ks: Iterable[int], together: Iterable[int] = ()) -> None:
        """Sends setpoints ks in order; after each (or after each pair k, k + 1 for k in
        together) waits for the statuses of the drives still answering, at most WAIT_S."""
        order = list(ks)
        pairs = set(together)
        i = 0
        while i < len(order):
            batch = order[i : i + 2] if order[i] in pairs else order[i : i + 1]
            i += len(batch)
            for k in batch:
                self.link.epoch = k
                self.link.send(self.plan.frames[k])
                self.record.sent = max(self.record.sent, k + 1)
                self.sent.append(k)
                if self.after_send is not None:
                    self.after_send(k)
            waiting = [self.record.nodes[n] for n in sorted(self.answering)]

            def answered(w: list[records.NodeRecord] = waiting, b: list[int] = batch) -> bool:
                return all(k in n.status for n in w for k in b)

            self.collect(WAIT_S, answered)
            self._note_stops()

    def finish(self) -> None:
        """The closing PING (every drive's counters; a barrier behind its statuses)."""
        close_session(self.record, self.link)
        self.collect(0.2)

    # -- what came back -----------------------------------------------------------------------

    def delta(self, node: int, counter: str) -> int:
        rec = self.record.nodes[node]
        if rec.final is None or rec.baseline is None:
            return -1
        return int(rec.final.counters[counter]) - int(rec.baseline.counters[counter])

    def values_ok(self, ks: Iterable[int]) -> bool:
        """Each ENABLED status of setpoints ks against the reference at its time."""
        for n, rec in self.record.nodes.items():
            for k in ks:
                s = rec.status.get(k)
                if s is None or s.state != DriveState.ENABLED:
                    continue
                j = k % COUNT
                if abs(s.q - self.exp.q[j, n - 1]) > Q_TOL_M:
                    return False
                if abs(s.tau - self.exp.tau[j, n - 1]) > self.tau_tol:
                    return False
        return True

    def q_error(self, k: int) -> float:
        """Worst |q - q_ref| over the drives at setpoint k (m), NaN without a status."""
        errs = [
            abs(rec.status[k].q - self.exp.q[k % COUNT, n - 1])
            for n, rec in self.record.nodes.items()
            if k in rec.status
        ]
        return max(errs) if errs else float("nan")

    def flags(self) -> dict[str, list[tuple[int, int]]]:
        out: dict[str, list[tuple[int, int]]] = {"seq_gap": [], "saturated": [], "underrun": []}
        for n, rec in self.record.nodes.items():
            for k, s in sorted(rec.status.items()):
                if s.flag_seq_gap:
                    out["seq_gap"].append((n, k))
                if s.flag_saturated:
                    out["saturated"].append((n, k))
                if s.flag_underrun:
                    out["underrun"].append((n, k))
        return out

    def gap_flagged_at(self) -> set[int]:
        """Setpoints every drive flagged with a sequence gap."""
        per = [
            {k for k, s in rec.status.items() if s.flag_seq_gap}
            for rec in self.record.nodes.values()
        ]
        return set.intersection(*per) if per else set()

    def account(self, out: Outcome) -> bool:
        """Nothing lost (the module's rule), per drive; fills out.lost with the reasons."""
        inj = self.relay.injector
        relay_lost = inj.seqs("dropped") | self.relay.stats.lost_setpoints()
        dup = inj.count("duplicated")
        up_dropped = inj.seqs("dropped", Direction.UP)
        frames_in = len(self.sent) - sum(1 for k in self.sent if k in relay_lost) + dup
        ok = True
        for n, rec in self.record.nodes.items():
            answered = set(rec.status)
            back_lost = {k for k in up_dropped if k not in answered}
            counted = sum(self.delta(n, c) for c in ("refused", "bad_range", "bad_length"))
            ok = ok and frames_in == len(answered) + len(back_lost) + counted
            lost: dict[int, str] = {}
            for k in sorted(set(self.sent) - answered):
                if k in inj.seqs("dropped"):
                    lost[k] = "dropped by the relay"
                elif k in self.relay.stats.lost_setpoints():
                    lost[k] = "undeliverable (the drive side down)"
                elif k in back_lost:
                    lost[k] = "its status dropped on the way back"
                else:
                    lost[k] = "refused by the drive (counted)"
            if lost:
                out.lost[n] = lost
        return out.check("nothing lost: frames in = statuses + counted refusals", ok)

    def conclude(self, out: Outcome, observed: str, *, clean: bool = True) -> str:
        """A scenario's closing checks (every frame accounted for; unless clean is False, the
        bridge saw nothing outside the DBC), its events filed; returns observed."""
        self.account(out)
        if clean:
            self.clean_bridge(out)
        out.events = self.events()
        return observed

    def clean_bridge(self, out: Outcome) -> bool:
        problems = [p for rec in self.record.nodes.values() for p in rec.problems]
        return out.check(
            "the bridge saw nothing outside the DBC, no duplicate",
            not self.link.bad_frames and not problems,
        )

    def faults_of(self) -> dict[int, list[tuple[FaultCode, int, int]]]:
        return {
            n: [(f.fault, f.seq, f.detail) for f in rec.faults]
            for n, rec in self.record.nodes.items()
        }

    def events(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for e in self.relay.injector.events:
            key = f"{e.kind} ({e.direction.value})"
            counts[key] = counts.get(key, 0) + 1
        if self.relay.stats.undeliverable:
            counts["undeliverable"] = len(self.relay.stats.undeliverable)
        return counts

    def all_answered(self, ks: Iterable[int]) -> bool:
        return all(k in rec.status for rec in self.record.nodes.values() for k in ks)

    def command(self, nodes: Sequence[int], command: Command) -> dict[int, Heartbeat]:
        """A command to some of the drives; their acknowledgements (those that came)."""
        tokens = {n: self.link.send_command(n, command) for n in nodes}

        def ack(n: int) -> Heartbeat | None:
            beats = self.record.nodes[n].heartbeats
            mine = (h for h in beats if h.token == tokens[n] and h.last_command == command)
            return next(mine, None)

        self.collect(5.0, lambda: all(ack(n) is not None for n in nodes))
        return {n: h for n in nodes if (h := ack(n)) is not None}

    def restart(self, node: int) -> int:
        """SIGKILL to that drive, and the same program started again at once (it boots in
        IDLE); returns how many heartbeats of it there were before."""
        before = len(self.record.nodes[node].heartbeats)
        old = self.drives.procs[node]
        old.kill()
        old.wait(timeout=5.0)
        log = (self.dir / f"drive-{node}-restarted.log").open("w", encoding="utf-8")
        self._extra_logs.append(log)
        self.drives.procs[node] = subprocess.Popen(
            self.drives.argv(node), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        return before


# --- The scenarios ---------------------------------------------------------------------------

Body = Callable[[Context, Outcome], str]


@dataclass(frozen=True)
class Scenario:
    name: str
    expected: str  # written before the run; the checks are this sentence's parts
    body: Body
    fast: bool = False  # also in make test's HIL suite (tests/hil/test_faults.py)


def _drop_one(ctx: Context, out: Outcome) -> str:
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(drop=frozenset({10})))
        b.stream(range(COUNT))
        b.finish()
    others = [k for k in range(COUNT) if k != 10]
    out.check("no status for setpoint 10", not any(10 in r.status for r in b.record.nodes.values()))
    out.check("every other setpoint answered", b.all_answered(others))
    out.check(
        "setpoint 11 flagged seq_gap by every drive, no other flag",
        b.gap_flagged_at() == {11} and len(b.flags()["seq_gap"]) == 3,
    )
    out.check(
        "cnt_seq_gap +1 on every drive", all(b.delta(n, "seq_gap") == 1 for n in b.record.nodes)
    )
    out.check("values within tolerance", b.values_ok(others))
    out.check("no fault", not any(b.faults_of().values()))
    return b.conclude(
        out,
        f"10 lost at the relay, 11 gap-flagged x{len(b.flags()['seq_gap'])}, "
        f"{'no fault' if not any(b.faults_of().values()) else 'FAULT'}",
    )


def _drop_share(ctx: Context, out: Outcome) -> str:
    # One setpoint in ten (seeded), never two in a row: each gap 2 ms, within the 5 ms watchdog.
    import random  # noqa: PLC0415

    rng = random.Random(10)
    drops: set[int] = set()
    while len(drops) < COUNT // 10:
        k = rng.randrange(2, COUNT - 1)
        if not drops & {k - 1, k, k + 1}:
            drops.add(k)
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(drop=frozenset(drops)))
        b.stream(range(COUNT))
        b.finish()
    answered = [k for k in range(COUNT) if k not in drops]
    out.check(
        "the dropped setpoints unanswered, every other answered",
        b.all_answered(answered)
        and not any(k in r.status for r in b.record.nodes.values() for k in drops),
    )
    out.check(
        "the setpoint after each drop gap-flagged", b.gap_flagged_at() == {k + 1 for k in drops}
    )
    out.check(
        "cnt_seq_gap + drops on every drive",
        all(b.delta(n, "seq_gap") == len(drops) for n in b.record.nodes),
    )
    out.check("values within tolerance", b.values_ok(answered))
    out.check("no fault", not any(b.faults_of().values()))
    return b.conclude(
        out, f"{len(drops)} of {COUNT} dropped {sorted(drops)}, each next flagged, no fault"
    )


def _burst(ctx: Context, out: Outcome) -> str:
    burst = frozenset(range(10, 16))  # 6 setpoints: 9 -> 16 is 7 ms, past the 5 ms watchdog
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(drop=burst))
        b.stream(range(20))
        b.finish()
    faults = b.faults_of()
    want = [(FaultCode.WATCHDOG, 9, 7000)]
    out.check(
        "every drive WATCHDOG, newest seq 9, detail 7000 us",
        all(v == want for v in faults.values()),
    )
    out.check(
        "no PEER fault (a stream stopped for all is each drive's own watchdog)",
        not any(f[0] == FaultCode.PEER for v in faults.values() for f in v),
    )
    st16 = [r.status.get(16) for r in b.record.nodes.values()]
    out.check(
        "setpoint 16 answered in FAULT, tau_cmd 0, by every drive",
        all(s is not None and s.state == DriveState.FAULT and s.tau_cmd == 0.0 for s in st16),
    )
    out.check(
        "17..19 refused and counted (cnt_refused +3)",
        all(b.delta(n, "refused") == 3 for n in b.record.nodes),
    )
    out.check(
        "0..9 answered within tolerance", b.all_answered(range(10)) and b.values_ok(range(10))
    )
    finals = [r.final for r in b.record.nodes.values()]
    out.check(
        "all three in FAULT at the end",
        all(f is not None and f.state == DriveState.FAULT for f in finals),
    )
    codes = sorted({f[0].name for v in faults.values() for f in v})
    return b.conclude(
        out, f"6 dropped; faults {codes} x{sum(len(v) for v in faults.values())} at 16"
    )


def _duplicate(ctx: Context, out: Outcome) -> str:
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(duplicate=frozenset({5, 20})))
        b.stream(range(COUNT))
        b.finish()
    out.check("every setpoint answered once", b.all_answered(range(COUNT)))
    out.check(
        "each copy refused and counted (cnt_refused +2)",
        all(b.delta(n, "refused") == 2 for n in b.record.nodes),
    )
    out.check("no flag, no fault", not any(b.flags().values()) and not any(b.faults_of().values()))
    out.check("values within tolerance", b.values_ok(range(COUNT)))
    return b.conclude(
        out, f"2 copies, refused {[b.delta(n, 'refused') for n in b.record.nodes]}, all answered"
    )


def _swap(ctx: Context, out: Outcome) -> str:
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(swap=frozenset({10})))
        b.stream(range(COUNT), together={10})
        b.finish()
    others = [k for k in range(COUNT) if k != 10]
    out.check(
        "11 answered gap-flagged, 10 (late, older) unanswered",
        b.gap_flagged_at() == {11} and not any(10 in r.status for r in b.record.nodes.values()),
    )
    out.check(
        "10 refused and counted (cnt_refused +1)",
        all(b.delta(n, "refused") == 1 for n in b.record.nodes),
    )
    out.check(
        "every other setpoint answered, within tolerance",
        b.all_answered(others) and b.values_ok(others),
    )
    out.check("no fault", not any(b.faults_of().values()))
    return b.conclude(out, "11 before 10: 11 gap-flagged, 10 refused (counted), no fault")


def _delay(ctx: Context, out: Outcome) -> str:
    delay, jitter = 0.002, 0.008
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(delay_s=delay, jitter_s=jitter, seed=3))
        rtts = []
        for k in range(COUNT):
            t = b.link.now()
            b.stream([k])
            rtts.append(b.link.now() - t)
        b.finish()
    out.check(
        "every setpoint answered, within tolerance",
        b.all_answered(range(COUNT)) and b.values_ok(range(COUNT)),
    )
    out.check(
        "no flag, no counter, no fault",
        not any(b.flags().values())
        and not any(b.faults_of().values())
        and all(
            b.delta(n, c) == 0 for n in b.record.nodes for c in ("refused", "seq_gap", "bad_range")
        ),
    )
    out.check("every round trip at least 2 x 2 ms (the delay both ways)", min(rtts) >= 2 * delay)
    rtts.sort()
    return b.conclude(
        out, f"all answered; round trip {1e3 * rtts[0]:.1f} .. {1e3 * rtts[-1]:.1f} ms"
    )


def _flip(ctx: Context, out: Outcome, bit: int) -> Bench:
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(FaultPlan(flip={10: (SETPOINT_PHI_X_BIT + bit,)}))
        b.stream(range(COUNT))
        b.finish()
    return b


def _unnoticed(b: Bench, out: Outcome, why: str) -> None:
    """The check that a flipped setpoint went through the drives unnoticed."""
    counted = ("refused", "bad_range")
    out.check(
        f"all answered, none flagged, nothing counted{why}",
        b.all_answered(range(COUNT))
        and not any(b.flags().values())
        and all(b.delta(n, c) == 0 for n in b.record.nodes for c in counted),
    )


def _flip_lsb(ctx: Context, out: Outcome) -> str:
    b = _flip(ctx, out, 0)
    _unnoticed(b, out, "")
    out.check(
        "setpoint 10 used: within tolerance (4.7e-10 rad moves q < 1e-10 m)",
        b.values_ok(range(COUNT)),
    )
    out.check("no fault", not any(b.faults_of().values()))
    return b.conclude(out, f"used unnoticed; q error at 10 {b.q_error(10):.1e} m")


def _flip_refused(ctx: Context, out: Outcome, bit: int, why: str) -> str:
    """A flip the drives refuse before use: counted in bad_range, like a drop otherwise."""
    b = _flip(ctx, out, bit)
    others = [k for k in range(COUNT) if k != 10]
    out.check(
        "10 refused: cnt_bad_range +1 on every drive (not refused as late), no status",
        all(b.delta(n, "bad_range") == 1 for n in b.record.nodes)
        and all(b.delta(n, "refused") == 0 for n in b.record.nodes)
        and not any(10 in r.status for r in b.record.nodes.values()),
    )
    out.check(
        "11 gap-flagged, every other answered within tolerance (the flip reached no servo)",
        b.gap_flagged_at() == {11} and b.all_answered(others) and b.values_ok(others),
    )
    out.check("no fault", not any(b.faults_of().values()))
    return b.conclude(out, f"{why}: counted bad_range, 11 gap-flagged, no fault")


def _flip_mid(ctx: Context, out: Outcome) -> str:
    # 2^25 x 2^-31 rad = 1/64 rad: in range and within the limits, but from setpoint 9, 1 ms
    # earlier, no trajectory within the machine's jerk limit moves phi_x that far (about
    # 3.3e-6 rad beyond the Taylor prediction at most): the drives' step check
    # (pm3r_plausible.h) refuses it.
    return _flip_refused(ctx, out, 25, "implausible step")


def _flip_range(ctx: Context, out: Outcome) -> str:
    # The sign bit: phi_x moves by 1 rad, past +-0.5.
    return _flip_refused(ctx, out, 31, "out of range")


def _babble(ctx: Context, out: Outcome) -> str:
    per = 10  # frames at ID 0x001 after each of setpoints 10..29 (the VM's Python relays
    # and logs each: about 20 ms apiece under TCG)
    sent = [0]
    with Bench(ctx, out.name) as b:
        babbler = b.bus(ctx.drive_channel)

        def flood(k: int) -> None:
            if 10 <= k < 30:
                sent[0] += babble(babbler, per, fd=bool(k % 2))

        b.after_send = flood
        b.stream(range(COUNT))
        b.after_send = None
        b.finish()
    n_bad = len(b.link.bad_frames)
    out.check(
        "every setpoint answered, within tolerance, no flag, no fault",
        b.all_answered(range(COUNT))
        and b.values_ok(range(COUNT))
        and not any(b.flags().values())
        and not any(b.faults_of().values()),
    )
    out.check(
        "each drive counted every babble frame (cnt_unknown_id)",
        all(b.delta(n, "unknown_id") == sent[0] for n in b.record.nodes),
    )
    out.check(
        "the bridge logged each as not in the DBC and went on",
        n_bad == sent[0] and all("not in the DBC" in x for x in b.link.bad_frames),
    )
    b.account(out)
    out.events = {**b.events(), "babble frames": sent[0]}
    counted = [b.delta(n, "unknown_id") for n in b.record.nodes]
    return f"{sent[0]} babble frames; unknown_id {counted}, bridge {n_bad}"


def _ip_link(channel: str, state: str) -> None:
    subprocess.run(
        ["ip", "link", "set", channel, state], check=True, capture_output=True, timeout=10
    )


def _link_down_up(ctx: Context, out: Outcome) -> str:
    if os.geteuid() != 0:
        raise RunError("setting an interface down and up needs root (make faults runs in the VM)")
    with Bench(ctx, out.name) as b:
        b.stream(range(10))
        _ip_link(ctx.drive_channel, "down")
        try:
            b.stream(range(10, 16))
        finally:
            _ip_link(ctx.drive_channel, "up")
        time.sleep(0.2)
        b.stream(range(16, 20))
        b.finish()
        exited = b.drives.exited()
    faults = b.faults_of()
    out.check("the drives alive through the link's down and up", not exited)
    out.check(
        "10..15 undeliverable, reported lost", b.relay.stats.lost_setpoints() == set(range(10, 16))
    )
    out.check(
        "every drive WATCHDOG at 16 (9 -> 16: 7 ms), no PEER",
        all(v == [(FaultCode.WATCHDOG, 9, 7000)] for v in faults.values()),
    )
    out.check("17..19 refused and counted", all(b.delta(n, "refused") == 3 for n in b.record.nodes))
    return b.conclude(
        out,
        f"exited {exited or 'none'}; faults "
        f"{sorted({f[0].name for v in faults.values() for f in v})}",
    )


def _restart(ctx: Context, out: Outcome) -> str:
    gone = 3
    with Bench(ctx, out.name, extra_frames=10) as b:
        b.stream(range(10))
        before = b.restart(gone)
        rec3 = b.record.nodes[gone]
        b.collect(20.0, lambda: len(rec3.heartbeats) > before)
        boot: Heartbeat | None = rec3.heartbeats[before] if len(rec3.heartbeats) > before else None
        b.answering.discard(gone)
        b.stream(range(10, 17))
        states_3 = [s.state for k, s in rec3.status.items() if k >= 10]
        # Recovery. PING first (protocol README, step 3): the restarted drive has been silent
        # since its boot (a lockstep drive in IDLE has no clock for heartbeats), so its peers
        # count it missing and would refuse CLEAR_FAULT. Then CLEAR_FAULT to each drive still
        # in FAULT (all three are in PEER, none in a fault of its own, so each may clear; one
        # sent to a drive not in FAULT would be refused and counted), at most one round per
        # drive; then ENABLE all and a new stream whose first setpoint sets the clock anew.
        live = [n for n in b.record.nodes if n != gone]
        states = {n: h.state for n, h in b.command(list(b.record.nodes), Command.PING).items()}
        for _ in b.record.nodes:
            faulted = [n for n, st in states.items() if st == DriveState.FAULT]
            if not faulted:
                break
            states.update({n: h.state for n, h in b.command(faulted, Command.CLEAR_FAULT).items()})
        acks = command_all(b.record, b.link, Command.ENABLE)
        b.resume(COUNT)
        b.stream(range(COUNT, COUNT + 10))
        b.finish()
    final3 = b.record.nodes[gone].final
    faults_3 = b.record.nodes[gone].faults  # its peers' Fault frames stop it in IDLE too
    out.check("the restarted drive booted IDLE", boot is not None and boot.state == DriveState.IDLE)
    out.check(
        "it answered no setpoint before ENABLE (each refused and counted)",
        not states_3 and final3 is not None and final3.counters["refused"] == 7,
    )
    out.check(
        "it followed its peers' stop into FAULT (PEER) without moving",
        [f.fault for f in faults_3] == [FaultCode.PEER]
        and faults_3[0].state_before == DriveState.IDLE,
    )
    stops = {n: b.record.nodes[n].faults for n in live}
    out.check(
        "the others: ENABLED at 10..12, FAULT PEER naming it at 13 (3 periods)",
        all(
            [f.fault for f in v] == [FaultCode.PEER] and v[0].detail == gone and v[0].seq == 13
            for v in stops.values()
        )
        and all(
            (s := b.record.nodes[n].status.get(k)) is not None and s.state == DriveState.ENABLED
            for n in live
            for k in (10, 11, 12)
        ),
    )
    out.check(
        "after CLEAR_FAULT and ENABLE all three ENABLED and the new stream answered",
        all(h.state == DriveState.ENABLED for h in acks.values())
        and b.all_answered(range(COUNT, COUNT + 10))
        and b.values_ok(range(COUNT, COUNT + 10)),
    )
    peer_at = sorted({f.seq for v in stops.values() for f in v})
    refused = final3.counters["refused"] if final3 is not None else "?"
    return b.conclude(
        out,
        f"drive 3 back IDLE, refused {refused}; "
        f"peers PEER at {peer_at}; re-enabled, new stream answered",
    )


def _drive_frames(ctx: Context, out: Outcome) -> str:
    plan = FaultPlan.once(up_duplicate=5, up_truncate=10, up_unknown=15, up_swap=20, up_drop=25)
    with Bench(ctx, out.name) as b:
        b.relay.set_plan(plan)
        b.stream(range(COUNT))
        b.finish()
    problems = [p for r in b.record.nodes.values() for p in r.problems]
    others = [k for k in range(COUNT) if k != 25]
    out.check(
        "3 duplicates reported as a second status, never filed twice",
        len(problems) == 3 and all("a second status for setpoint 5" in p for p in problems),
    )
    bad = b.link.bad_frames
    out.check(
        "3 truncated and 3 unknown-ID frames logged as bad frames",
        len(bad) == 6
        and sum("bytes" in x for x in bad) == 3
        and sum("not in the DBC" in x for x in bad) == 3,
    )
    out.check(
        "the swapped pair filed under its own drives; every other status within tolerance",
        b.all_answered(others) and b.values_ok(others),
    )
    out.check(
        "status 25 reported lost by the bridge, the drives counted it accepted",
        not any(25 in r.status for r in b.record.nodes.values())
        and all(b.delta(n, "setpoints") == COUNT for n in b.record.nodes),
    )
    # The duplicates and bad frames are this scenario's point: no clean-bridge check.
    return b.conclude(
        out,
        f"{len(problems)} duplicates, {len(bad)} bad frames, 25 lost on the way back",
        clean=False,
    )


SCENARIOS: Final = (
    Scenario(
        "drop_one",
        "one setpoint lost: next flagged seq_gap, bridged, no fault",
        _drop_one,
    ),
    Scenario("drop_share", "10% lost (isolated): each next flagged, no fault", _drop_share),
    Scenario(
        "drop_burst",
        "6 lost (7 ms > watchdog): all 3 WATCHDOG together, then refused",
        _burst,
        fast=True,
    ),
    Scenario("duplicate", "copies refused and counted, each setpoint answered once", _duplicate),
    Scenario("swap", "k+1 before k: k+1 gap-flagged, k refused (counted)", _swap),
    Scenario("delay_jitter", "2 ms + 0..8 ms each way: lockstep unchanged, all answered", _delay),
    Scenario("flip_lsb", "phi_x LSB flipped: in range, used, within tolerance", _flip_lsb),
    Scenario(
        "flip_in_range",
        "phi_x bit 25 flipped: in range, refused by the step check (bad_range), like a drop",
        _flip_mid,
        fast=True,
    ),
    Scenario(
        "flip_out_of_range", "phi_x sign flipped: bad_range counted, like a drop", _flip_range
    ),
    Scenario("babble", "flood at ID 0x001: counted unknown_id, every setpoint answered", _babble),
    Scenario(
        "link_down_up",
        "drive side down 6 periods: drives live, WATCHDOG all on the hole",
        _link_down_up,
    ),
    Scenario(
        "drive_restart",
        "killed + restarted: IDLE, no motion w/o ENABLE; group PEER, re-enabled",
        _restart,
    ),
    Scenario(
        "drive_frames",
        "dup/truncated/unknown/swapped/lost statuses: bridge counts each",
        _drive_frames,
        fast=True,
    ),
)


def run_scenario(ctx: Context, sc: Scenario) -> Outcome:
    out = Outcome(sc.name, sc.expected)
    t = time.monotonic()
    try:
        observed = sc.body(ctx, out)
    except Exception as exc:
        out.error = f"{type(exc).__name__}: {exc}"
        observed = f"could not be made: {exc}"
        (ctx.out / sc.name).mkdir(parents=True, exist_ok=True)
        (ctx.out / sc.name / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
    out.seconds = time.monotonic() - t
    out.conclude(observed.splitlines()[0] if observed else "")
    return out


def format_rows(outcomes: Sequence[Outcome]) -> str:
    head = ("scenario", "expected", "observed", "verdict")
    rows = [head] + [
        (o.name, o.expected, o.observed, "survived" if o.survived else "FAILED") for o in outcomes
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for o in outcomes:
        for what, ok in o.checks:
            if not ok:
                lines.append(f"{o.name}: FAILED: {what}")
        if o.error:
            lines.append(f"{o.name}: {o.error}")
    survived = sum(o.survived for o in outcomes)
    lines.append(f"fault scenarios survived: {survived} of {len(outcomes)}")
    return "\n".join(lines)


def write_report(path: Path, ctx: Context, outcomes: Sequence[Outcome]) -> None:
    doc = {
        "survived": sum(o.survived for o in outcomes),
        "run": len(outcomes),
        "in_vm": in_vm(),
        "host_channel": ctx.host_channel,
        "drive_channel": ctx.drive_channel,
        "rate_hz": RATE_HZ,
        "setpoints_per_scenario": COUNT,
        "timing": "lockstep",
        "injector": "python relay between two vcan interfaces (pm3r_hil.faults.injector)",
        "scenarios": [o.as_json() for o in outcomes],
    }
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def make_context(out: Path, drive: Path, host_channel: str, drive_channel: str) -> Context:
    ref = Reference()
    return Context(
        ref, ref.load_params(PARAMS), Protocol(), drive, host_channel, drive_channel, out
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m pm3r_hil.faults.scenarios",
        description="The fault scenarios over vcan: a relay between the bridge's interface and "
        "the drives', each scenario's expected outcome against the observed one; a table and "
        "OUT/report.json.",
    )
    names = [s.name for s in SCENARIOS]
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    parser.add_argument(
        "--drive",
        type=Path,
        metavar="PROGRAM",
        help="the pm3r-drive program ($PM3R_DRIVE, else the source tree's build)",
    )
    parser.add_argument("--host-channel", default="vcan0", metavar="IF")
    parser.add_argument("--drive-channel", default="vcan2", metavar="IF")
    parser.add_argument(
        "--scenario",
        action="append",
        choices=names,
        metavar="NAME",
        help=f"run only these (repeatable): {', '.join(names)}",
    )
    parser.add_argument("--fast", action="store_true", help="only the fast subset")
    add_verbosity_options(parser)
    args = parser.parse_args(argv)
    configure("fault_run", args.verbose, args.quiet)
    try:
        args.drive = args.drive or default_drive_path()
    except LocationError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    if not os.access(args.drive, os.X_OK):
        log.error("%s: no drive program (make drive)", args.drive)
        return EXIT_CANNOT_RUN
    args.out.mkdir(parents=True, exist_ok=True)
    chosen = [
        s
        for s in SCENARIOS
        if (not args.scenario or s.name in args.scenario) and (s.fast or not args.fast)
    ]
    try:
        ctx = make_context(args.out, args.drive, args.host_channel, args.drive_channel)
    except (OSError, RuntimeError) as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    outcomes = []
    for sc in chosen:
        o = run_scenario(ctx, sc)
        # A failed scenario is a warning here as it comes; the table says so again at the end.
        log.log(
            logging.INFO if o.survived else logging.WARNING,
            "%s: %s (%.1f s)",
            sc.name,
            "survived" if o.survived else "FAILED",
            o.seconds,
        )
        outcomes.append(o)
    print(format_rows(outcomes))
    write_report(args.out / "report.json", ctx, outcomes)
    return 0 if all(o.survived for o in outcomes) else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
