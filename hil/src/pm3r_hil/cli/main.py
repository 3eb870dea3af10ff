"""Command line: `pm3r-hil COMMAND ...` or `python -m pm3r_hil COMMAND ...`.

Exit status: 0 on success, 1 when an input file is unusable (the message names the file and what
is wrong, and nothing has been written) or an output cannot be written, 2 for a bad command line
(argparse). `run` and `vm` have their own (see their --help).
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

from pm3r_hil import __version__
from pm3r_hil.bounds import VM_BOUNDS, add_bounded
from pm3r_hil.cli.commission import add_commission_parser
from pm3r_hil.cli.compare import add_compare_parser
from pm3r_hil.cli.params import add_params_parser
from pm3r_hil.cli.run import add_run_parser
from pm3r_hil.logs import add_verbosity_options, configure
from pm3r_hil.model.energy import cumulative_work, summary_mismatches
from pm3r_hil.model.results import (
    EnergySummary,
    GuardLimits,
    ResultsFormatError,
    read_guard_limits,
    read_results,
    read_summary,
)
from pm3r_hil.testbed.guest import (
    PLANT_CHANNEL,
    BusError,
    VmJob,
    find_vm,
    project_env,
    provision_native,
    run_in_vm,
)

PROG = "pm3r-hil"
log = logging.getLogger(__name__)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "pm3r host tools: the hardware-in-the-loop check of the drives over CAN (run), "
            "a command inside a guest with vcan (vm), plots of a reference simulation (plot)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    plot = commands.add_parser(
        "plot",
        help="write PNG figures of a simulation run",
        description=(
            "Reads the results CSV (and the energy summary JSON) of `pm3r-ref simulate` and "
            "writes PNG figures into DIR: orientation, slider kinematics, torques by cause and "
            "by body, powers, cumulative energy, singularity indices. Every input is checked "
            "before anything is written."
        ),
    )
    plot.add_argument(
        "--results", required=True, type=Path, metavar="CSV", help="results CSV (SI units)"
    )
    plot.add_argument(
        "--summary",
        type=Path,
        metavar="JSON",
        help="energy summary JSON; its end values are checked against the CSV and marked",
    )
    plot.add_argument(
        "--params",
        type=Path,
        metavar="JSON",
        help="machine parameter file: its guard thresholds are drawn on the singularity plot",
    )
    plot.add_argument(
        "--out", required=True, type=Path, metavar="DIR", help="output folder (created)"
    )
    plot.add_argument(
        "--trajectory",
        metavar="NAME",
        help="trajectory name for the titles (default: the summary's, else the CSV's file name)",
    )
    add_verbosity_options(plot)
    plot.set_defaults(run=_run_plot)

    vm = commands.add_parser(
        "vm",
        help="run a command inside a guest that has a vcan bus",
        description=(
            "Boots a User-mode Linux guest (Debian's linux.uml, a kernel run as a process; "
            "about 3 s), raises the vcan interfaces in it (CAN FD, mtu 72) and runs COMMAND "
            "there as root, in this folder, standard input closed. The guest sees this "
            "machine's files read-only, except the --rwdir folders and a throw-away /tmp. "
            "Exits with COMMAND's status. For a machine whose kernel has no CAN."
        ),
    )
    vm.add_argument(
        "--channel",
        action="append",
        default=None,
        metavar="IF",
        help="an interface to create (repeatable; default vcan0 and vcan1, the drives' bus "
        "and the plant's)",
    )
    vm.add_argument(
        "--rwdir",
        type=Path,
        action="append",
        default=[],
        metavar="DIR",
        help="a folder the guest may write to (created; repeatable)",
    )
    add_bounded(
        vm,
        "--timeout",
        VM_BOUNDS,
        default=600.0,
        metavar="S",
        help_text="seconds COMMAND may take (the boot is allowed for on top; default 600)",
    )
    vm.add_argument(
        "--native-if-possible",
        action="store_true",
        help="where this kernel has (or, as root, can create) the vcan interface, run COMMAND "
        "here instead, without a guest",
    )
    add_verbosity_options(vm)
    vm.add_argument("argv", nargs=argparse.REMAINDER, metavar="-- COMMAND ...")
    vm.set_defaults(run=_run_vm)
    add_run_parser(commands)
    add_compare_parser(commands)
    add_commission_parser(commands)
    add_params_parser(commands)
    return parser


def _run_plot(args: argparse.Namespace) -> int:
    results_path: Path = args.results
    summary_path: Path | None = args.summary
    out_dir: Path = args.out

    results = read_results(results_path)
    if results.stopped is not None:
        log.warning("%s: the guard stopped the run at %s", results.source, results.stopped)
    summary: EnergySummary | None = read_summary(summary_path) if summary_path else None
    params_path: Path | None = args.params
    limits: GuardLimits | None = read_guard_limits(params_path) if params_path else None
    if out_dir.exists() and not out_dir.is_dir():
        raise ResultsFormatError(f"{out_dir}: exists and is not a folder")

    work = cumulative_work(results)
    if summary is not None:
        if summary.quadrature == "trapezoid":
            for line in summary_mismatches(results, work, summary):
                log.warning("%s vs %s: %s", summary.source, results.source, line)
        else:
            log.warning(
                "the summary uses the %r rule; its end values were not checked against the "
                "CSV's trapezoid integral",
                summary.quadrature,
            )

    # Imported here so that reading and checking inputs never pays for matplotlib.
    from pm3r_hil.check.plots import PlotInput, write_figures  # noqa: PLC0415

    trajectory: str = args.trajectory or (
        summary.trajectory if summary is not None else results_path.stem
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    written = write_figures(PlotInput(results, work, summary, limits, trajectory), out_dir)
    for path in written:
        print(path)
    return 0


def _run_vm(args: argparse.Namespace) -> int:
    argv: list[str] = list(args.argv)
    if argv and argv[0] == "--":
        argv = argv[1:]
    if not argv:
        raise BusError("no COMMAND given (pm3r-hil vm [OPTIONS] -- COMMAND ...)")
    # The guest's PATH is not this shell's: resolve the program here.
    program = shutil.which(argv[0]) if "/" not in argv[0] else argv[0]
    if program is None:
        raise BusError(f"{argv[0]}: not found on PATH")
    argv[0] = str(Path(program).absolute())
    channels: list[str] = args.channel or ["vcan0", PLANT_CHANNEL]
    if args.native_if_possible:
        verdicts = [provision_native(c) for c in channels]
        if all(v.usable for v in verdicts):
            reasons = ", ".join(v.reason for v in verdicts)
            log.info("%s: running here, no guest", reasons)
            return subprocess.run(argv, check=False).returncode
    setup, missing = find_vm()
    if setup is None:
        raise BusError("cannot start the guest:\n" + "\n".join(f"  - {m}" for m in missing))
    job = VmJob(
        argv,
        channel=channels[0],
        extra_channels=channels[1:],
        rwdirs=args.rwdir,
        timeout_s=args.timeout,
        env=project_env(),
    )
    return run_in_vm(setup, job)


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    configure(f"{PROG} {args.command}", args.verbose, args.quiet)
    try:
        status: int = args.run(args)
    except (ResultsFormatError, BusError) as exc:
        log.error("%s", exc)
        return 1
    except OSError as exc:  # an output that cannot be written (permissions, full disk)
        where = f"{exc.filename}: " if exc.filename else ""
        log.error("%s%s", where, exc.strerror or exc)
        return 1
    return status
