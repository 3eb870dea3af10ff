"""`pm3r-hil commission`: identification in the loop, end to end (docs/closed_loop.md).

    pm3r-hil commission --params NOMINAL --plant-params PLANT --out DIR [--attach | --sim PROGRAM]

Over the bus every step runs on the same three drive processes, which stay up from the first
run to the last: closed-loop drives (lockstep, at --cycle-rate, --variant) that commission
starts on NOMINAL (each with its own --param-store), or with --attach drives already running
(on NOMINAL; the caller's). Each run is `pm3r-hil run --closed-loop --attach`, with a plant of
its own (the drives' plant port follows a plant started again, docs/plant.md).

1. **Before**: closed-loop runs from rest (the trajectory faded in, from_rest) with the drives
   on NOMINAL and the plant on PLANT, the feedforward off and on; ff_ratio per axis is the RMS
   following error with the feedforward off over the RMS with it on, over the whole run.
2. **Identify**: pm3r-ident from a closed-loop run of its excitation (same drives, same plant),
   into DIR/identified.json.
3. **Push** the identified machine to the running drives (`push_machine`: the parameter
   service's push, as `pm3r-hil params push`), without restarting them; each drive's set ID
   read back. report.json's `push.set_id` is the set's ID (its CRC-32, as Heartbeat param_id).
4. **After**: the runs of 1 again, on the same drives, now holding the identified machine.

Between the steps each drive's set ID is read and its process checked (report.json's `drives`:
the processes' IDs, or "attached", and the set IDs before and after); a drive that ended, or a
set ID that is not the one expected, stops the sequence.

DIR/report.json: `before` and `after` (each `ff_ratio` [3], `rms_off` and `rms_on` [3] in rad,
the runs' folders, whether their checks passed and, over the bus, `set_ids`: the set each drive
held during those runs), `identified` (the machine file), `push` (`method`, `set_id`, `held`),
`drives`, `goal` and `goal_met` (every axis' ff_ratio after at least the goal).

Where the loop runs: over the bus on native vcan (vcan0 the drives' bus, vcan1 the plant's), or,
without it (--bus auto) or with --bus vm, the whole command again inside one User-mode Linux
guest (pm3r_hil.testbed.guest), DIR shared; or, with --sim,
tests/bench/closed_loop_sim (the same drive application and plant core without CAN; its drives
take the file, there is no bus to push over). Exit status: 0 the sequence ran and met the goal,
1 it ran and missed it (or a run's checks failed), 2 bad command line, 3 a step could not be
made.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Final, TypeVar

from pm3r_hil.bounds import COMMISSION_BOUNDS as B
from pm3r_hil.bounds import add_bounded
from pm3r_hil.check.goals import CLOSED_LOOP
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.logs import add_verbosity_options
from pm3r_hil.run.records import FROM_REST_S, from_rest

if TYPE_CHECKING:
    from pm3r_hil.params.service import ParamClient

log = logging.getLogger(__name__)
T = TypeVar("T")
# FF off / FF on after identification, every axis: the goals table's FF on / FF off inverted.
GOAL_RATIO: Final = 1.0 / CLOSED_LOOP.ratio_identified
EXIT_MISSED: Final = 1
EXIT_CANNOT: Final = 3


class CommissionError(Pm3rHilError, RuntimeError):
    """A step could not be made (its reason)."""


@dataclass
class Loop:
    """Where and how the closed-loop runs go: the options common to every run."""

    plant_params: Path
    out: Path
    trajectory: str
    rate_hz: float
    duration_s: float
    cycle_rate_hz: float
    variant: str
    sim: str | None
    nominal: Path = field(default=Path())  # the drives' nominal machine
    drive_params: Path = field(default=Path())  # the drives' machine for the next runs
    drives: BusDrives | None = None  # over the bus: the drives every run attaches to

    def run(self, name: str, ff: str) -> tuple[list[float], bool, Path]:
        """One closed-loop run: the RMS following error per axis over the whole run (rad),
        whether its checks passed, its folder."""
        folder = self.out / name
        folder.mkdir(parents=True, exist_ok=True)
        common = ["--params", str(self.drive_params), "--plant-params", str(self.plant_params)]
        common += ["--trajectory", self.trajectory, "--rate", f"{self.rate_hz:g}"]
        common += ["--duration", f"{self.duration_s:g}", "--cycle-rate", f"{self.cycle_rate_hz:g}"]
        common += ["--ff", ff, "--variant", self.variant]
        if self.sim is not None:
            done = _call([self.sim, *common])
            try:
                doc = json.loads(done.stdout)
            except ValueError as exc:
                raise CommissionError(f"{name}: closed_loop_sim: {_why(done)}") from exc
            (folder / "result.json").write_text(done.stdout, encoding="utf-8")
            rms = doc["following_error_rad"]["rms"]
            ok = done.returncode == 0 and not doc.get("faults") and doc.get("error") is None
            return [float(x) for x in rms], ok, folder
        cmd = [sys.executable, "-m", "pm3r_hil", "run", "--closed-loop", "--attach", *common]
        cmd += ["--bus", "native", "--out", str(folder), "--no-plots", "--quiet"]
        done = _call(cmd)
        try:
            report = json.loads((folder / "report.json").read_text(encoding="utf-8"))
            rms = report["closed_loop"]["following_error_rad"]["rms"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CommissionError(f"{name}: pm3r-hil run left no figures: {_why(done)}") from exc
        if rms is None or any(x is None for x in rms):
            raise CommissionError(f"{name}: no following error measured: {_why(done)}")
        return [float(x) for x in rms], done.returncode == 0, folder


def _call(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    log.info("%s", " ".join(cmd))
    return subprocess.run(cmd, capture_output=True, text=True, check=False, env=dict(os.environ))


def _why(done: subprocess.CompletedProcess[str]) -> str:
    return f"exit {done.returncode}: {(done.stderr or done.stdout).strip()[-1500:]}"


def measure(loop: Loop, label: str) -> dict[str, object]:
    """FF off and on with the drives on loop.drive_params: ff_ratio = RMS off / RMS on. Over
    the bus the drives must hold that file's set, before the runs and after."""
    ids = loop.drives.expect(loop.drive_params, label) if loop.drives is not None else None
    off, ok_off, dir_off = loop.run(f"{label}-ff-off", "off")
    on, ok_on, dir_on = loop.run(f"{label}-ff-on", "on")
    if loop.drives is not None:
        loop.drives.expect(loop.drive_params, f"{label} (after its runs)")
    ratio = [a / b if b > 0.0 else math.inf for a, b in zip(off, on, strict=True)]
    doc: dict[str, object] = {
        "drive_params": str(loop.drive_params),
        "ff_ratio": ratio,
        "rms_off": off,
        "rms_on": on,
        "checks_passed": ok_off and ok_on,
        "dirs": {"off": str(dir_off), "on": str(dir_on)},
    }
    if ids is not None:
        doc["set_ids"] = {str(n): i for n, i in ids.items()}
    return doc


def identify(loop: Loop, nominal: Path, args: argparse.Namespace) -> Path:
    """pm3r-ident from a closed-loop run of its excitation; the identified machine file."""
    out = loop.out / "identified.json"
    cmd = [sys.executable, "-m", "pm3r_hil.ident.identify", "--params", str(nominal)]
    cmd += ["--plant-params", str(loop.plant_params), "--out", str(out)]
    cmd += ["--report", str(loop.out / "ident-report.json"), "--work", str(loop.out / "ident")]
    cmd += ["--duration", f"{args.ident_duration:g}", "--harmonics", str(args.harmonics)]
    cmd += ["--evaluations", str(args.evaluations), "--cycle-rate", f"{loop.cycle_rate_hz:g}"]
    cmd += ["--variant", loop.variant]
    if loop.sim is not None:
        cmd += ["--sim", loop.sim]
    else:
        cmd.append("--attach")
    done = _call(cmd)
    (loop.out / "ident.log").write_text(done.stdout + done.stderr, encoding="utf-8")
    if done.returncode != 0 or not out.is_file():
        raise CommissionError(f"pm3r-ident: {_why(done)}")
    return out


def push_machine(loop: Loop, machine: Path) -> dict[str, object]:
    """The identified machine to the drives, in one call: over the bus the parameter service's
    push (`pm3r-hil params push`'s ParamClient.push) to the running drives every run attaches
    to, each drive's ID read back; the set ID is returned. With --sim there is no bus: the runs
    after use the file, and the ID is the set's own."""
    from pm3r_hil.params.service import machine_set, set_id  # noqa: PLC0415

    values = machine_set(machine)
    ident = set_id(values)
    loop.drive_params = machine
    if loop.drives is None:
        return {"method": "closed_loop_sim: the drives take the file (no bus)", "set_id": ident}
    try:
        pushed = loop.drives.service(lambda c: c.push(values))
    except CommissionError as exc:
        raise CommissionError(f"push: {exc}") from exc
    held = loop.drives.expect(machine, "after the push")
    if pushed != ident:
        raise CommissionError(f"push: set 0x{ident:08x} sent, 0x{pushed:08x} committed")
    return {
        "method": "pm3r-hil params push to the running drives (IDLE, not restarted)",
        "set_id": ident,
        "held": {str(n): i for n, i in held.items()},
    }


class BusDrives:
    """The three drives of the sequence, on the drives' bus (vcan0), up from the first run to
    the last: started here (closed loop, lockstep, the runs' cycle rate and variant, on the
    nominal machine, each with its own --param-store in DIR/drives) or, attached, the caller's.
    The parameter service between the runs goes through a socket opened for the purpose (one
    open through the runs would fill with their frames)."""

    def __init__(self, loop: Loop, attached: bool) -> None:
        from pm3r_hil.can.protocol import Protocol  # noqa: PLC0415

        self.loop = loop
        self.attached = attached
        self.procs: dict[int, subprocess.Popen[bytes]] = {}
        self.protocol = Protocol()

    def start(self) -> None:
        from pm3r_hil.can.protocol import NODES, Variant  # noqa: PLC0415
        from pm3r_hil.locations import default_drive_path, default_plant_path  # noqa: PLC0415
        from pm3r_hil.run.records import ClosedLoop, DriveLaunch, RunConfig  # noqa: PLC0415
        from pm3r_hil.run.runner import DriveProcesses  # noqa: PLC0415

        folder = self.loop.out / "drives"
        folder.mkdir(parents=True, exist_ok=True)
        cycle = ClosedLoop(
            plant=default_plant_path(),
            plant_params=self.loop.plant_params,
            cycle_us=round(1e6 / self.loop.cycle_rate_hz),
        )
        cfg = RunConfig(
            trajectory=self.loop.trajectory,
            params=self.loop.nominal,
            variant=Variant[self.loop.variant.upper()],
            closed_loop=cycle,
        )
        # The argv pm3r-hil run gives its own closed-loop drives, and a store per drive.
        argv = DriveProcesses(DriveLaunch(default_drive_path().absolute()), cfg, folder).argv
        for n in NODES:
            store = folder / f"set-{n}.bin"
            store.unlink(missing_ok=True)  # a set from an earlier sequence would win
            with (folder / f"drive-{n}.log").open("ab") as logf:
                self.procs[n] = subprocess.Popen(
                    [*argv(n), "--param-store", str(store)],
                    stdin=subprocess.DEVNULL,
                    stdout=logf,
                    stderr=logf,
                )
        deadline = time.monotonic() + 20.0
        while True:  # up: each answers a read
            try:
                self.ids()
                return
            except CommissionError:
                if time.monotonic() > deadline:
                    raise

    def service(self, call: Callable[[ParamClient], T]) -> T:
        """call with a ParamClient on a fresh socket on vcan0; CommissionError when a drive has
        ended, does not answer or refuses."""
        import can  # noqa: PLC0415

        from pm3r_hil.params.service import ParamClient, ParamsError  # noqa: PLC0415

        ended = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}
        if ended:
            raise CommissionError(f"drives ended (node: exit status): {ended}; see DIR/drives")
        try:
            with can.Bus(interface="socketcan", channel="vcan0", fd=True) as bus:
                return call(ParamClient(bus, self.protocol, timeout_s=2.0))
        except (OSError, can.CanError, ParamsError) as exc:
            raise CommissionError(str(exc)) from exc

    def ids(self) -> dict[int, int]:
        """Each drive's set ID (a READ's answer)."""
        from pm3r_hil.can.protocol import NODES  # noqa: PLC0415

        return self.service(lambda c: {n: c.set_id_of(n) for n in NODES})

    def expect(self, machine: Path, when: str) -> dict[int, int]:
        """The drives' set IDs, each checked to be machine's set's."""
        from pm3r_hil.params.service import machine_set, set_id  # noqa: PLC0415

        want = set_id(machine_set(machine))
        ids = self.ids()
        if set(ids.values()) != {want}:
            raise CommissionError(
                f"{when}: the drives should hold {machine.name}'s set 0x{want:08x}, they hold "
                + ", ".join(f"{n}: 0x{i:08x}" for n, i in ids.items())
            )
        return ids

    def document(self) -> dict[str, object]:
        return {
            "started": "attached" if self.attached else "by commission",
            "pids": {str(n): p.pid for n, p in self.procs.items()},
            "alive_at_end": all(p.poll() is None for p in self.procs.values()),
        }

    def close(self) -> None:
        for p in self.procs.values():
            p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def commission(args: argparse.Namespace) -> int:
    out = Path(args.out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    for name in ("params", "plant_params"):
        if not Path(getattr(args, name)).is_file():
            log.error("--%s %s: no such file", name.replace("_", "-"), getattr(args, name))
            return 2
    loop = Loop(
        plant_params=Path(args.plant_params).absolute(),
        out=out,
        trajectory=from_rest(args.trajectory, args.from_rest),
        rate_hz=args.rate,
        duration_s=args.duration,
        cycle_rate_hz=args.cycle_rate,
        variant=args.variant,
        sim=args.sim,
        nominal=Path(args.params).absolute(),
        drive_params=Path(args.params).absolute(),
    )
    if args.sim is not None and args.attach:
        log.error("--attach is for drives on a bus; --sim has none")
        return 2
    guest = _in_guest(args, out)
    if guest is not None:
        return guest
    drives_doc: dict[str, object] | None = None
    try:
        if args.sim is None:
            loop.drives = _bus_drives(loop, args.attach)
        before = measure(loop, "before")
        identified = identify(loop, Path(args.params).absolute(), args)
        push = push_machine(loop, identified)
        after = measure(loop, "after")
        if loop.drives is not None:
            drives_doc = loop.drives.document()
    except CommissionError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT
    finally:
        if loop.drives is not None:
            loop.drives.close()
    after_ratio = after["ff_ratio"]
    assert isinstance(after_ratio, list)
    met = all(r >= args.goal for r in after_ratio)
    report = {
        "format": 1,
        "params": str(Path(args.params).absolute()),
        "plant_params": str(loop.plant_params),
        "trajectory": loop.trajectory,
        "rate_hz": args.rate,
        "duration_s": args.duration,
        "cycle_rate_hz": args.cycle_rate,
        "variant": args.variant,
        "loop": "closed_loop_sim" if args.sim else "bus",
        "before": before,
        "identified": str(identified),
        "push": push,
        "after": after,
        "drives": drives_doc,
        "goal": args.goal,
        "goal_met": met,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(format_report(report))
    passed = bool(before["checks_passed"]) and bool(after["checks_passed"])
    return 0 if met and passed else EXIT_MISSED


# Seconds of guest time per control cycle of the sequence's runs, generously (about 1 ms
# measured in the guest at load average 9, docs/closed_loop.md), and for the rest (boot,
# identification's design and fit).
GUEST_S_PER_CYCLE: Final = 6e-3
GUEST_SETUP_S: Final = 600.0


def _in_guest(args: argparse.Namespace, out: Path) -> int | None:
    """Over the bus without native vcan (--bus auto) or with --bus vm: the whole command again
    inside one User-mode Linux guest (drives that outlive each run cannot be in a guest of
    their own per run), with --bus native and DIR shared; its exit status. None: run here."""
    from pm3r_hil.logs import verbosity_argv  # noqa: PLC0415
    from pm3r_hil.testbed import guest  # noqa: PLC0415

    if args.sim is not None or args.bus == "native" or guest.in_vm():
        return None
    if args.bus == "auto":
        verdicts = [guest.provision_native(c) for c in ("vcan0", "vcan1")]
        if all(v.usable for v in verdicts):
            return None
    if args.attach:
        log.error("--attach: the drives run here, where there is no native vcan; --bus native")
        return 2
    setup, missing = guest.find_vm()
    if setup is None:
        log.error("%s", guest.no_bus_message("vcan0", guest.provision_native("vcan0"), missing))
        return EXIT_CANNOT
    argv = [sys.executable, "-m", "pm3r_hil", "commission", "--bus", "native"]
    for option in ("params", "plant_params"):
        argv += [f"--{option.replace('_', '-')}", str(Path(getattr(args, option)).absolute())]
    argv += ["--out", str(out), "--trajectory", args.trajectory, "--variant", args.variant]
    for option in ("from_rest", "rate", "duration", "cycle_rate", "ident_duration", "goal"):
        argv += [f"--{option.replace('_', '-')}", repr(float(getattr(args, option)))]
    argv += ["--harmonics", str(args.harmonics), "--evaluations", str(args.evaluations)]
    argv += verbosity_argv(args.verbose, args.quiet)
    cycles = (4.0 * args.duration + args.ident_duration) * args.cycle_rate
    job = guest.VmJob(
        argv,
        channel="vcan0",
        extra_channels=["vcan1"],
        rwdirs=[out],
        timeout_s=GUEST_SETUP_S + GUEST_S_PER_CYCLE * cycles,
        env=guest.project_env(),
    )
    log.info("no native vcan: the sequence runs inside a User-mode Linux guest")
    try:
        return guest.run_in_vm(setup, job)
    except guest.BusError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT


def _bus_drives(loop: Loop, attached: bool) -> BusDrives:
    """The drives every run attaches to: vcan0 and vcan1 native and up, the drives started (or
    found, attached) and answering."""
    from pm3r_hil.testbed.guest import provision_native  # noqa: PLC0415

    for channel in ("vcan0", "vcan1"):
        verdict = provision_native(channel)
        if not verdict.usable:
            raise CommissionError(
                f"{channel}: {verdict.reason} (over the bus commission needs native vcan; in "
                "the guest: pm3r-hil vm --rwdir DIR -- PYTHON -m pm3r_hil commission ...)"
            )
    drives = BusDrives(loop, attached)
    try:
        if attached:
            drives.ids()
        else:
            drives.start()
    except BaseException:
        drives.close()
        raise
    return drives


def format_report(doc: dict[str, object]) -> str:
    before, after = doc["before"], doc["after"]
    assert isinstance(before, dict) and isinstance(after, dict)
    lines = [
        f"commissioning: drives {Path(str(doc['params'])).name}, plant "
        f"{Path(str(doc['plant_params'])).name}, {doc['trajectory']}, {doc['loop']}; "
        f"ff_ratio = RMS following error FF off / FF on, whole run (goal >= {doc['goal']:g})",
        f"{'axis':>4}{'before':>12}{'after':>12}",
    ]
    for axis in range(3):
        lines.append(
            f"{axis + 1:>4}{before['ff_ratio'][axis]:>12.1f}{after['ff_ratio'][axis]:>12.1f}"
        )
    push = doc["push"]
    assert isinstance(push, dict)
    lines.append(f"identified: {doc['identified']}; push: {push['method']}")
    lines.append(f"goal {'met' if doc['goal_met'] else 'MISSED'}")
    return "\n".join(lines)


def add_commission_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cm = commands.add_parser(
        "commission",
        help="identify the plant in the loop, push the machine, measure the FF ratio before/after",
        description=(__doc__ or "").split("\n\n")[0],
    )
    cm.add_argument("--params", type=Path, required=True, help="the drives' nominal machine")
    cm.add_argument("--plant-params", type=Path, required=True, help="the plant's machine")
    cm.add_argument("--out", type=Path, required=True, help="folder: report.json and the runs")
    cm.add_argument("--trajectory", default="coning", help="the measured trajectory (coning)")
    add_bounded(cm, "--from-rest", B, f"its fade-in, s ({FROM_REST_S:g})", default=FROM_REST_S)
    add_bounded(cm, "--rate", B, "setpoints per second (1000)", default=1000.0)
    add_bounded(cm, "--duration", B, "seconds of each measuring run (2)", default=2.0)
    add_bounded(cm, "--cycle-rate", B, "drives' control cycle, Hz (10000)", default=10000.0)
    cm.add_argument("--variant", choices=("f32", "q31"), default="f32")
    cm.add_argument("--sim", help="tests/bench/closed_loop_sim instead of the bus")
    cm.add_argument(
        "--attach",
        action="store_true",
        help="the drives are running already (closed loop, lockstep, at --cycle-rate, on "
        "NOMINAL): every step runs on them",
    )
    where = "native vcan, or the whole sequence in one User-mode Linux guest (auto: either)"
    cm.add_argument("--bus", choices=("auto", "native", "vm"), default="auto", help=where)
    add_bounded(cm, "--ident-duration", B, "excitation period, s (5)", default=5.0)
    add_bounded(cm, "--harmonics", B, "excitation harmonics per axis (5)", default=5)
    add_bounded(cm, "--evaluations", B, "excitation design budget (3000)", default=3000)
    add_bounded(cm, "--goal", B, f"ff_ratio after, every axis ({GOAL_RATIO:g})", default=GOAL_RATIO)
    add_verbosity_options(cm)
    cm.set_defaults(run=commission)
