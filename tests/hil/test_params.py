"""The parameter service (docs/params.md) with the real drives: three pm3r-drive processes on the
bus, each with its own --param-store file, pushed to with pm3r_hil.params.service as
`pm3r-hil params push` does.

Expected values: a set's ID is zlib.crc32 of its scalars, the machine's and the servo gains'
(the drives' CRC is their own C); the values a drive holds after a push are the machine file's
and the gains sent, read back by index.
"""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest
from conftest import PARAMS, Hil

from pm3r_hil.can.protocol import NODES, Command, DriveState, Fault, FaultCode, Heartbeat
from pm3r_hil.cli.main import main
from pm3r_hil.cli.params import EXIT_DIFFERS
from pm3r_hil.ident import identify
from pm3r_hil.params.service import (
    SEGMENTS,
    ParamClient,
    ParamsError,
    machine_set,
    set_id,
)
from pm3r_hil.params.table import MACHINE_COUNT

OTHER = PARAMS.with_name("asymmetric.json")


class Drives:
    """Three drives, started and IDLE, and a bus to them."""

    def __init__(self, hil: Hil, bus: can.BusABC, procs: dict[int, subprocess.Popen[bytes]]):
        self.hil = hil
        self.bus = bus
        self.procs = procs
        self.client = ParamClient(bus, hil.protocol, timeout_s=2.0)
        self._token = 0
        self.seen_faults: list[Fault] = []  # Fault frames that came while waiting

    def command(self, node: int, command: Command) -> Heartbeat:
        """A command and the heartbeat that answers it."""
        self._token = (self._token + 1) & 0xFF
        self.bus.send(self.hil.protocol.command_frame(node, command, self._token))
        want = self.hil.protocol.heartbeat[node].frame_id
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            msg = self.bus.recv(timeout=0.5)
            if msg is None:
                continue
            hb = self.hil.protocol.decode(msg)
            if isinstance(hb, Fault):
                self.seen_faults.append(hb)
            if isinstance(hb, Heartbeat) and msg.arbitration_id == want and hb.token == self._token:
                return hb
        raise AssertionError(f"drive {node}: no heartbeat answered {command.name}")

    def ids(self) -> dict[int, int]:
        """Each drive's Heartbeat param_id (a PING's answer)."""
        return {n: self.command(n, Command.PING).param_id for n in NODES}

    def faults(self, seconds: float) -> list[Fault]:
        """The Fault frames seen so far and those that come within seconds."""
        out, self.seen_faults = self.seen_faults, []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            msg = self.bus.recv(timeout=0.1)
            if msg is not None:
                f = self.hil.protocol.decode(msg)
                if isinstance(f, Fault):
                    out.append(f)
        return out


def _start(
    hil: Hil, store: Path, stores: dict[int, Path] | None = None
) -> dict[int, subprocess.Popen[bytes]]:
    procs = {}
    for n in NODES:
        where = (stores or {}).get(n, store / f"set-{n}.bin")
        argv = [str(hil.drive), "--channel", hil.channel, "--node", str(n), "--lockstep"]
        argv += ["--params", str(PARAMS), "--param-store", str(where)]
        # The drive has its own descriptor of the log; this process's is closed at once.
        with (store / f"drive-{n}.log").open("ab") as log:
            procs[n] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log)
    return procs


def _stop(procs: dict[int, subprocess.Popen[bytes]]) -> None:
    for p in procs.values():
        p.terminate()
    for p in procs.values():
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextmanager
def drives(hil: Hil, store: Path, stores: dict[int, Path] | None = None) -> Iterator[Drives]:
    """The drives, each storing its set in store/set-N.bin or stores[N]."""
    with can.Bus(interface="socketcan", channel=hil.channel, fd=True) as bus:
        procs = _start(hil, store, stores)
        try:
            d = Drives(hil, bus, procs)
            deadline = time.monotonic() + 10.0
            while True:  # up: each answers a PING (and has heard the others' answers)
                try:
                    for n in NODES:
                        d.command(n, Command.PING)
                    break
                except AssertionError:
                    if time.monotonic() > deadline:
                        raise
            yield d
        finally:
            _stop(procs)


def test_heartbeat_reports_the_sets_crc32(hil: Hil, tmp_path: Path) -> None:
    with drives(hil, tmp_path) as d:
        assert d.ids() == dict.fromkeys(NODES, set_id(machine_set(PARAMS)))


def test_push_changes_the_heartbeat_id(hil: Hil, tmp_path: Path) -> None:
    values = machine_set(OTHER)
    with drives(hil, tmp_path) as d:
        before = d.ids()
        ident = d.client.push(values)
        assert ident == set_id(values) != before[1]
        assert d.ids() == dict.fromkeys(NODES, ident)
        # Each holds the file's values, read back by index; and the three may run together.
        assert d.client.read_set(2) == values
        for n in NODES:
            assert d.command(n, Command.ENABLE).state == DriveState.ENABLED
        # Enabled, a push is refused with the reason, and changes nothing.
        with pytest.raises(ParamsError, match=r"drive 1 refused .*REFUSED_STATE.*not IDLE"):
            d.client.push(machine_set(PARAMS))
        assert d.ids() == dict.fromkeys(NODES, ident)


def test_a_push_of_other_gains_alone_changes_the_id_and_persists(hil: Hil, tmp_path: Path) -> None:
    """A set is the machine and the servo gains: the same machine with other gains is another
    set, with another ID, kept in the store; the drives restarted with the command line's
    default gains come up with the stored ones."""
    gains = (40.0, 100.0, 10.0, 1.0)  # kp 1/s, fv Hz, fi Hz, following_error_max rad
    values = machine_set(PARAMS, gains)
    machine_part = machine_set(PARAMS)[:MACHINE_COUNT]
    assert values[:MACHINE_COUNT] == machine_part
    want = {"servo.kp": 40.0, "servo.fv": 100.0, "servo.fi": 10.0, "servo.following_error_max": 1.0}
    with drives(hil, tmp_path) as d:
        before = d.ids()
        assert before == dict.fromkeys(NODES, set_id(machine_set(PARAMS)))
        ident = d.client.push(values)
        assert ident == set_id(values) != before[1]
        assert d.ids() == dict.fromkeys(NODES, ident)
        assert d.client.read_gains(3) == want
        assert d.client.read_set(1)[:MACHINE_COUNT] == machine_part
    with drives(hil, tmp_path) as d:
        assert d.ids() == dict.fromkeys(NODES, ident)
        assert d.client.read_gains(2) == want


def test_push_cut_off_changes_nothing(hil: Hil, tmp_path: Path) -> None:
    values = machine_set(OTHER)
    with drives(hil, tmp_path) as d:
        before = d.ids()
        # Drive 1 gets half the set, drive 2 all of it, neither a commit; then the host is gone.
        d.client.send_set(1, values, segments=SEGMENTS // 2)
        d.client.send_set(2, values)
        assert d.ids() == before
        assert d.client.read_set(1) == machine_set(PARAMS)
        # A commit of the half set is refused as incomplete.
        with pytest.raises(ParamsError, match=r"drive 1 refused .*INCOMPLETE"):
            d.client.commit(1, set_id(values))
        assert d.ids() == before
        # And a whole push afterwards goes through.
        assert d.client.push(values) == set_id(values)


def test_enable_refused_while_the_sets_differ(hil: Hil, tmp_path: Path) -> None:
    values = machine_set(OTHER)
    with drives(hil, tmp_path) as d:
        old = d.ids()[2]
        new = d.client.push(values, nodes=(1,))
        hb = d.command(2, Command.ENABLE)
        assert hb.state == DriveState.FAULT and hb.fault == FaultCode.PARAMS
        faults = [f for f in d.faults(0.5) if f.fault == FaultCode.PARAMS]
        assert len(faults) == 1
        f = faults[0]
        assert (f.node, f.detail, f.param_id, f.peer_param_id) == (2, 1, old, new)


def test_the_set_persists_and_a_corrupt_store_is_refused(hil: Hil, tmp_path: Path) -> None:
    values = machine_set(OTHER)
    with drives(hil, tmp_path) as d:
        ident = d.client.push(values)
    assert not list(tmp_path.glob("*.tmp"))
    with drives(hil, tmp_path) as d:
        assert d.ids() == dict.fromkeys(NODES, ident)
    # One byte of drive 3's store altered: it boots with --params' machine and says why.
    store = tmp_path / "set-3.bin"
    data = bytearray(store.read_bytes())
    data[100] ^= 0x01
    store.write_bytes(bytes(data))
    with drives(hil, tmp_path) as d:
        ids = d.ids()
        assert ids[1] == ids[2] == ident
        assert ids[3] == set_id(machine_set(PARAMS))
        with pytest.raises(ParamsError, match="drive 3 does not answer"):
            d.procs[3].kill()
            d.procs[3].wait()
            d.client.set_id_of(3)
    log = (tmp_path / "drive-3.log").read_text(encoding="utf-8")
    assert "--param-store" in log and "corrupt (CRC-32" in log


def test_cli_push_and_diff(hil: Hil, tmp_path: Path) -> None:
    with drives(hil, tmp_path):
        common = ["--channel", hil.channel, "--timeout", "2"]
        assert main(["params", "diff", "--params", str(PARAMS), *common]) == 0
        assert main(["params", "push", "--params", str(OTHER), *common]) == 0
        assert main(["params", "diff", "--params", str(PARAMS), *common]) == EXIT_DIFFERS
        out = tmp_path / "pulled.json"
        assert main(["params", "pull", "--params", str(out), "--node", "3", *common]) == 0
        assert machine_set(out) == machine_set(OTHER)


def test_ident_push(hil: Hil, tmp_path: Path, write_servo_log: Callable[..., None]) -> None:
    """`pm3r-ident fit ... --push`: the identified machine goes to the running drives. The log
    is a synthetic one of a known machine (host/params/ident_true.json, tests/conftest.py's
    write_servo_log): encoder angles and the model's torques."""
    truth = hil.ref.load_params(PARAMS.with_name("ident_true.json"))
    traj, _ = hil.ref.excitation(hil.params, period=5.0, evaluations=600)
    log_dir = tmp_path / "log"
    with traj:
        write_servo_log(hil.ref, truth, traj, log_dir)
    out, report = tmp_path / "identified.json", tmp_path / "report.json"
    argv = ["fit", "--params", str(PARAMS), "--log", str(log_dir), "--out", str(out)]
    argv += ["--report", str(report), "--push", "--channel", hil.channel, "--quiet"]
    with drives(hil, tmp_path) as d:
        assert identify.main(argv) == 0
        ident_id = set_id(machine_set(out))
        assert d.ids() == dict.fromkeys(NODES, ident_id)
        assert json.loads(report.read_text(encoding="utf-8"))["pushed_id"] == f"0x{ident_id:08x}"
        # Enabled drives refuse it: pm3r-ident says so and fails.
        for n in NODES:
            d.command(n, Command.ENABLE)
        assert identify.main(argv) == identify.EXIT_REFUSED


def test_a_drive_that_cannot_store_is_named_and_the_mismatch_reported(
    hil: Hil, tmp_path: Path
) -> None:
    """Drive 3's store is in a folder that does not exist: it refuses the set (STORE_FAILED) and
    keeps its own; the push names it and the IDs the three now hold; ENABLE is then refused."""
    values = machine_set(OTHER)
    with drives(hil, tmp_path, {3: tmp_path / "missing" / "set-3.bin"}) as d:
        old = d.ids()[3]
        with pytest.raises(ParamsError) as err:
            d.client.push(values)
        new = set_id(values)
        text = str(err.value)
        assert "drive 3 refused the set" in text and "STORE_FAILED" in text
        assert f"drive 1 0x{new:08x}, drive 2 0x{new:08x}, drive 3 0x{old:08x}" in text
        assert d.ids() == {1: new, 2: new, 3: old}
        assert d.command(3, Command.ENABLE).fault == FaultCode.PARAMS
