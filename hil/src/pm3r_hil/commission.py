"""`pm3r-hil commission`: identification in the loop, end to end (docs/closed_loop.md).

    pm3r-hil commission --params NOMINAL --plant-params PLANT --out DIR [--sim PROGRAM] ...

1. **Before**: closed-loop runs from rest (the trajectory faded in, from_rest) with the drives
   on NOMINAL and the plant on PLANT, the feedforward off and on; ff_ratio per axis is the RMS
   following error with the feedforward off over the RMS with it on, over the whole run.
2. **Identify**: pm3r-ident from a closed-loop run of its excitation (same drives, same plant),
   into DIR/identified.json.
3. **Push** the identified machine to the drives: one call, `push_machine`: over the bus the
   parameter service's push (`pm3r-hil params push`) to three running drives, their IDs read
   back; the runs after start their drives on the file of the pushed set (pm3r-hil run starts
   its drives per run: closed-loop runs cannot attach to running drives yet). report.json's
   `push.set_id` is the set's ID (its CRC-32, as Heartbeat param_id).
4. **After**: the runs of 1 again, the drives on the identified machine.

DIR/report.json: `before` and `after` (each `ff_ratio` [3], `rms_off` and `rms_on` [3] in rad,
the runs' folders and whether their checks passed), `identified` (the machine file), `push`
(`method`, `set_id`), `goal` and `goal_met` (every axis' ff_ratio after at least the goal).

Where the loop runs: over the bus (`pm3r-hil run --closed-loop`, native vcan; --bus as run's)
or, with --sim, tests/bench/closed_loop_sim (the same drive application and plant core without
CAN). Exit status: 0 the sequence ran and met the goal, 1 it ran and missed it (or a run's
checks failed), 2 bad command line, 3 a step could not be made.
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Final

from pm3r_hil.bounds import COMMISSION_BOUNDS as B
from pm3r_hil.bounds import add_bounded
from pm3r_hil.errors import Pm3rHilError
from pm3r_hil.goals import CLOSED_LOOP
from pm3r_hil.logs import add_verbosity_options
from pm3r_hil.runner import FROM_REST_S, from_rest

if TYPE_CHECKING:
    from pm3r_hil.params_bus import ParamClient

log = logging.getLogger(__name__)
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
    bus: str
    nominal: Path = field(default=Path())  # the drives' nominal machine
    drive_params: Path = field(default=Path())  # the drives' machine for the next runs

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
        cmd = [sys.executable, "-m", "pm3r_hil", "run", "--closed-loop", *common]
        cmd += ["--bus", self.bus, "--out", str(folder), "--no-plots", "--quiet"]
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
    """FF off and on with the drives on loop.drive_params: ff_ratio = RMS off / RMS on."""
    off, ok_off, dir_off = loop.run(f"{label}-ff-off", "off")
    on, ok_on, dir_on = loop.run(f"{label}-ff-on", "on")
    ratio = [a / b if b > 0.0 else math.inf for a, b in zip(off, on, strict=True)]
    return {
        "drive_params": str(loop.drive_params),
        "ff_ratio": ratio,
        "rms_off": off,
        "rms_on": on,
        "checks_passed": ok_off and ok_on,
        "dirs": {"off": str(dir_off), "on": str(dir_on)},
    }


def identify(loop: Loop, nominal: Path, args: argparse.Namespace) -> Path:
    """pm3r-ident from a closed-loop run of its excitation; the identified machine file."""
    out = loop.out / "identified.json"
    cmd = [sys.executable, "-m", "pm3r_hil.ident", "--params", str(nominal)]
    cmd += ["--plant-params", str(loop.plant_params), "--out", str(out)]
    cmd += ["--report", str(loop.out / "ident-report.json"), "--work", str(loop.out / "ident")]
    cmd += ["--duration", f"{args.ident_duration:g}", "--harmonics", str(args.harmonics)]
    cmd += ["--evaluations", str(args.evaluations), "--cycle-rate", f"{loop.cycle_rate_hz:g}"]
    if loop.sim is not None:
        cmd += ["--sim", loop.sim]
    done = _call(cmd)
    (loop.out / "ident.log").write_text(done.stdout + done.stderr, encoding="utf-8")
    if done.returncode != 0 or not out.is_file():
        raise CommissionError(f"pm3r-ident: {_why(done)}")
    return out


def push_machine(loop: Loop, machine: Path) -> dict[str, object]:
    """The identified machine to the drives, in one call: over the bus, `pm3r-hil params
    push`'s ParamClient.push to three running pm3r-drive processes (started on the nominal
    machine, IDLE, each with its own --param-store), then each drive's ID read back from it;
    the set ID is returned. The measuring runs after start their drives (pm3r-hil run starts
    its own per run, and a closed-loop run cannot attach to running drives) with the machine
    file whose set that is, the same ID (checked). With --sim there is no bus: the runs after
    use the file, and the ID is the set's own."""
    from pm3r_hil.params_bus import ParamClient, ParamsError, machine_set, set_id  # noqa: PLC0415

    values = machine_set(machine)
    ident = set_id(values)
    loop.drive_params = machine
    if loop.sim is not None:
        return {"method": "closed_loop_sim: the drives take the file (no bus)", "set_id": ident}
    try:
        pushed, held = _push_to_running_drives(loop, ParamClient, values)
    except (ParamsError, OSError) as exc:
        raise CommissionError(f"push: {exc}") from exc
    if pushed != ident or set(held.values()) != {ident}:
        raise CommissionError(
            f"push: set 0x{ident:08x} sent, 0x{pushed:08x} committed, the drives hold "
            + ", ".join(f"{n}: 0x{i:08x}" for n, i in held.items())
        )
    return {
        "method": "pm3r-hil params push to three running drives (IDLE); the runs after start "
        "their drives on the file of that set",
        "set_id": ident,
        "held": {str(n): i for n, i in held.items()},
    }


def _push_to_running_drives(
    loop: Loop, client: type[ParamClient], values: tuple[float, ...]
) -> tuple[int, dict[int, int]]:
    """Three pm3r-drive processes on the nominal machine, up and IDLE on the drives' bus; the
    set pushed to them while they run; (the committed ID, each drive's ID read back)."""
    import can  # noqa: PLC0415

    from pm3r_hil.locations import default_drive_path  # noqa: PLC0415
    from pm3r_hil.params_bus import ParamsError  # noqa: PLC0415
    from pm3r_hil.protocol import NODES, Protocol  # noqa: PLC0415

    folder = loop.out / "push"
    folder.mkdir(parents=True, exist_ok=True)
    procs = []
    with can.Bus(interface="socketcan", channel="vcan0", fd=True) as bus:
        try:
            for n in NODES:
                logf = (folder / f"drive-{n}.log").open("ab")
                argv = [str(default_drive_path()), "--channel", "vcan0", "--node", str(n)]
                argv += ["--lockstep", "--params", str(loop.nominal)]
                argv += ["--param-store", str(folder / f"set-{n}.bin")]
                procs.append(
                    subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=logf, stderr=logf)
                )
            c = client(bus, Protocol(), timeout_s=2.0)
            deadline = time.monotonic() + 10.0
            while True:  # up: each answers a read
                try:
                    for n in NODES:
                        c.set_id_of(n)
                    break
                except ParamsError:
                    if time.monotonic() > deadline:
                        raise
            pushed = c.push(values)
            return pushed, {n: c.set_id_of(n) for n in NODES}
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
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
        bus=args.bus,
        nominal=Path(args.params).absolute(),
        drive_params=Path(args.params).absolute(),
    )
    try:
        before = measure(loop, "before")
        identified = identify(loop, Path(args.params).absolute(), args)
        push = push_machine(loop, identified)
        after = measure(loop, "after")
    except CommissionError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT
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
        "goal": args.goal,
        "goal_met": met,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(format_report(report))
    passed = bool(before["checks_passed"]) and bool(after["checks_passed"])
    return 0 if met and passed else EXIT_MISSED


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
    cm.add_argument("--bus", choices=("auto", "native", "vm"), default="native")
    add_bounded(cm, "--ident-duration", B, "excitation period, s (5)", default=5.0)
    add_bounded(cm, "--harmonics", B, "excitation harmonics per axis (5)", default=5)
    add_bounded(cm, "--evaluations", B, "excitation design budget (3000)", default=3000)
    add_bounded(cm, "--goal", B, f"ff_ratio after, every axis ({GOAL_RATIO:g})", default=GOAL_RATIO)
    add_verbosity_options(cm)
    cm.set_defaults(run=commission)
