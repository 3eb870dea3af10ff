"""`pm3r-hil params push|pull|diff --params FILE`: the running drives' parameter set over any
python-can interface (pm3r_hil.params.service; docs/params.md).

    push   sends FILE's set to every drive (they must be IDLE) and checks that all three then
           report its ID; prints the ID
    pull   reads drive --node's set and writes it to FILE: the --template machine file (the
           package's default) with the fields the drives carry replaced by the drive's values
    diff   compares FILE's set with each drive's: prints each drive's ID and the fields that
           differ

Exit status: 0 done (diff: every drive holds FILE's set), 1 a file, bus or drive that does not
work (the message says which and why: a refused set, a drive that does not answer, drives with
different IDs), 2 a bad command line, 3 (diff) a drive holds another set.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import can

from pm3r_hil.can.protocol import NODES, Protocol, ProtocolError, package_data
from pm3r_hil.logs import add_verbosity_options
from pm3r_hil.params.service import (
    TIMEOUT_S,
    ParamClient,
    ParamsError,
    differences,
    machine_set,
    set_id,
    write_machine,
)
from pm3r_hil.run.exchange import BusSpec, open_bus

log = logging.getLogger(__name__)
EXIT_DIFFERS = 3


def _nodes(text: str) -> tuple[int, ...]:
    try:
        nodes = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected nodes like 1,2,3") from None
    if not nodes or any(n not in NODES for n in nodes) or len(set(nodes)) != len(nodes):
        raise argparse.ArgumentTypeError(f"{text!r}: nodes are distinct, each one of {NODES}")
    return nodes


def _timeout(text: str) -> float:
    try:
        t = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds") from None
    if not 0.01 <= t <= 60.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0.01 to 60 s")
    return t


def add_params_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = commands.add_parser(
        "params",
        help="push, pull or compare the drives' parameter set over the bus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("action", choices=("push", "pull", "diff"))
    p.add_argument("--params", type=Path, required=True, metavar="FILE", help="the machine file")
    p.add_argument("--channel", default="vcan0", help="the adapter's channel (vcan0)")
    p.add_argument(
        "--interface",
        default="socketcan",
        choices=sorted(can.VALID_INTERFACES),
        metavar="NAME",
        help="the CAN adapter as python-can names it: socketcan (default), pcan, kvaser, ...",
    )
    p.add_argument(
        "--bitrate", type=int, metavar="BPS", help="arbitration bit rate (not SocketCAN)"
    )
    p.add_argument("--data-bitrate", type=int, metavar="BPS", help="CAN FD data bit rate, likewise")
    p.add_argument("--nodes", type=_nodes, default=NODES, metavar="N,N", help="the drives (1,2,3)")
    p.add_argument("--node", type=int, choices=NODES, default=1, help="pull: the drive (1)")
    p.add_argument(
        "--template",
        type=Path,
        metavar="FILE",
        help="pull: the machine file whose other fields FILE gets (the package's default)",
    )
    p.add_argument(
        "--timeout",
        type=_timeout,
        default=TIMEOUT_S,
        metavar="S",
        help=f"seconds a drive has to answer each request ({TIMEOUT_S:g})",
    )
    add_verbosity_options(p)
    p.set_defaults(run=run_params)


def _bus_spec(args: argparse.Namespace) -> BusSpec:
    if args.interface == "socketcan" and (args.bitrate or args.data_bitrate):
        raise ParamsError(
            "--bitrate/--data-bitrate: a SocketCAN interface's bit rates are set on it (ip link)"
        )
    return BusSpec(args.interface, args.bitrate, args.data_bitrate)


def run_params(args: argparse.Namespace) -> int:
    try:
        protocol = Protocol()
        values = machine_set(args.params) if args.action != "pull" else ()
        with open_bus(args.channel, _bus_spec(args)) as bus:
            client = ParamClient(bus, protocol, args.timeout)
            if args.action == "push":
                ident = client.push(values, args.nodes)
                print(f"0x{ident:08x}")
                return 0
            if args.action == "pull":
                pulled = client.read_set(args.node)
                template = args.template or package_data("default.json")
                write_machine(template, pulled, args.params)
                print(f"0x{set_id(pulled):08x}")
                return 0
            return _diff(client, values, args)
    except (ParamsError, ProtocolError) as exc:
        log.error("%s", exc)
        return 1
    except (OSError, can.CanError) as exc:
        log.error("%s: %s", args.channel, exc)
        return 1


def _diff(client: ParamClient, values: tuple[float, ...], args: argparse.Namespace) -> int:
    want = set_id(values)
    status = 0
    for node in args.nodes:
        held = client.set_id_of(node)
        if held == want:
            print(f"drive {node}: 0x{held:08x}, {args.params}'s set")
            continue
        status = EXIT_DIFFERS
        print(f"drive {node}: 0x{held:08x}, {args.params} is 0x{want:08x}:")
        for name, ours, theirs in differences(values, client.read_set(node)):
            print(f"  {name}: file {ours!r}, drive {theirs!r}")
    return status
