"""`pm3r-hil run`: the hardware-in-the-loop check of the three drives over CAN.

Provisions the bus first (pm3r_hil.bus): a native vcan when this kernel has one (created, as
root, if missing); otherwise the same command runs inside the VM, with the output folder
mounted read-write, and its report, logs and plots come back there. The checking code path is
the same in both cases: the inner run is this very command with --bus native.

Exit status: 0 when every check passed; 1 when a check failed (a value out of tolerance, a lost
frame, a fault, a timeout); 2 for a bad command line; 3 when the run could not be made (no bus
and no VM, the drives did not start or answer, a trajectory that does not fit the protocol).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from pm3r_hil.bus import (
    BusError,
    NativeVerdict,
    VmJob,
    find_vm,
    in_vm,
    no_bus_message,
    project_env,
    provision_native,
    run_in_vm,
)
from pm3r_hil.exchange import exchange, read_record, write_logs, write_pickle
from pm3r_hil.planning import expected_at, make_plan
from pm3r_hil.protocol import Protocol, ProtocolError, Variant, Vec3, Wrench
from pm3r_hil.reference import (
    Expected,
    ParamsStruct,
    Reference,
    ReferenceError,
)
from pm3r_hil.runner import (
    DriveLaunch,
    Plan,
    RunConfig,
    RunError,
    RunRecord,
    Timing,
)

EXIT_FAILED: Final = 1
EXIT_CANNOT_RUN: Final = 3
TOP: Final = Path(__file__).resolve().parents[3]
DEFAULT_PARAMS: Final = TOP / "host" / "params" / "default.json"
DEFAULT_OUT: Final = TOP / "build" / "hil" / "run"
# Where the drive programs' make targets put pm3r-drive (first found wins); $PM3R_DRIVE first.
DRIVE_CANDIDATES: Final = (
    TOP / "build" / "fw-host" / "pm3r-drive",
    TOP / "build" / "drive" / "pm3r-drive",
    TOP / "build" / "firmware" / "pm3r-drive",
)
# A VM run's time limit: boot aside (bus.VM_BOOT_ALLOWANCE_S), the drives' start and this many
# seconds per setpoint; TCG managed about 1,700 frames/s (docs/testbed.md), i.e. 400 steps of four.
VM_SETUP_S: Final = 120.0
VM_SECONDS_PER_SETPOINT: Final = 0.05


def default_drive_path() -> Path:
    env = os.environ.get("PM3R_DRIVE")
    if env:
        return Path(env)
    for path in DRIVE_CANDIDATES:
        if path.is_file():
            return path
    return DRIVE_CANDIDATES[0]


def vector3(text: str) -> Vec3:
    """argparse type: three comma-separated finite numbers, e.g. 0,0,-20."""
    parts = text.split(",")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"want three numbers X,Y,Z, got {text!r}")
    return (values[0], values[1], values[2])


def add_run_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    run = commands.add_parser(
        "run",
        help="stream a trajectory to the three drives over CAN and check them",
        description=(
            "Starts the three drive programs (or attaches to running ones with --attach), "
            "enables them, streams the setpoints of a trajectory, collects every status frame, "
            "computes the expected values with the reference model (libpm3r_ref.so) and prints "
            "a table per drive and quantity: worst error, tolerance, PASS/FAIL. Writes "
            "report.json, the CAN logs (candump -l format) and plots into --out. Where this "
            "kernel has no CAN, the same run goes inside a small VM (about 30 s to boot)."
        ),
        epilog=(
            "Exit status: 0 all checks passed, 1 a check failed, 2 bad command line, "
            "3 the run could not be made (the message says why and what to install)."
        ),
    )
    run.add_argument("--channel", default="vcan0", help="CAN interface (default vcan0)")
    run.add_argument(
        "--trajectory",
        default="coning",
        metavar="NAME|FILE",
        help="a built-in trajectory (pm3r-ref trajectories) or a CSV file in pm3r-ref's "
        "trajectory format (default coning)",
    )
    run.add_argument(
        "--rate", type=float, default=1000.0, metavar="HZ", help="setpoints per second (1000)"
    )
    run.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="seconds of trajectory to stream (default: its natural length)",
    )
    run.add_argument(
        "--params",
        type=Path,
        default=DEFAULT_PARAMS,
        metavar="FILE",
        help="machine parameters, for the reference and the drives (host/params/default.json)",
    )
    run.add_argument(
        "--variant",
        choices=("f32", "q31"),
        default="f32",
        help="the drives' core: float or fixed point (f32)",
    )
    timing = run.add_mutually_exclusive_group()
    timing.add_argument(
        "--lockstep",
        dest="timing",
        action="store_const",
        const="lockstep",
        help="one setpoint, then the three statuses, then the next (default; deterministic)",
    )
    timing.add_argument(
        "--realtime",
        dest="timing",
        action="store_const",
        const="realtime",
        help="stream by the host's clock at --rate, the drives on their own cycle timers",
    )
    run.set_defaults(timing="lockstep")
    run.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help="output folder: report.json, bus.log, plots/ (build/hil/run)",
    )
    run.add_argument(
        "--drive",
        type=Path,
        default=None,
        metavar="PROGRAM",
        help="the pm3r-drive program ($PM3R_DRIVE, else the firmware build's)",
    )
    run.add_argument(
        "--attach",
        action="store_true",
        help="use drives already running on the bus instead of starting them",
    )
    run.add_argument(
        "--drive-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="an extra argument for every drive program (repeatable), e.g. --drive-arg=--no-timing",
    )
    run.add_argument(
        "--step-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="lockstep: seconds to wait for one setpoint's statuses (2)",
    )
    run.add_argument(
        "--bus",
        choices=("auto", "native", "vm"),
        default="auto",
        help="where the bus comes from: auto (native vcan if possible, else the VM), native "
        "only, or the VM only",
    )
    wrench = run.add_argument_group(
        "external wrench",
        "a constant wrench on the platform, sent to the drives in a Wrench frame after ENABLE "
        "(before the first setpoint) and given to the reference for the expected values; any "
        "of the three alone is allowed, the others are then zero",
    )
    wrench.add_argument("--force", type=vector3, metavar="FX,FY,FZ", help="force, N, base frame")
    wrench.add_argument(
        "--point",
        type=vector3,
        metavar="PX,PY,PZ",
        help="where the force acts: m, platform frame, from O'",
    )
    wrench.add_argument(
        "--moment", type=vector3, metavar="MX,MY,MZ", help="moment, N*m, base frame"
    )
    run.add_argument(
        "--decomp",
        action="store_true",
        help="stream the drives' torque decomposition (Decomp_N after every status) and check "
        "every part, by cause and by body, against the reference with the tau tolerance",
    )
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.set_defaults(run=run_command)


def _config(args: argparse.Namespace) -> RunConfig:
    timing: Timing = "realtime" if args.timing == "realtime" else "lockstep"
    if not (math.isfinite(args.step_timeout) and args.step_timeout > 0.0):
        raise RunError(f"--step-timeout must be positive, got {args.step_timeout}")
    return RunConfig(
        trajectory=str(args.trajectory),
        params=Path(args.params).absolute(),
        rate_hz=float(args.rate),
        duration_s=args.duration,
        variant=Variant[args.variant.upper()],
        timing=timing,
        channel=str(args.channel),
        step_timeout_s=float(args.step_timeout),
        wrench=_wrench(args),
        decomp=bool(args.decomp),
    )


def _wrench(args: argparse.Namespace) -> Wrench | None:
    given = {k: getattr(args, k) for k in ("force", "point", "moment") if getattr(args, k)}
    return Wrench(**given) if given else None


@dataclass(frozen=True)
class Prepared:
    """Everything the host works out before the bus is touched."""

    ref: Reference
    params: ParamsStruct
    protocol: Protocol
    plan: Plan
    expected: Expected


def prepare(cfg: RunConfig) -> Prepared:
    ref = Reference()
    params = ref.load_params(cfg.params)
    protocol = Protocol()
    plan, expected = make_plan(ref, params, protocol, cfg)
    return Prepared(ref, params, protocol, plan, expected)


def _launch(args: argparse.Namespace) -> DriveLaunch | None:
    if args.attach:
        return None
    return DriveLaunch(Path(args.drive or default_drive_path()).absolute(), tuple(args.drive_arg))


def run_command(args: argparse.Namespace) -> int:
    out_dir = Path(args.out).absolute()
    try:
        cfg = _config(args)
        prep = prepare(cfg)
        launch = _launch(args)
        if launch is not None and not os.access(launch.program, os.X_OK):
            raise RunError(f"{launch.program}: no drive program there (build it: make drive)")
    except (ReferenceError, ProtocolError, RunError) as exc:
        print(f"pm3r-hil run: error: {exc}", file=sys.stderr)
        return EXIT_CANNOT_RUN
    native = provision_native(cfg.channel) if args.bus != "vm" else None
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        if native is not None and native.usable:
            if native.created:
                print(f"pm3r-hil run: {native.reason}", file=sys.stderr)
            record = exchange(prep.plan, prep.protocol, launch, out_dir, progress=not args.quiet)
        elif args.bus == "native" or in_vm():
            reason = native.reason if native is not None else "not asked for"
            raise RunError(f"no usable {cfg.channel}: {reason}")
        elif args.attach:
            raise RunError(
                f"--attach needs drives already on a native {cfg.channel}; a fresh VM has none "
                f"({native.reason if native is not None else '--bus vm'})"
            )
        else:
            record = exchange_in_vm(args, prep, launch, out_dir, native)
    except RunError as exc:
        print(f"pm3r-hil run: error: {exc}", file=sys.stderr)
        return EXIT_CANNOT_RUN
    return conclude(args, prep, record, out_dir)


def exchange_in_vm(
    args: argparse.Namespace,
    prep: Prepared,
    launch: DriveLaunch | None,
    out_dir: Path,
    native: NativeVerdict | None,
) -> RunRecord:
    """The exchange inside the VM (python -m pm3r_hil.exchange), with out_dir shared
    read-write; RunError with what to install when there is no VM either."""
    cfg = prep.plan.config
    setup, missing = find_vm()
    if setup is None:
        verdict = native or NativeVerdict(False, False, "not tried (--bus vm)")
        raise RunError(no_bus_message(cfg.channel, verdict, missing))
    if native is not None:
        print(f"pm3r-hil run: {native.reason}: the bus is in a VM", file=sys.stderr)
    plan_path, record_path = out_dir / "plan.pickle", out_dir / "record.pickle"
    record_path.unlink(missing_ok=True)
    write_pickle(plan_path, prep.plan)
    argv = [sys.executable, "-m", "pm3r_hil.exchange", "--plan", str(plan_path)]
    argv += ["--record", str(record_path), "--dbc", str(prep.protocol.path.absolute())]
    if launch is not None:
        argv += ["--drive", str(launch.program)]
        argv += [f"--drive-arg={a}" for a in launch.extra_args]
    argv += ["--quiet"] * bool(args.quiet)
    job = VmJob(
        argv,
        channel=cfg.channel,
        rwdirs=[out_dir],
        timeout_s=VM_SETUP_S + VM_SECONDS_PER_SETPOINT * prep.plan.count,
        cwd=TOP,
        env=project_env(),
    )
    started = time.monotonic()
    try:
        status = run_in_vm(setup, job)
    except BusError as exc:
        raise RunError(str(exc)) from exc
    print(f"pm3r-hil run: the VM ran for {time.monotonic() - started:.1f} s", file=sys.stderr)
    if status != 0 or not record_path.is_file():
        raise RunError(f"the exchange in the VM failed (exit status {status}); see above")
    record = read_record(record_path)
    plan_path.unlink(missing_ok=True)
    record_path.unlink(missing_ok=True)
    return record


def conclude(args: argparse.Namespace, prep: Prepared, record: RunRecord, out_dir: Path) -> int:
    """Judges the record on this host and writes the table, report, logs and plots."""
    # Imported here: checking needs numpy, plotting matplotlib; --help never pays for them.
    from pm3r_hil.checker import check, format_table  # noqa: PLC0415
    from pm3r_hil.report import report_document, write_plots, write_report  # noqa: PLC0415

    cfg = record.plan.config

    def reference_at(times: Sequence[float]) -> Expected:
        with prep.ref.trajectory(cfg.trajectory) as traj:
            return expected_at(prep.ref, prep.params, traj, times, cfg.wrench)

    verdict = check(record, prep.expected, reference_at)
    files = write_logs(record, out_dir)
    if not args.no_plots:
        files["plots"] = "plots/"
        write_plots(verdict, out_dir / "plots", cfg.trajectory)
    extra = {"drive_exit": {str(k): v for k, v in record.drive_exit.items()}}
    write_report(out_dir / "report.json", report_document(record, verdict, files, extra))
    where = " (bus in the VM)" if record.in_vm else ""
    print(
        f"{cfg.trajectory}: {record.sent} setpoints at {cfg.rate_hz:g} Hz, "
        f"{cfg.variant.name.lower()} drives, {cfg.timing}, {cfg.channel}{where}; "
        f"streamed in {record.wall_s:.1f} s"
    )
    print(format_table(verdict))
    print(f"report, logs and plots in {out_dir}")
    return 0 if verdict.passed else EXIT_FAILED
