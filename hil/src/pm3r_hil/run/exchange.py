"""`python -m pm3r_hil.run.exchange`: the bus half of `pm3r-hil run`, run where the bus is.

`pm3r-hil run` plans on the host (reference model, encoding), then calls runner.execute either
in its own process (native vcan) or through this module inside the guest, and judges the record on
the host either way. Here: read the plan (JSON written by `pm3r-hil run` in its own output
folder, pm3r_hil.run.record_json), start the drives or attach to them, stream, and write the record
(JSON) next to it. Only python-can and cantools are imported (not numpy), so that it starts quickly.

Exit status: 0 when the exchange was carried out (whatever its checks will say), 3 when it could
not be (the message says why), 2 for a bad command line.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import can

from pm3r_hil.can.candump import write_candump
from pm3r_hil.can.protocol import Protocol, ProtocolError
from pm3r_hil.logs import add_verbosity_options, configure
from pm3r_hil.run import record_json
from pm3r_hil.run.records import DriveLaunch, Plan, RunError, RunRecord
from pm3r_hil.run.runner import DriveProcesses, PlantProcess, execute

EXIT_CANNOT_RUN: Final = 3
PROG: Final = "pm3r-hil run (exchange)"
log = logging.getLogger(__name__)


def write_json(path: Path, obj: Plan | RunRecord) -> None:
    record_json.write(path, obj)


def read_plan(path: Path) -> Plan:
    return record_json.read(path, Plan, "a plan written by pm3r-hil run")


def read_record(path: Path) -> RunRecord:
    return record_json.read(path, RunRecord, "a record written by pm3r_hil.run.exchange")


def write_logs(record: RunRecord, out_dir: Path) -> dict[str, str]:
    """The run's CAN logs (pm3r_hil.can.candump): bus.log, the capture; bus-canonical.log in
    lockstep. Returns their file names by role."""
    channel = record.plan.config.channel
    files = {"capture_log": "bus.log"}
    write_candump(out_dir / "bus.log", channel, record.capture)
    if record.canonical:
        write_candump(out_dir / "bus-canonical.log", channel, record.canonical)
        files["canonical_log"] = "bus-canonical.log"
    if write_servo_csv(out_dir / "servo.csv", record):
        files["servo_log"] = "servo.csv"
    return files


SERVO_CSV_HEADER = (
    "t,theta_meas_1,theta_meas_2,theta_meas_3,tau_mean_1,tau_mean_2,tau_mean_3,"
    "tau_motor_1,tau_motor_2,tau_motor_3"
)


def write_servo_csv(path: Path, record: RunRecord) -> bool:
    """Closed loop: OUT/servo.csv, one row per setpoint every drive answered with a Servo_N
    frame: its time (s, the frame's time_us), each drive's measured angle (rad), mean and last
    torque (N*m). What pm3r-ident fits from (a real machine's drives give the same). False
    (nothing written) in open loop."""
    nodes = [record.nodes[n] for n in sorted(record.nodes)]
    if len(nodes) != 3 or not all(n.servo for n in nodes):
        return False
    seqs = sorted(set.intersection(*(set(n.servo) for n in nodes)))
    with path.open("w", encoding="utf-8") as f:
        f.write(SERVO_CSV_HEADER + "\n")
        for k in seqs:
            sv = [n.servo[k] for n in nodes]
            cells = [f"{sv[0].time_us * 1e-6:.6f}"]
            cells += [f"{s.theta_meas:.10g}" for s in sv]
            cells += [f"{s.tau_mean:.10g}" for s in sv]
            cells += [f"{s.tau_motor:.10g}" for s in sv]
            f.write(",".join(cells) + "\n")
    return True


@dataclass(frozen=True)
class BusSpec:
    """A CAN adapter as python-can names it: interface (socketcan, pcan, kvaser, gs_usb, slcan,
    virtual, ...), its channel, and the bit rates where the adapter sets them itself (SocketCAN
    takes them from `ip link`). None: the adapter's own setting."""

    interface: str = "socketcan"
    bitrate: int | None = None  # bit/s, arbitration phase
    data_bitrate: int | None = None  # bit/s, CAN FD data phase


def open_bus(channel: str, spec: BusSpec | None = None) -> can.BusABC:
    spec = spec or BusSpec()
    rates = {"bitrate": spec.bitrate, "data_bitrate": spec.data_bitrate}
    given: dict[str, Any] = {k: v for k, v in rates.items() if v is not None}
    return can.Bus(interface=spec.interface, channel=channel, fd=True, **given)


def exchange(  # noqa: PLR0913
    plan: Plan,
    protocol: Protocol,
    launch: DriveLaunch | None,
    log_dir: Path,
    *,
    progress: bool,
    bus_spec: BusSpec | None = None,
) -> RunRecord:
    """Drives started (launch) or attached to (None), the plan streamed on SocketCAN; in closed
    loop the plant started first and stopped last. On a RunError the message ends with what
    the drives and the plant printed."""
    drives = DriveProcesses(launch, plan.config, log_dir) if launch is not None else None
    plant = PlantProcess(plan, log_dir) if plan.config.closed_loop is not None else None
    record: RunRecord | None = None
    try:
        with open_bus(plan.config.channel, bus_spec) as bus:
            record = execute(plan, protocol, bus, drives, progress=progress, plant=plant)
    except (OSError, can.CanError) as exc:
        raise RunError(f"{plan.config.channel}: {exc}{_drive_output(drives, plant)}") from exc
    except RunError as exc:
        raise RunError(f"{exc}{_drive_output(drives, plant)}") from exc
    finally:
        if drives is not None:
            codes = drives.stop()
            if record is not None:
                record.drive_exit = codes
        if plant is not None:
            plant.stop()
    return record


def _drive_output(drives: DriveProcesses | None, plant: PlantProcess | None = None) -> str:
    parts = []
    if drives is not None:
        drives.stop()
        for node in drives.procs:
            text = drives.output(node).strip()
            if text:
                parts.append(f"\n--- drive {node} said:\n{text[-1500:]}")
    if plant is not None:
        plant.stop()
        text = plant.output().strip()
        if text:
            parts.append(f"\n--- the plant said:\n{text[-1500:]}")
    return "".join(parts)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m pm3r_hil.run.exchange",
        description=(
            "The bus half of `pm3r-hil run` (which calls it inside the guest): reads its plan, "
            "starts or attaches to the drives, streams, writes the record."
        ),
    )
    parser.add_argument(
        "--plan",
        type=Path,
        action="append",
        required=True,
        help="plan (JSON) from pm3r-hil run (repeatable: the runs go one after the other)",
    )
    parser.add_argument(
        "--record",
        type=Path,
        action="append",
        required=True,
        help="where to write the record (one per --plan, in the same order)",
    )
    parser.add_argument("--dbc", type=Path, required=True, help="the protocol's DBC")
    parser.add_argument("--drive", type=Path, help="the pm3r-drive program (else: --attach)")
    parser.add_argument("--drive-arg", action="append", default=[], metavar="ARG")
    add_verbosity_options(parser)
    args = parser.parse_args(argv)
    configure(PROG, args.verbose, args.quiet)
    if len(args.plan) != len(args.record):
        parser.error(f"{len(args.plan)} --plan but {len(args.record)} --record")
    try:
        protocol = Protocol(args.dbc)
    except ProtocolError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    launch = DriveLaunch(args.drive, tuple(args.drive_arg)) if args.drive else None
    status = 0
    # One run failing to be made does not stop the others: its reason goes to RECORD.error,
    # beside where its record would have been.
    for plan_path, record_path in zip(args.plan, args.record, strict=True):
        error_path = error_file(record_path)
        error_path.unlink(missing_ok=True)
        try:
            plan = read_plan(plan_path)
            record = exchange(plan, protocol, launch, record_path.parent, progress=not args.quiet)
            write_json(record_path, record)
        except (RunError, OSError) as exc:
            log.error("%s", exc)
            error_path.write_text(f"{exc}\n", encoding="utf-8")
            status = EXIT_CANNOT_RUN
    return status


def error_file(record_path: Path) -> Path:
    """Where the exchange writes why a run could not be made (instead of its record)."""
    return record_path.with_suffix(record_path.suffix + ".error")


if __name__ == "__main__":
    sys.exit(main())
