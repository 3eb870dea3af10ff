"""`pm3r-hil run`: the hardware-in-the-loop check of the three drives over CAN.

Provisions the bus first (pm3r_hil.testbed.guest): a native vcan when this kernel has one (created,
as root, if missing); otherwise the bus exchange (pm3r_hil.run.exchange) runs inside a User-mode
Linux guest with the output folder mounted read-write, and its record comes back there. The plan
before it and the checks, report and plots after it run here in both cases.

Exit status: 0 when every check passed; 1 when a check failed (a value out of tolerance, a lost
frame, a fault, a timeout); 2 for a bad command line; 3 when the run could not be made (no bus
and no guest, the drives did not start or answer, a trajectory that does not fit the protocol).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Final

import can

from pm3r_hil.bounds import RUN_BOUNDS, Bound, add_bounded
from pm3r_hil.can.protocol import (
    Profile,
    Protocol,
    ProtocolError,
    Variant,
    Vec3,
    Wrench,
    package_data,
)
from pm3r_hil.locations import LocationError, default_drive_path, default_plant_path
from pm3r_hil.logs import add_verbosity_options, verbosity_argv
from pm3r_hil.model.reference import (
    Expected,
    ParamsStruct,
    Reference,
    ReferenceModelError,
)
from pm3r_hil.run.exchange import (
    BusSpec,
    error_file,
    exchange,
    read_record,
    write_json,
    write_logs,
)
from pm3r_hil.run.planning import SetpointsEvaluator, expected_at, make_plan
from pm3r_hil.run.realtime import JITTER_MS_NATIVE, JITTER_MS_VM
from pm3r_hil.run.records import (
    ClosedLoop,
    DriveLaunch,
    Plan,
    RunConfig,
    RunError,
    RunRecord,
    Timing,
    stream_time_s,
)
from pm3r_hil.run.runner import realtime_of
from pm3r_hil.testbed.guest import (
    PLANT_CHANNEL,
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

if TYPE_CHECKING:
    # Numpy comes with these; --help and the guest's exchange never import them.
    from pm3r_hil.check.closed_loop import ClosedLoopResult, DynamicsCheck, Hold

log = logging.getLogger(__name__)
EXIT_FAILED: Final = 1
EXIT_CANNOT_RUN: Final = 3
DEFAULT_PARAMS: Final = package_data("default.json")
# The drives' control cycle in a closed-loop run unless --cycle-rate says otherwise (Hz).
CYCLE_RATE_DEFAULT: Final = 10000.0
# A guest run's time limit: boot aside (bus.VM_BOOT_ALLOWANCE_S), the drives' start and this many
# seconds per setpoint. A lockstep step (four frames) takes about 1 ms in a guest on a quiet
# machine and 10 ms at load average 10 (docs/testbed.md): three times that.
VM_SETUP_S: Final = 60.0
VM_SECONDS_PER_SETPOINT: Final = 0.03
# Closed loop in the guest, on top: per control cycle (four plant-bus frames and the drive's and
# plant's turns: about 1 ms in a guest on a quiet machine, 4.5 ms at load average 10; twice that).
VM_SECONDS_PER_CYCLE: Final = 0.01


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
            "kernel has no CAN, the bus exchange goes inside a User-mode Linux guest (about 3 s "
            "to boot)."
        ),
        epilog=(
            "Exit status: 0 all checks passed, 1 a check failed, 2 bad command line, "
            "3 the run could not be made (the message says why and what to install)."
        ),
    )
    add_shared_options(run, RUN_BOUNDS, out=("build/hil/run", "report.json, bus.log, plots/"))
    run.add_argument(
        "--trajectory",
        default="coning",
        metavar="NAME|FILE",
        help="a built-in trajectory (pm3r-ref trajectories) or a CSV file in pm3r-ref's "
        "trajectory format (default coning)",
    )
    add_bounded(
        run, "--rate", RUN_BOUNDS, "setpoints per second (1000)", default=1000.0, metavar="HZ"
    )
    add_bounded(
        run,
        "--duration",
        RUN_BOUNDS,
        "seconds of trajectory to stream (default: its natural length)",
        metavar="S",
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
    add_bounded(
        run,
        "--jitter-ms",
        RUN_BOUNDS,
        "real time: how late the host may send a setpoint; the lead and the drives' "
        "watchdog follow from it and --rate, and a rate they cannot serve is refused with the "
        f"reason (default {JITTER_MS_NATIVE:g} on a native bus, {JITTER_MS_VM:g} in the guest)",
        metavar="MS",
    )
    run.add_argument(
        "--attach",
        action="store_true",
        help="use drives already running on the bus instead of starting them",
    )
    add_bounded(
        run,
        "--step-timeout",
        RUN_BOUNDS,
        "lockstep: seconds to wait for one setpoint's statuses (2)",
        default=2.0,
        metavar="S",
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
    run.add_argument(
        "--profile",
        choices=("verification", "compact"),
        default="verification",
        help="the drives' answer profile (SET_MODE): verification (default) the full Status_N "
        "per setpoint; compact SetpointCompact and Compact_N frames (open loop; real time too), "
        "checked against the reference at the setpoints as the drives decode them, with a full "
        "status requested every --full-status-every setpoints",
    )
    add_bounded(
        run,
        "--full-status-every",
        RUN_BOUNDS,
        "compact profile: REQUEST_STATUS before every N-th setpoint (default 100)",
        default=100,
        metavar="N",
    )
    add_closed_loop_options(run)
    run.set_defaults(run=run_command)


def add_shared_options(
    parser: argparse.ArgumentParser, table: Mapping[str, Bound], out: tuple[str, str]
) -> None:
    """The options `run` and `compare` share, alike in both: the bus (--channel, and
    --interface, --bitrate, --data-bitrate as python-can names them), the machine and the
    drives, where the bus comes from, the locations of what is not package data, the output
    (out: its default folder and what goes in) and the verbosity."""
    parser.add_argument(
        "--channel", default="vcan0", help="the adapter's channel, e.g. vcan0, PCAN_USBBUS1 (vcan0)"
    )
    parser.add_argument(
        "--interface",
        default="socketcan",
        choices=sorted(can.VALID_INTERFACES),
        metavar="NAME",
        help="the CAN adapter as python-can names it: socketcan (default; the only one on which "
        "drives and the plant are started here), pcan, kvaser, gs_usb, slcan, virtual, ... "
        "(the others only with `run --attach`)",
    )
    add_bounded(
        parser,
        "--bitrate",
        table,
        "arbitration bit rate, for adapters that set it themselves (socketcan: `ip link`)",
        metavar="BPS",
    )
    add_bounded(parser, "--data-bitrate", table, "CAN FD data bit rate, likewise", metavar="BPS")
    parser.add_argument(
        "--params",
        type=Path,
        default=DEFAULT_PARAMS,
        metavar="FILE",
        help="machine parameters, for the reference and the drives (host/params/default.json)",
    )
    parser.add_argument(
        "--variant",
        choices=("f32", "q31"),
        default="f32",
        help="the drives' core: float or fixed point (f32)",
    )
    parser.add_argument(
        "--drive",
        type=Path,
        metavar="PROGRAM",
        help="the pm3r-drive program ($PM3R_DRIVE, else the source tree's build)",
    )
    parser.add_argument(
        "--drive-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="an extra argument for every drive program (repeatable), e.g. --drive-arg=--no-timing",
    )
    parser.add_argument(
        "--bus",
        choices=("auto", "native", "vm"),
        default="auto",
        help="where the bus comes from: auto (native vcan if possible, else the User-mode Linux "
        "guest), native only, or the guest only",
    )
    parser.add_argument(
        "--ref-lib",
        type=Path,
        metavar="FILE",
        help="the reference library libpm3r_ref.so ($PM3R_REF_LIB, else the source tree's "
        "build/host/libpm3r_ref.so: give it where pm3r-hil is installed on its own)",
    )
    parser.add_argument(
        "--dbc",
        type=Path,
        metavar="FILE",
        help="the protocol's DBC ($PM3R_DBC, else the copy installed with pm3r_hil)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(out[0]),
        metavar="DIR",
        help=f"output folder: {out[1]} ({out[0]}, below the current folder)",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_verbosity_options(parser)


def shared_option_names() -> list[str]:
    """The namespace names of add_shared_options' options but --out (its own per command)."""
    parser = argparse.ArgumentParser(add_help=False)
    add_shared_options(parser, RUN_BOUNDS, ("", ""))
    return [a.dest for a in parser._actions if a.dest != "out"]


def add_closed_loop_options(run: argparse.ArgumentParser) -> None:
    group = run.add_argument_group(
        "closed loop",
        "the drives run their servo loops on the encoders of pm3r-plant (motors, screws and "
        "mechanism, on its own bus), which starts at the trajectory's first sample; the report "
        "gains closed_loop (following error per axis, platform orientation error)",
    )
    group.add_argument(
        "--closed-loop",
        action="store_true",
        help="close the loop through pm3r-plant (default: open loop, the drives' values only)",
    )
    group.add_argument(
        "--plant-params",
        type=Path,
        metavar="FILE",
        help="the plant's machine (default: the drives' --params; another file is a model "
        "mismatch)",
    )
    group.add_argument(
        "--ff",
        choices=("on", "off"),
        help="on (default): torque and friction feedforward; off: only the velocity "
        "feedforward. Sent as SET_FF after ENABLE",
    )
    group.add_argument(
        "--plant-channel", metavar="IF", help=f"the plant's CAN interface ({PLANT_CHANNEL})"
    )
    group.add_argument(
        "--plant-log", type=Path, metavar="FILE", help="the plant's CSV log (OUT/plant.csv)"
    )
    group.add_argument(
        "--plant",
        type=Path,
        metavar="PROGRAM",
        help="the pm3r-plant program ($PM3R_PLANT, else the source tree's build/host/pm3r-plant)",
    )
    add_bounded(
        group,
        "--cycle-rate",
        RUN_BOUNDS,
        f"control cycles per second, drives and plant ({CYCLE_RATE_DEFAULT:g}); a whole "
        "number of microseconds that divides the setpoint period",
        metavar="HZ",
    )
    add_bounded(
        group, "--substeps", RUN_BOUNDS, "the plant's RK4 sub-steps per cycle (its 4)", metavar="N"
    )
    group.add_argument(
        "--plant-arg",
        action="append",
        default=None,
        metavar="ARG",
        help="an extra plant option (repeatable), e.g. --plant-arg=--fault=jam:2@0.3",
    )
    add_bounded(
        group,
        "--settle",
        RUN_BOUNDS,
        "report.json's closed_loop_settled leaves out the first S seconds (the loops' "
        "start on a machine already moving; default 0.1); closed_loop covers the whole run",
        metavar="S",
    )
    add_bounded(
        group,
        "--hold",
        RUN_BOUNDS,
        "after a fault, stream on for S seconds so that the drives' hold runs on the "
        "plant (default 0: stop at the fault)",
        metavar="S",
    )


_CLOSED_LOOP_OPTIONS: Final = (
    "plant_params",
    "ff",
    "plant_channel",
    "plant_log",
    "plant",
    "cycle_rate",
    "substeps",
    "plant_arg",
    "hold",
    "settle",
)


def closed_loop_config(args: argparse.Namespace, rate_hz: float) -> ClosedLoop | None:
    """The ClosedLoop of --closed-loop and its options; RunError for options without it or
    values that cannot work."""
    given = [k for k in _CLOSED_LOOP_OPTIONS if getattr(args, k, None) is not None]
    if not args.closed_loop:
        if given:
            names = ", ".join("--" + k.replace("_", "-") for k in given)
            raise RunError(f"{names}: only with --closed-loop")
        return None
    cycle_rate = float(args.cycle_rate) if args.cycle_rate is not None else CYCLE_RATE_DEFAULT
    cycle_us = 1e6 / cycle_rate if math.isfinite(cycle_rate) and cycle_rate > 0.0 else 0.0
    if not (cycle_us >= 1.0 and abs(cycle_us - round(cycle_us)) < 1e-9):
        raise RunError(f"--cycle-rate {cycle_rate:g} Hz is not a whole number of microseconds")
    period_us = 1e6 / rate_hz if math.isfinite(rate_hz) and rate_hz > 0.0 else 0.0
    if abs(period_us - round(period_us)) > 1e-9 or round(period_us) % round(cycle_us) != 0:
        raise RunError(
            f"--rate {rate_hz:g} Hz: its period is not a whole number of control cycles of "
            f"{round(cycle_us)} us (--cycle-rate {cycle_rate:g})"
        )
    if args.substeps is not None and args.substeps < 1:
        raise RunError(f"--substeps must be at least 1, got {args.substeps}")
    hold = float(args.hold) if args.hold is not None else 0.0
    if not (math.isfinite(hold) and hold >= 0.0):
        raise RunError(f"--hold must be a number of seconds >= 0, got {args.hold}")
    settle = float(args.settle) if args.settle is not None else 0.1
    if not (math.isfinite(settle) and settle >= 0.0):
        raise RunError(f"--settle must be a number of seconds >= 0, got {args.settle}")
    params = Path(args.params).absolute()
    return ClosedLoop(
        plant=Path(args.plant or default_plant_path()).absolute(),
        plant_params=Path(args.plant_params).absolute() if args.plant_params else params,
        ff="off" if args.ff == "off" else "on",
        channel=str(args.plant_channel or PLANT_CHANNEL),
        cycle_us=round(cycle_us),
        log=Path(args.plant_log).absolute() if args.plant_log else None,
        substeps=args.substeps,
        plant_args=tuple(args.plant_arg or ()),
        hold_s=hold,
        settle_s=settle,
    )


def _config(args: argparse.Namespace, out_dir: Path | None = None) -> RunConfig:
    timing: Timing = "realtime" if args.timing == "realtime" else "lockstep"
    if not (math.isfinite(args.step_timeout) and args.step_timeout > 0.0):
        raise RunError(f"--step-timeout must be positive, got {args.step_timeout}")
    profile = Profile[str(args.profile).upper()]
    if profile == Profile.COMPACT and args.closed_loop:
        raise RunError(
            "--profile compact: open loop only (a closed-loop status is between the setpoints)"
        )
    if args.full_status_every < 1:
        raise RunError(f"--full-status-every must be at least 1, got {args.full_status_every}")
    closed = closed_loop_config(args, float(args.rate))
    if closed is not None and closed.log is None and out_dir is not None:
        closed = replace(closed, log=out_dir / "plant.csv")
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
        closed_loop=closed,
        profile=profile,
        full_status_every=int(args.full_status_every),
        jitter_ms=_jitter(args, timing),
    )


def _jitter(args: argparse.Namespace, timing: Timing) -> float | None:
    if args.jitter_ms is None:
        return None
    if timing != "realtime":
        raise RunError("--jitter-ms: only with --realtime")
    # Its range is the parser's (bounds.py): refused before anything starts.
    return float(args.jitter_ms)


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
    plant_params: ParamsStruct | None = None  # closed loop: the plant's machine


def prepare(cfg: RunConfig) -> Prepared:
    ref = Reference()
    params = ref.load_params(cfg.params)
    protocol = Protocol()
    plant_params = None
    if cfg.closed_loop is not None:
        # The reference's messages for a bad plant file, before anything is started.
        plant_params = ref.load_params(cfg.closed_loop.plant_params)
        if not os.access(cfg.closed_loop.plant, os.X_OK):
            raise RunError(
                f"{cfg.closed_loop.plant}: no plant program there (build it: make plant)"
            )
    plan, expected = make_plan(ref, params, protocol, cfg)
    return Prepared(ref, params, protocol, plan, expected, plant_params)


def provision(cfg: RunConfig, bus: str) -> NativeVerdict | None:
    """A native bus for the drives and, closed loop, the plant; None with --bus vm. Usable
    only if every interface is."""
    if bus == "vm":
        return None
    channels = [cfg.channel]
    if cfg.closed_loop is not None:
        channels.append(cfg.closed_loop.channel)
    verdicts = [provision_native(c) for c in dict.fromkeys(channels)]
    bad = [v for v in verdicts if not v.usable]
    if bad:
        return bad[0]
    return NativeVerdict(
        True, any(v.created for v in verdicts), "; ".join(v.reason for v in verdicts)
    )


def _launch(args: argparse.Namespace) -> DriveLaunch | None:
    if args.attach:
        return None
    return DriveLaunch(Path(args.drive or default_drive_path()).absolute(), tuple(args.drive_arg))


def use_locations(args: argparse.Namespace) -> None:
    """--ref-lib and --dbc through the variables every part reads, the guest's included (it takes
    the PM3R_* variables along)."""
    for option, variable in (("ref_lib", "PM3R_REF_LIB"), ("dbc", "PM3R_DBC")):
        value = getattr(args, option, None)
        if value is not None:
            os.environ[variable] = str(Path(value).absolute())


def run_command(args: argparse.Namespace) -> int:
    use_locations(args)
    out_dir = Path(args.out).absolute()
    try:
        cfg = _config(args, out_dir)
        spec = bus_spec(args)
        prep = prepare(cfg)
        launch = _launch(args)
        if spec.interface != "socketcan":
            return _run_on_adapter(args, prep, launch, out_dir, spec)
        if launch is not None and not os.access(launch.program, os.X_OK):
            raise RunError(f"{launch.program}: no drive program there (build it: make drive)")
    except (ReferenceModelError, ProtocolError, RunError, LocationError) as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    native = provision(cfg, args.bus)
    try:
        if cfg.timing == "realtime":
            # The lead and watchdog of where the exchange will run, refused before it starts.
            vm = in_vm() or native is None or not native.usable
            log.info("%s", realtime_of(cfg, vm).describe())
        out_dir.mkdir(parents=True, exist_ok=True)
        if native is not None and native.usable:
            if native.created:
                log.info("%s", native.reason)
            record = exchange(prep.plan, prep.protocol, launch, out_dir, progress=not args.quiet)
        elif args.bus == "native" or in_vm():
            reason = native.reason if native is not None else "not asked for"
            raise RunError(f"no usable {cfg.channel}: {reason}")
        elif args.attach:
            raise RunError(
                f"--attach needs drives already on a native {cfg.channel}; a fresh guest has none "
                f"({native.reason if native is not None else '--bus vm'})"
            )
        else:
            result = exchange_in_vm(args, [(prep, out_dir)], launch, native)[0]
            if isinstance(result, RunError):
                raise result
            record = result
    except RunError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    return conclude(args, prep, record, out_dir)


def bus_spec(args: argparse.Namespace) -> BusSpec:
    """The adapter of --interface, --bitrate and --data-bitrate; RunError for a combination
    that cannot work."""
    interface = str(getattr(args, "interface", "socketcan"))
    bitrate, data_bitrate = getattr(args, "bitrate", None), getattr(args, "data_bitrate", None)
    if interface == "socketcan" and (bitrate is not None or data_bitrate is not None):
        raise RunError(
            "--bitrate/--data-bitrate: a SocketCAN interface's bit rates are set on it "
            "(ip link set IF type can bitrate N dbitrate M fd on), not by pm3r-hil"
        )
    if bitrate is not None and data_bitrate is not None and data_bitrate < bitrate:
        raise RunError(f"--data-bitrate {data_bitrate} is below --bitrate {bitrate}")
    return BusSpec(interface, bitrate, data_bitrate)


def _run_on_adapter(
    args: argparse.Namespace,
    prep: Prepared,
    launch: DriveLaunch | None,
    out_dir: Path,
    spec: BusSpec,
) -> int:
    """A run through a python-can adapter other than SocketCAN: drives already on its bus."""
    try:
        if launch is not None or prep.plan.config.closed_loop is not None:
            raise RunError(
                f"--interface {spec.interface}: pm3r-drive and pm3r-plant run on SocketCAN only, "
                "so only socketcan starts local drives; on this adapter, use --attach with the "
                "drives already on its bus (and no --closed-loop)"
            )
        if args.bus == "vm":
            raise RunError(f"--interface {spec.interface}: the guest has SocketCAN only")
        out_dir.mkdir(parents=True, exist_ok=True)
        record = exchange(
            prep.plan, prep.protocol, None, out_dir, progress=not args.quiet, bus_spec=spec
        )
    except RunError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    return conclude(args, prep, record, out_dir)


def vm_time_limit(plan: Plan) -> float:
    """Seconds a run may take inside the guest, its setup included, boot aside."""
    limit = VM_SECONDS_PER_SETPOINT * plan.count
    cl = plan.config.closed_loop
    if cl is not None and plan.time_us:
        cycles = (plan.time_us[-1] - plan.time_us[0]) / cl.cycle_us + cl.hold_s * 1e6 / cl.cycle_us
        limit += VM_SECONDS_PER_CYCLE * cycles
    return VM_SETUP_S + limit


def exchange_in_vm(
    args: argparse.Namespace,
    runs: Sequence[tuple[Prepared, Path]],
    launch: DriveLaunch | None,
    native: NativeVerdict | None,
) -> list[RunRecord | RunError]:
    """The exchanges of the runs, one after the other, inside one guest (python -m
    pm3r_hil.run.exchange), with each run's output folder shared read-write; per run its record or
    the RunError saying why it could not be made. RunError with what to install when there is
    no guest at all."""
    channel = runs[0][0].plan.config.channel
    setup, missing = find_vm()
    if setup is None:
        verdict = native or NativeVerdict(False, False, "not tried (--bus vm)")
        raise RunError(no_bus_message(channel, verdict, missing))
    if native is not None:
        log.info("%s: the bus is in a User-mode Linux guest", native.reason)
    argv = [sys.executable, "-m", "pm3r_hil.run.exchange", "--dbc", str(runs[0][0].protocol.path)]
    rwdirs: list[Path] = []
    extra_channels: list[str] = []
    paths = []
    for prep, out_dir in runs:
        plan_path, record_path = out_dir / "plan.json", out_dir / "record.json"
        record_path.unlink(missing_ok=True)
        error_file(record_path).unlink(missing_ok=True)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json(plan_path, prep.plan)
        argv += ["--plan", str(plan_path), "--record", str(record_path)]
        paths.append((plan_path, record_path))
        rwdirs.append(out_dir)
        cl = prep.plan.config.closed_loop
        if cl is not None:
            extra_channels.append(cl.channel)
            if cl.log is not None and not cl.log.parent.is_relative_to(out_dir):
                rwdirs.append(cl.log.parent)
    if launch is not None:
        argv += ["--drive", str(launch.program)]
        argv += [f"--drive-arg={a}" for a in launch.extra_args]
    argv += verbosity_argv(args.verbose, args.quiet)
    job = VmJob(
        argv,
        channel=channel,
        extra_channels=[c for c in dict.fromkeys(extra_channels) if c != channel],
        rwdirs=list(dict.fromkeys(rwdirs)),
        timeout_s=sum(vm_time_limit(prep.plan) for prep, _ in runs),
        env=project_env(),
        to_stderr=True,
    )
    started = time.monotonic()
    try:
        status = run_in_vm(setup, job)
    except BusError as exc:
        raise RunError(str(exc)) from exc
    log.info("the guest ran for %.1f s", time.monotonic() - started)
    results: list[RunRecord | RunError] = []
    for plan_path, record_path in paths:
        if record_path.is_file():
            results.append(read_record(record_path))
            record_path.unlink(missing_ok=True)
        elif error_file(record_path).is_file():
            why = error_file(record_path).read_text(encoding="utf-8").strip()
            results.append(RunError(f"the exchange in the guest failed: {why}"))
        else:
            results.append(RunError(f"the exchange in the guest failed (exit status {status})"))
        plan_path.unlink(missing_ok=True)
    return results


def conclude(args: argparse.Namespace, prep: Prepared, record: RunRecord, out_dir: Path) -> int:
    """Judges the record on this host and writes the table, report, logs and plots."""
    # Imported here: checking needs numpy, plotting matplotlib; --help never pays for them.
    from pm3r_hil.check.checker import check, format_table  # noqa: PLC0415
    from pm3r_hil.check.plots import write_following_error_plot  # noqa: PLC0415
    from pm3r_hil.check.report import report_document, write_plots, write_report  # noqa: PLC0415

    cfg = record.plan.config

    def reference_at(times: Sequence[float]) -> Expected:
        with prep.ref.trajectory(cfg.trajectory) as traj:
            return expected_at(prep.ref, prep.params, traj, times, cfg.wrench)

    closed = analyse_closed_loop(prep, record) if cfg.closed_loop is not None else None
    verdict = check(
        record,
        prep.expected,
        reference_at,
        closed.dynamics if closed is not None else None,
        SetpointsEvaluator(prep.ref, prep.params, cfg.wrench),
    )
    files = write_logs(record, out_dir)
    if not args.no_plots:
        files["plots"] = "plots/"
        write_plots(verdict, out_dir / "plots", cfg.trajectory)
        if closed is not None and closed.result is not None:
            write_following_error_plot(closed.result, out_dir / "plots", cfg.trajectory)
    extra: dict[str, object] = {"drive_exit": {str(k): v for k, v in record.drive_exit.items()}}
    if closed is not None:
        extra.update(closed.documents(record))
    write_report(out_dir / "report.json", report_document(record, verdict, files, extra))
    where = " (bus in the guest)" if record.in_vm else ""
    print(
        f"{cfg.trajectory}: {record.sent} setpoints at {cfg.rate_hz:g} Hz, "
        f"{cfg.variant.name.lower()} drives, {cfg.timing}, {cfg.channel}{where}; "
        f"streamed in {record.wall_s:.1f} s"
    )
    print(format_table(verdict))
    if closed is not None:
        print(closed.table(record))
    print(f"report, logs and plots in {out_dir}")
    return 0 if verdict.passed else EXIT_FAILED


@dataclass(frozen=True)
class ClosedLoopAnalysis:
    """A closed-loop run's own findings, from its record and the plant's log."""

    result: ClosedLoopResult | None  # None if the plant left no log
    dynamics: DynamicsCheck | None
    hold: Hold | None  # after a fault, what the plant's motors did
    log_problem: str | None

    def documents(self, record: RunRecord) -> dict[str, object]:
        """report.json's closed_loop (the contract's keys) and plant (how it ran)."""
        cl = record.plan.config.closed_loop
        assert cl is not None
        plant = record.plant
        closed: dict[str, object] = (
            self.result.document()
            if self.result is not None
            else {
                "ff": cl.ff,
                "following_error_rad": None,
                "platform_error_rad": None,
            }
        )
        settled: dict[str, object] | None = None
        if self.result is not None:
            settled = {**self.result.since(cl.settle_s).document(), "from_s": cl.settle_s}
        return {
            "closed_loop": closed,
            "closed_loop_settled": settled,
            "plant": {
                "params": str(cl.plant_params),
                "channel": cl.channel,
                "cycle_us": cl.cycle_us,
                "substeps": cl.substeps,
                "options": list(cl.plant_args),
                "log": plant.log if plant is not None else None,
                "log_problem": self.log_problem,
                "exit_status": plant.exit_status if plant is not None else None,
                "summary": plant.summary if plant is not None else None,
                "hold_s": cl.hold_s,
                "hold_sent": record.hold_sent,
                "hold": self.hold.document() if self.hold is not None else None,
            },
        }

    def table(self, record: RunRecord) -> str:
        """The closed-loop section of the table on stdout."""
        cl = record.plan.config.closed_loop
        assert cl is not None
        lines = [
            f"closed loop: feedforward {cl.ff}, control cycle {cl.cycle_us} us "
            f"({cl.cycle_rate_hz / 1e3:g} kHz), plant {cl.plant_params.name}"
            + (f", {cl.substeps} sub-steps" if cl.substeps is not None else ""),
        ]
        if self.result is None:
            lines.append(f"  no plant log: {self.log_problem}")
            return "\n".join(lines)
        settled = self.result.since(cl.settle_s)
        lines.append(
            f"{'axis':<6}{'following error RMS':>22}{'max':>14}"
            f"{f'RMS from {cl.settle_s:g} s':>20}{'max':>14}  unit"
        )
        for node, series in sorted(self.result.following.items()):
            later = settled.following[node]
            lines.append(
                f"{node:<6}{series.rms:>22.4e}{series.max:>14.4e}{later.rms:>20.4e}"
                f"{later.max:>14.4e}  rad"
            )
        p = self.result.platform
        if p is not None:
            lines.append(f"{'platform orientation error':<28}{p.rms:>.4e}{p.max:>14.4e}  rad")
        if self.hold is not None:
            h = self.hold
            drift = ", ".join(f"{d:.3e}" for d in h.drift)
            omega = ", ".join(f"{w:.3e}" for w in h.omega_end)
            lines.append(
                f"hold from t = {h.t_fault:.4f} s to {h.t_end:.4f} s: motor drift {drift} rad, "
                f"|omega| at the end {omega} rad/s"
            )
        return "\n".join(lines)


def analyse_closed_loop(prep: Prepared, record: RunRecord) -> ClosedLoopAnalysis:
    """The following and platform errors, the plant log's dynamics check and the hold."""
    from pm3r_hil.check.closed_loop import (  # noqa: PLC0415
        PlantLogError,
        check_plant_dynamics,
        closed_loop_result,
        hold_after,
        jam_time,
        read_plant_log,
    )

    cl = record.plan.config.closed_loop
    assert cl is not None and prep.plant_params is not None
    log_path = cl.log
    if log_path is None:
        return ClosedLoopAnalysis(None, None, None, "no log file was asked for")
    try:
        log = read_plant_log(log_path)
    except PlantLogError as exc:
        return ClosedLoopAnalysis(None, None, None, str(exc))
    result = closed_loop_result(record, prep.expected.phi, log)
    dynamics = check_plant_dynamics(prep.ref, prep.plant_params, log, jam_time(cl.plant_args))
    t0 = record.plan.time_us[0]
    faults = [stream_time_s(f.time_us, t0) for n in record.nodes.values() for f in n.faults]
    hold = hold_after(log, min(faults)) if faults else None
    return ClosedLoopAnalysis(result, dynamics, hold, None)
