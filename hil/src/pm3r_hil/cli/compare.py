"""`pm3r-hil compare`: what the feedforward is for, measured. The open-loop check of `pm3r-hil
run`, then closed-loop runs of the same trajectory with the feedforward off and on, and a table
of the RMS following error per axis, off and on, and their ratio; all in one guest boot where
the bus needs a guest (pm3r_hil.testbed.guest), at the same control cycle either way.

Cases are the product of --trajectory, --plant-params (the drives' machine by default), --kp
(the drives' default by default) and --substeps (the plant's default by default), each run
with --ff off and --ff on. Every run is a `pm3r-hil run` of its own (same checks, report and
plots) in OUT/<case>-ff-off and OUT/<case>-ff-on; the open-loop run (of the first trajectory)
in OUT/run; the comparison in OUT/compare.json.

Exit status: 0 when every run passed its checks (and, with --require-goal, every ratio is
within --goal); 1 otherwise; 2 bad command line; 3 a run could not be made.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from pm3r_hil.bounds import COMPARE_BOUNDS as B
from pm3r_hil.bounds import add_bounded
from pm3r_hil.can.protocol import ProtocolError
from pm3r_hil.check.goals import CLOSED_LOOP
from pm3r_hil.cli.run import (
    CYCLE_RATE_DEFAULT,
    EXIT_CANNOT_RUN,
    EXIT_FAILED,
    Prepared,
    _config,
    _launch,
    add_run_parser,
    add_shared_options,
    bus_spec,
    conclude,
    exchange_in_vm,
    prepare,
    shared_option_names,
    use_locations,
)
from pm3r_hil.locations import LocationError
from pm3r_hil.model.reference import ReferenceModelError
from pm3r_hil.run.exchange import exchange
from pm3r_hil.run.records import FROM_REST_S, DriveLaunch, RunError, RunRecord, from_rest
from pm3r_hil.testbed.guest import PLANT_CHANNEL, NativeVerdict, in_vm, provision_native

log = logging.getLogger(__name__)
# The issue's goal: RMS following error with the feedforward at most this fraction of without.
GOAL_RATIO: Final = CLOSED_LOOP.ratio  # pm3r_hil/data/goals.toml


@dataclass(frozen=True)
class Case:
    """One comparison: a trajectory, a plant machine, a gain, a plant step."""

    trajectory: str
    plant_params: Path | None  # None: the drives' machine
    kp: float | None  # 1/s; None: the drives' default
    substeps: int | None  # None: the plant's default

    def name(self) -> str:
        parts = [Path(self.trajectory).stem.replace(":", "-")]
        if self.plant_params is not None:
            parts.append(self.plant_params.stem)
        if self.kp is not None:
            parts.append(f"kp{self.kp:g}")
        if self.substeps is not None:
            parts.append(f"sub{self.substeps}")
        return "-".join(parts)

    def document(self) -> dict[str, object]:
        return {
            "trajectory": self.trajectory,
            "plant_params": str(self.plant_params) if self.plant_params else None,
            "kp": self.kp,
            "substeps": self.substeps,
        }


_EPILOG: Final = (
    "Exit status: 0 every run passed (and every ratio is within --goal with --require-goal), "
    "1 otherwise, 2 bad command line, 3 a run could not be made."
)


def add_compare_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    description = (
        "Runs `pm3r-hil run` on the trajectory (open loop), then with --closed-loop --ff off and "
        "--ff on for every case (the product of --trajectory, --plant-params, --kp and "
        "--substeps), and prints the RMS following error per axis off and on and the ratio "
        "against the goal. One guest boot (User-mode Linux) for all runs where the bus needs one."
    )
    helps = "the open-loop check, then closed loop with the feedforward off and on"
    cmp = commands.add_parser("compare", help=helps, description=description, epilog=_EPILOG)
    cmp.add_argument(
        "--trajectory", action="append", metavar="NAME|FILE", help="repeatable (coning)"
    )
    add_bounded(cmp, "--rate", B, "setpoints/s (1000)", default=1000.0, metavar="HZ")
    add_bounded(
        cmp,
        "--duration",
        B,
        metavar="S",
        help_text="seconds of each closed-loop run (default: the trajectory's natural length; the "
        "open-loop run always streams that)",
    )
    add_shared_options(cmp, B, out=("build/hil", "compare.json and a folder per run"))
    cmp.add_argument(
        "--plant-params",
        type=Path,
        action="append",
        metavar="FILE",
        help="a plant machine (repeatable; default the drives' --params)",
    )
    add_bounded(
        cmp,
        "--kp",
        B,
        action="append",
        metavar="1/S",
        help_text="a position loop gain for the drives (repeatable; default theirs)",
    )
    add_bounded(
        cmp,
        "--substeps",
        B,
        action="append",
        metavar="N",
        help_text="plant sub-steps per cycle (repeatable; default the plant's)",
    )
    add_bounded(
        cmp,
        "--cycle-rate",
        B,
        default=CYCLE_RATE_DEFAULT,
        metavar="HZ",
        help_text=f"the drives' and plant's control cycles per second ({CYCLE_RATE_DEFAULT:g})",
    )
    cmp.add_argument(
        "--plant",
        type=Path,
        metavar="PROGRAM",
        help="the pm3r-plant program ($PM3R_PLANT, else the source tree's build/host/pm3r-plant)",
    )
    add_bounded(
        cmp,
        "--settle",
        B,
        default=0.1,
        metavar="S",
        help_text="the settled ratios beside the whole run's leave out the first S seconds of "
        "each run (0.1)",
    )
    add_bounded(
        cmp,
        "--from-rest",
        B,
        default=FROM_REST_S,
        metavar="S",
        help_text="the closed-loop runs start from rest: each trajectory faded in over S seconds "
        f"(from_rest:S:NAME; {FROM_REST_S:g}; 0 runs it as it is, the plant starting at its "
        "speed); the open-loop check streams the trajectory itself",
    )
    cmp.add_argument("--no-open-loop", action="store_true", help="skip the open-loop run")
    add_bounded(
        cmp,
        "--goal",
        B,
        default=GOAL_RATIO,
        metavar="RATIO",
        help_text=f"the ratio (FF on / FF off) the table judges against ({GOAL_RATIO:g})",
    )
    cmp.add_argument(
        "--require-goal", action="store_true", help="a ratio beyond --goal fails the command"
    )
    add_bounded(
        cmp, "--step-timeout", B, "lockstep: seconds per setpoint (5)", default=5.0, metavar="S"
    )
    cmp.set_defaults(run=compare_command)


def cases(args: argparse.Namespace) -> list[Case]:
    return [
        Case(trajectory=t, plant_params=p, kp=k, substeps=n)
        for t in (args.trajectory or ["coning"])
        for p in (args.plant_params or [None])
        for k in (args.kp or [None])
        for n in (args.substeps or [None])
    ]


def run_namespace(
    args: argparse.Namespace, trajectory: str, case: Case | None, ff: str | None
) -> argparse.Namespace:
    """The `pm3r-hil run` options of one run (case None: the open-loop one): run's defaults
    (its parser's: lockstep, verification profile, no wrench), compare's values of the options
    both have, and the case's."""
    parser = argparse.ArgumentParser()
    add_run_parser(parser.add_subparsers())
    ns = parser.parse_args(["run"])
    for name in [*shared_option_names(), "rate", "step_timeout"]:
        setattr(ns, name, getattr(args, name))
    ns.trajectory, ns.drive_arg, ns.kp_args = trajectory, list(args.drive_arg), ()
    if case is not None:
        for name in ("duration", "plant", "cycle_rate", "settle"):  # closed loop only
            setattr(ns, name, getattr(args, name))
        ns.trajectory = from_rest(trajectory, args.from_rest)
        ns.closed_loop, ns.ff = True, ff
        ns.plant_params, ns.substeps = case.plant_params, case.substeps
        if case.kp is not None:
            ns.kp_args = ("--kp", f"{case.kp:g}")
    return ns


@dataclass
class Planned:
    label: str
    namespace: argparse.Namespace
    prep: Prepared
    out_dir: Path
    case: Case | None
    ff: str | None


def compare_command(args: argparse.Namespace) -> int:
    use_locations(args)
    out = Path(args.out).absolute()
    all_cases = cases(args)
    try:
        native = _native(args)
        if not (math.isfinite(args.goal) and args.goal > 0.0):
            raise RunError(f"--goal must be a positive ratio, got {args.goal}")
        planned: list[Planned] = []
        if not args.no_open_loop:
            ns = run_namespace(args, all_cases[0].trajectory, None, None)
            planned.append(_plan("open loop", ns, out / "run", None, None))
        for case in all_cases:
            for ff in ("off", "on"):
                ns = run_namespace(args, case.trajectory, case, ff)
                planned.append(
                    _plan(f"{case.name()} ff {ff}", ns, out / f"{case.name()}-ff-{ff}", case, ff)
                )
        launch = _launch(planned[0].namespace)
        assert launch is not None
    except (ReferenceModelError, ProtocolError, RunError, LocationError) as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    try:
        records = _exchange_all(args, planned, launch, native)
    except RunError as exc:
        log.error("%s", exc)
        return EXIT_CANNOT_RUN
    statuses: dict[str, int] = {}
    for item, rec in zip(planned, records, strict=True):
        print(f"\n== {item.label} ({item.out_dir})")
        if isinstance(rec, RunError):
            log.error("%s: %s", item.label, rec)
            statuses[item.label] = EXIT_CANNOT_RUN
        else:
            statuses[item.label] = conclude(item.namespace, item.prep, rec, item.out_dir)
    document = comparison(args, planned, statuses, out)
    (out / "compare.json").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    print()
    print(format_comparison(document))
    print(f"comparison in {out / 'compare.json'}")
    if any(s == EXIT_CANNOT_RUN for s in statuses.values()):
        return EXIT_CANNOT_RUN
    failed = any(s != 0 for s in statuses.values())
    missed = args.require_goal and not document["goal_met"]
    return EXIT_FAILED if failed or missed else 0


def _plan(
    label: str,
    ns: argparse.Namespace,
    out_dir: Path,
    case: Case | None,
    ff: str | None,
) -> Planned:
    cfg = _config(ns, out_dir)
    if cfg.closed_loop is not None and ns.kp_args:
        from dataclasses import replace  # noqa: PLC0415

        cfg = replace(cfg, closed_loop=replace(cfg.closed_loop, drive_args=tuple(ns.kp_args)))
    return Planned(label, ns, prepare(cfg), out_dir, case, ff)


def _native(args: argparse.Namespace) -> NativeVerdict | None:
    """The native buses (drives' and plant's), or None with --bus vm; RunError for an adapter
    other than SocketCAN or bit rates that cannot be set (run's rules)."""
    spec = bus_spec(args)
    if spec.interface != "socketcan":
        raise RunError(
            f"--interface {spec.interface}: compare starts pm3r-drive and pm3r-plant, which "
            "run on SocketCAN only (pm3r-hil run --attach drives other adapters, open loop)"
        )
    if args.bus == "vm":
        return None
    verdicts = [provision_native(c) for c in dict.fromkeys((args.channel, PLANT_CHANNEL))]
    bad = [v for v in verdicts if not v.usable]
    return bad[0] if bad else NativeVerdict(True, False, "; ".join(v.reason for v in verdicts))


def _exchange_all(
    args: argparse.Namespace,
    planned: list[Planned],
    launch: DriveLaunch,
    native: NativeVerdict | None,
) -> list[RunRecord | RunError]:
    """Every run's exchange: on the native bus one by one, else all in one VM."""
    if native is not None and native.usable:
        results: list[RunRecord | RunError] = []
        for p in planned:
            p.out_dir.mkdir(parents=True, exist_ok=True)
            try:
                results.append(
                    exchange(p.prep.plan, p.prep.protocol, launch, p.out_dir, progress=False)
                )
            except RunError as exc:
                results.append(exc)
        return results
    if args.bus == "native" or in_vm():
        raise RunError(f"no usable bus: {native.reason if native else 'not asked for'}")
    return exchange_in_vm(args, [(p.prep, p.out_dir) for p in planned], launch, native)


def _report(out_dir: Path) -> dict[str, object]:
    try:
        doc = json.loads((out_dir / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}


def comparison(
    args: argparse.Namespace, planned: list[Planned], statuses: dict[str, int], out: Path
) -> dict[str, object]:
    """compare.json: per case the closed_loop documents with the feedforward off and on, the
    ratios per axis and the goal; the open-loop run's verdict."""
    from pm3r_hil.check.closed_loop import ratios  # noqa: PLC0415

    by_case: dict[str, dict[str, Planned]] = {}
    open_loop: dict[str, object] | None = None
    for p in planned:
        if p.case is None:
            open_loop = {
                "dir": str(p.out_dir.relative_to(out)),
                "passed": statuses[p.label] == 0,
            }
        else:
            by_case.setdefault(p.case.name(), {})[str(p.ff)] = p
    rows = []
    in_vm_seen = False
    for name, pair in by_case.items():
        off, on = _report(pair["off"].out_dir), _report(pair["on"].out_dir)
        in_vm_seen = in_vm_seen or bool(off.get("in_vm")) or bool(on.get("in_vm"))
        cl_off, cl_on = _doc(off, "closed_loop"), _doc(on, "closed_loop")
        st_off, st_on = _doc(off, "closed_loop_settled"), _doc(on, "closed_loop_settled")
        # The headline is the whole run (from rest); the settled figure beside it.
        ratio = ratios(cl_off, cl_on)
        case = pair["off"].case
        assert case is not None
        rows.append(
            {
                "name": name,
                **case.document(),
                "off": cl_off or None,
                "on": cl_on or None,
                "off_settled": st_off or None,
                "on_settled": st_on or None,
                "ratio": ratio,
                "ratio_settled": ratios(st_off, st_on),
                "goal_met": all(r is not None and r <= args.goal for r in ratio),
                "passed": statuses[pair["off"].label] == 0 and statuses[pair["on"].label] == 0,
                "dirs": {
                    "off": str(pair["off"].out_dir.relative_to(out)),
                    "on": str(pair["on"].out_dir.relative_to(out)),
                },
            }
        )
    return {
        "format": 1,
        "rate_hz": args.rate,
        "duration_s": args.duration,
        "cycle_rate_hz": args.cycle_rate,
        "cycle_us": round(1e6 / args.cycle_rate),
        "variant": args.variant,
        "params": str(Path(args.params).absolute()),
        "in_vm": in_vm_seen,
        "goal": args.goal,
        "settle_s": args.settle,
        "from_rest_s": args.from_rest,
        "goal_met": all(bool(r["goal_met"]) for r in rows),
        "open_loop": open_loop,
        "cases": rows,
    }


def format_comparison(doc: dict[str, object]) -> str:
    """The comparison table: RMS following error per axis over the whole run, FF off and on,
    ratio, goal; the ratio from the settle time on beside it."""
    goal = float(doc["goal"])  # type: ignore[arg-type]
    settle = float(doc.get("settle_s") or 0.0)  # type: ignore[arg-type]
    fade = float(doc.get("from_rest_s") or 0.0)  # type: ignore[arg-type]
    where = "bus in the guest" if doc.get("in_vm") else "native bus"
    start = f"from rest (faded in over {fade:g} s)" if fade > 0 else "the plant at speed"
    lines = [
        f"closed loop: RMS following error (rad at the motor) over the whole run, {start}, "
        f"feedforward off and on; control cycle {doc['cycle_us']} us, {doc['variant']} drives, "
        f"{where}; goal on/off <= {goal:.3g}"
    ]
    header = (
        f"{'case':<34}{'axis':>5}{'FF off':>13}{'FF on':>13}{'on/off':>10}"
        f"{f'from {settle:g} s':>11}  result"
    )
    lines += [header, "-" * len(header)]
    cases_ = doc.get("cases")
    assert isinstance(cases_, list)
    for row in cases_:
        off_rms = _rms_of(row.get("off"))
        on_rms = _rms_of(row.get("on"))
        settled = row.get("ratio_settled") or [None] * 3
        for axis in range(3):
            r = row["ratio"][axis]
            verdict = "PASS" if r is not None and r <= goal else "MISS"
            lines.append(
                f"{row['name'] if axis == 0 else '':<34}{axis + 1:>5}{_num(off_rms[axis]):>13}"
                f"{_num(on_rms[axis]):>13}{_num(r, '.4f'):>10}{_num(settled[axis], '.4f'):>11}"
                f"  {verdict}"
            )
    ol = doc.get("open_loop")
    if isinstance(ol, dict):
        lines.append(f"open-loop check: {'PASS' if ol.get('passed') else 'FAIL'} ({ol['dir']})")
    return "\n".join(lines)


def _doc(report: dict[str, object], key: str) -> dict[str, object]:
    value = report.get(key)
    return value if isinstance(value, dict) else {}


def _rms_of(doc: object) -> list[float | None]:
    if isinstance(doc, dict):
        fe = doc.get("following_error_rad")
        if isinstance(fe, dict) and isinstance(fe.get("rms"), list):
            return [v if isinstance(v, int | float) else None for v in fe["rms"]]
    return [None, None, None]


def _num(x: float | None, fmt: str = ".3e") -> str:
    return "-" if x is None else format(x, fmt)
