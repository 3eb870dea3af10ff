"""LinuxCNC drives the simulated pm3r table (docs/linuxcnc.md): three pm3r-drive processes in
real time and closed loop on the drives' bus, pm3r-plant in real time on its own bus, candump
recording the drives' bus, and LinuxCNC headless with the pm3r_can component. Runs where the
buses are (inside the test bed's guest, as root); prints a summary and writes OUT/result.json.

    run.py --out DIR [--gcode FILE] [--mdi CMD]... [--closed-loop] [--ff on|off]
           [--run once|ff=on|off[,feed=F][,estop=S][,jam=S]]... [--estop-after S]
           [--jam NODE@T|NODE@usr1] [--machine FILE]
           [--period-us US] [--jitter-ms MS] [--cycle-us US]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

# gen_config is this script's neighbour: Python puts a script's folder first on sys.path
import gen_config

from pm3r_hil.can.candump import read_candump
from pm3r_hil.can.protocol import (
    DriveState,
    Fault,
    Heartbeat,
    HostFrame,
    Protocol,
    ProtocolError,
    Servo,
)
from pm3r_hil.run.realtime import CYCLE_US_VM, RealtimeTiming, realtime_timing

HERE = Path(__file__).resolve().parent
TOP = HERE.parent

DRIVE = TOP / "build/drive/pm3r-drive"
PLANT = TOP / "build/host/pm3r-plant"
DRIVES_BUS = "vcan0"
PLANT_BUS = "vcan1"
# The guest's timing: the drives' control cycle is the bridge's (CYCLE_US_VM) in open loop; in
# closed loop CYCLE_US_CLOSED where it divides the servo period: each cycle costs every drive
# and the plant system calls (timer, encoder, torque), 36-85 us each in the guest, and at 1 and
# 2 ms three drives and the plant fell behind their timers there (docs/linuxcnc.md, "Measured
# here"). The drives' velocity loop then crosses over at CLOSED_FV_HZ (pm3r-drive allows a
# quarter of the cycle rate; its default 100 Hz is for 10 kHz), the integral corner at a fifth
# of it as the default's, the position gain CLOSED_KP: the starved guest delivers most torques
# a cycle late (the plant holds the last), and at 50 Hz with Kp 50 the loop rang up to the
# following-error limit.
# LinuxCNC runs at PERIOD_US with JITTER_MS of lateness allowed in open loop, CLOSED_PERIOD_US
# with CLOSED_JITTER_MS in closed loop (lead, watchdog and group stop by pm3r_hil.run.realtime's
# rule): the drives buffer 32 setpoints, so the lead is at most 30 periods, and it must cover
# the guest's stalls (docs/linuxcnc.md, "The servo period in the guest": 50 Hz passed every run
# there; 100 Hz 4 of 5, a group stop when a second guest ran beside it; the closed loop does not
# hold in the guest at any period yet). Drives, plant and candump run under SCHED_RR 80 in the guest
# (chrt): below LinuxCNC's servo thread (98), above LinuxCNC's user-space programs, which
# otherwise take the guest's one CPU for 100 ms at a time; round robin, not FIFO, because a
# drive catching up after a stall of the guest runs its missed cycles back to back, and under
# FIFO its peers at the same priority got no CPU meanwhile and stopped the group on PEER.
CYCLE_US = CYCLE_US_VM
CYCLE_US_CLOSED = 4000
CLOSED_FV_HZ = 20.0
CLOSED_KP = 20.0
FERROR_MAX_RAD = 8.0
PERIOD_US = 20000
JITTER_MS = 400.0
CLOSED_PERIOD_US = 20000
CLOSED_JITTER_MS = 400.0
HEARTBEAT_MS = 200
RT_PRIO = ("chrt", "-r", "80")


def parse_run(text: str) -> dict[str, object]:
    """--run once|ff=on|off[,feed=F][,estop=S][,jam=S]: one program run of the plan
    (headless.py)."""
    run: dict[str, object] = {"ff": None, "estop_after_s": None, "jam_after_s": None, "feed": None}
    for part in [] if text == "once" else text.split(","):
        key, _, val = part.partition("=")
        if key == "ff" and val in ("on", "off"):
            run["ff"] = val == "on"
        elif key in ("estop", "jam") and val.replace(".", "", 1).isdigit():
            run[f"{key}_after_s"] = float(val)
        elif key == "feed" and val.replace(".", "", 1).isdigit() and 0.0 < float(val) <= 1.0:
            run["feed"] = float(val)
        else:
            raise SystemExit(
                f"run.py: --run {text!r}: expected ff=on|off, feed=F (0 < F <= 1), estop=S, jam=S"
            )
    return run


@contextlib.contextmanager
def plant_bus() -> Iterator[socket.socket]:
    """A raw CAN FD socket on the plant's bus (opened before the plant starts)."""
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
        sock.bind((PLANT_BUS,))
        yield sock
    finally:
        sock.close()


def first_frame(sock: socket.socket, timeout_s: float) -> bool:
    """Waits for any frame on sock (the plant's first encoder broadcast): whether one came."""
    sock.settimeout(timeout_s)
    try:
        sock.recv(72)
    except TimeoutError:
        return False
    return True


def start(cmd: list[str], log: Path, stderr: int = subprocess.STDOUT) -> subprocess.Popen[bytes]:
    """cmd started with its output to the file log (the child holds its own descriptor)."""
    with log.open("wb") as out:
        return subprocess.Popen(cmd, stdout=out, stderr=stderr, stdin=subprocess.DEVNULL)


def rtlib_dir() -> None:
    """rtapi_app loads modules from /usr/lib/linuxcnc/modules only (no paths): inside the guest
    (root, a mount namespace of its own) that folder becomes a tmpfs copy with pm3r_can.so
    added, so the product's build is loaded without installing it into the system."""
    lib = Path("/usr/lib/linuxcnc/modules")
    if (lib / "pm3r_can.so").exists():
        return
    tmp = Path("/dev/shm/pm3r-rtlib")
    subprocess.run(["cp", "-a", f"{lib}/.", str(tmp)], check=True)
    subprocess.run(["cp", str(TOP / "build/linuxcnc/modules/pm3r_can.so"), str(tmp)], check=True)
    subprocess.run(["mount", "--bind", str(tmp), str(lib)], check=True)


def judge(dirs: list[str]) -> int:
    """The runs' verdicts from their result.json and linuxcnc.json, by what each run was asked
    (plan.json): every program run before the last must have ended with the program done; a
    run with an E-stop must have stopped all three drives within three servo periods of the
    press, with at most one setpoint after it (the one of the period the press fell in); a jam
    run must have ended with an amp-fault and the program stopped; closed-loop runs print the
    following error of each run (feedforward off and on)."""
    bad = 0
    for d in dirs:
        res = json.loads((Path(d) / "result.json").read_text())
        cnc = json.loads((Path(d) / "linuxcnc.json").read_text())
        plan = json.loads((Path(d) / "plan.json").read_text())
        whats = [e["what"] for e in cnc["events"]]
        runs = plan.get("runs") or [{"estop_after_s": plan.get("estop_after_s")}]
        ends = [e.get("run", 0) for e in cnc["events"] if e["what"] == "program end"]
        jam = plan.get("jam")
        stops = jam is not None or runs[-1].get("estop_after_s") is not None
        need = len(runs) - 1 if stops else len(runs)
        ok = all(n in ends for n in range(need))
        print(
            f"{d}: program runs ended {len(ends)} of {len(runs)}"
            f" (want {need}{' and a stop' if stops else ''}): {'PASS' if ok else 'FAIL'}"
        )
        bad += not ok
        if "estop" in res:
            e = res["estop"]
            ok = (
                e["servo_periods"] is not None
                and e["servo_periods"] <= 3.0
                and e["setpoints_after_press"] <= 1
            )
            print(
                f"{d}: E-stop: drives stopped {e['drives_stopped_ms']} ms "
                f"({e['servo_periods']} servo periods) after the press, "
                f"{e['setpoints_after_press']} setpoints after it: {'PASS' if ok else 'FAIL'}"
            )
            bad += not ok
        elif stops:
            amp = "amp fault" in whats or any(
                "amplifier fault" in e["text"] for e in cnc.get("errors", [])
            )
            after = res.get("setpoints_after_fault")
            # a signalled jam (NODE@usr1) must come before the first fault: the fault is its
            jam_t, fault_t = res.get("jam_signalled_at"), res.get("first_fault_at")
            caused = "@usr1" not in str(jam) or (
                jam_t is not None and fault_t is not None and fault_t > jam_t
            )
            ok = res["outcome"] == "stopped" and amp and after is not None and after <= 1 and caused
            since = f" {fault_t - jam_t:.3f} s after the jam" if jam_t and fault_t else ""
            print(
                f"{d}: jam {jam}: outcome {res['outcome']}, amp fault {amp}, first fault "
                f"{res.get('first_fault')}{since}, {after} setpoints after it: "
                f"{'PASS' if ok else 'FAIL'}"
            )
            bad += not ok
        if plan.get("closed_loop"):
            print(ff_table(d, res))
    return 1 if bad else 0


def ff_table(d: str, res: dict[str, object]) -> str:
    """The closed-loop following error (Servo_N, rad at the motor) of each program run."""
    lines = [
        f"{d}: closed-loop following error per program run (rad at the motor)",
        f"{'run':<5}{'ff':<5}{'feed':<6}"
        + "".join(f"{'rms ' + str(n):>12}{'max ' + str(n):>12}" for n in (1, 2, 3)),
    ]
    runs = res.get("runs")
    for r in runs if isinstance(runs, list) else []:
        rms, peak = r["following_error_rms_rad"], r["following_error_max_rad"]
        ff = {True: "on", False: "off", None: "-"}[r["ff"]]
        cells = "".join(
            f"{_num(rms.get(str(n), rms.get(n))):>12}{_num(peak.get(str(n), peak.get(n))):>12}"
            for n in (1, 2, 3)
        )
        feed = "-" if r.get("feed") is None else f"{r['feed']:g}"
        lines.append(f"{r['run']:<5}{ff:<5}{feed:<6}{cells}")
    return "\n".join(lines)


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.3e}"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The options, with the servo period and jitter defaulted by the loop (open or closed)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--gcode", type=Path, default=HERE / "programs/pm3r_demo.ngc")
    ap.add_argument("--mdi", action="append", default=None)
    ap.add_argument("--machine", type=Path, default=TOP / "host/params/default.json")
    ap.add_argument(
        "--closed-loop",
        action="store_true",
        help="the drives close their loops on pm3r-plant (vcan1)",
    )
    ap.add_argument("--ff", choices=("on", "off"), default="on")
    ap.add_argument(
        "--run",
        action="append",
        default=None,
        metavar="once|ff=on|off[,feed=F][,estop=S][,jam=S]",
        help="a run of the program (repeatable, one after the other; default once): the ff pin "
        "and the feed override F set first, an E-stop S s into it, the plant's --jam fault S s "
        "into it (--jam NODE@usr1)",
    )
    ap.add_argument("--estop-after", type=float, default=None)
    ap.add_argument(
        "--jam",
        default=None,
        help="NODE@T: pm3r-plant --fault jam:NODE@T (T usr1: when a --run's jam=S asks)",
    )
    ap.add_argument("--profile", choices=("full", "compact"), default="full")
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--period-us", type=int, default=None, help="LinuxCNC's servo period")
    ap.add_argument(
        "--jitter-ms",
        type=float,
        default=None,
        help="how late the servo thread and the drives may be",
    )
    ap.add_argument("--cycle-us", type=int, default=None, help="the drives' control cycle")
    a = ap.parse_args(argv)
    if a.period_us is None:
        a.period_us = CLOSED_PERIOD_US if a.closed_loop else PERIOD_US
    if a.jitter_ms is None:
        a.jitter_ms = CLOSED_JITTER_MS if a.closed_loop else JITTER_MS
    return a


def plant_command(a: argparse.Namespace, out: Path, cycle_us: int) -> list[str]:
    cmd = [
        *RT_PRIO,
        str(PLANT),
        "--params",
        str(a.machine),
        "--channel",
        PLANT_BUS,
        "--realtime",
        "--cycle-us",
        str(cycle_us),
        "--substeps",
        "1",
        # held while any drive's torque is off (before ENABLE, after DISABLE), as a parallel
        # machine's brakes: it does not fall during the lead, and its time (a jam's T) runs
        # only while the drives hold it
        "--brake",
        "--log",
        str(out / "plant.csv"),
    ]
    if a.jam:
        cmd += ["--fault", f"jam:{a.jam}"]
    return cmd


def drive_command(
    a: argparse.Namespace, node: int, cycle_us: int, timing: RealtimeTiming
) -> list[str]:
    return [
        *RT_PRIO,
        str(DRIVE),
        "--channel",
        DRIVES_BUS,
        "--node",
        str(node),
        "--realtime",
        "--params",
        str(a.machine),
        # the bridge's options for drives in the guest: no compute timing there
        # (each clock read is a system call)
        *replace(timing, guest=True).drive_args(),
        # SET_MODE sets it; the boot default (5 ms) is under two cycles of 4 ms
        "--watchdog-ms",
        str(timing.watchdog_ms),
        # a peer is missing in IDLE after 10 heartbeats: 2 s, for stalls of the
        # guest up to about 1 s measured on a loaded host (docs/linuxcnc.md)
        "--heartbeat-ms",
        str(HEARTBEAT_MS),
    ] + (
        [
            "--closed-loop",
            "--plant-channel",
            PLANT_BUS,
            "--ff",
            a.ff,
            # the plant is a process in the guest like LinuxCNC: its count may be
            # as late as the servo thread (pm3r_hil.run.realtime)
            "--encoder-hold-cycles",
            str(timing.encoder_hold_cycles),
            *(
                [
                    *("--fv", f"{CLOSED_FV_HZ:g}", "--fi", f"{CLOSED_FV_HZ / 5:g}"),
                    *("--kp", f"{CLOSED_KP:g}"),
                ]
                if cycle_us == CYCLE_US_CLOSED
                else []
            ),
            # with the feedforward off, the slower loop and the torques the
            # starved guest holds over cycles, the demo program reached the
            # default 1 rad; a jammed motor passes FERROR_MAX_RAD within a fraction
            # of a second (the commanded motor speeds are tens of rad/s)
            "--following-error-max",
            f"{FERROR_MAX_RAD:g}",
        ]
        if a.closed_loop
        else []
    )


def run_linuxcnc(
    a: argparse.Namespace,
    out: Path,
    ini: Path,
    procs: list[subprocess.Popen[bytes]],
    plant_cmd: list[str],
) -> tuple[int, float, float | None]:
    """LinuxCNC on ini until it exits (or a.timeout + 120 s), starting the plant when
    headless.py is ready (closed loop) and signalling its jam when headless.py asks; the plant
    joins procs. Returns LinuxCNC's exit status, how long it ran (s) and when the jam was
    signalled."""
    ready, go, jam = out / "ready", out / "go", out / "jam"
    plant: subprocess.Popen[bytes] | None = None
    jammed_at: float | None = None
    env = dict(
        os.environ,
        PM3R_CNC_PLAN=str(out / "plan.json"),
        RTAPI_UID="65534",
        RTAPI_FIFO_PATH="/dev/shm/rtapi.fifo",
        LINUXCNC_FORCE_REALTIME="1",
        HOME=os.environ.get("HOME", "/root"),
    )
    rtlib_dir()
    t0 = time.time()
    with (out / "linuxcnc.log").open("wb") as lg:
        cnc = subprocess.Popen(
            ["linuxcnc", str(ini)],
            stdout=lg,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=ini.parent,
        )
        end = time.time() + a.timeout + 120
        while cnc.poll() is None and time.time() < end:
            if a.closed_loop and ready.exists() and not go.exists():
                # the plant starts at rest at home just before machine on
                with plant_bus() as sock:
                    plant = start(plant_cmd, out / "plant.log")
                    procs.append(plant)
                    # machine on only once the drives can have a count: a drive ENABLEd
                    # before the plant's first encoder frame faults ENCODER (the plant took
                    # longer than 0.3 s to start in a loaded guest)
                    first_frame(sock, 30.0)
                time.sleep(1.0)
                go.touch()
            if plant is not None and jammed_at is None and jam.exists():
                # headless.py asks for the jam (a --run's jam=S): the plant's @usr1 fault
                plant.send_signal(signal.SIGUSR1)
                jammed_at = time.time()
            time.sleep(0.05)
        if cnc.poll() is None:
            cnc.terminate()
        try:
            rc = cnc.wait(30)
        except subprocess.TimeoutExpired:
            cnc.kill()
            rc = cnc.wait(10)
    return rc, time.time() - t0, jammed_at


def stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM to every process, the last started first; killed if not gone within 5 s."""
    for p in reversed(procs):
        p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--judge"]:
        return judge(args[1:])
    a = parse_args(argv)
    cycle_us = a.cycle_us or (
        CYCLE_US_CLOSED if a.closed_loop and a.period_us % CYCLE_US_CLOSED == 0 else CYCLE_US
    )
    runs = [parse_run(r) for r in a.run] if a.run else None
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "config"
    vals = gen_config.values(a.machine, a.period_us, a.jitter_ms, cycle_us)
    timing = realtime_timing(1e6 / a.period_us, cycle_us, a.jitter_ms)
    ini = gen_config.write(
        cfg, vals, {"IFACE": DRIVES_BUS, "PROFILE": a.profile, "DISPLAY": str(HERE / "headless.py")}
    )
    mdi = a.mdi if a.mdi is not None else ["G0 A2 B-2 C5", "G0 A0 B0 C0"]
    plan = {
        "program": str(a.gcode.resolve()),
        "mdi": mdi,
        "estop_after_s": a.estop_after,
        "runs": runs,
        "closed_loop": a.closed_loop,
        "jam": a.jam,
        "timeout_s": a.timeout,
        "log": str(out / "linuxcnc.json"),
    }
    ready, go, jam = out / "ready", out / "go", out / "jam"
    for f in (ready, go, jam):
        f.unlink(missing_ok=True)
    if a.closed_loop:
        plan.update(ready_file=str(ready), go_file=str(go), jam_file=str(jam))
    (out / "plan.json").write_text(json.dumps(plan, indent=1))
    procs: list[subprocess.Popen[bytes]] = []
    procs.append(
        start(
            [*RT_PRIO, "candump", "-L", f"{DRIVES_BUS},0:0"],
            out / "bus.log",
            stderr=subprocess.DEVNULL,
        )
    )
    for node in (1, 2, 3):
        procs.append(start(drive_command(a, node, cycle_us, timing), out / f"drive-{node}.log"))
    time.sleep(1.0)
    rc, elapsed, jammed_at = run_linuxcnc(a, out, ini, procs, plant_command(a, out, cycle_us))
    time.sleep(0.2)
    stop_all(procs)
    res = (
        json.loads((out / "linuxcnc.json").read_text()) if (out / "linuxcnc.json").exists() else {}
    )
    summary: dict[str, object] = {
        "linuxcnc_rc": rc,
        "elapsed_s": round(elapsed, 1),
        "outcome": res.get("outcome"),
        "jam_signalled_at": jammed_at,
        "errors": res.get("errors"),
        "joints": res.get("joints"),
        "timing": vals,
    }
    summary.update(bus_figures(out / "bus.log", res, int(vals["PERIOD_US"])))
    (out / "result.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "timing"}, indent=1))
    stops = (
        a.estop_after is not None
        or a.jam
        or any(r.get("estop_after_s") is not None for r in runs or [])
    )
    want = "stopped" if stops else "program done"
    return 0 if res.get("outcome") == want else 1


@dataclass
class Window:
    """One program run as headless.py logged it: from its start t0 to its end or stop t1
    (CLOCK_REALTIME, s; None: no end logged)."""

    run: object
    ff: object
    feed: object
    t0: float
    t1: float | None = None

    def holds(self, t: float) -> bool:
        return self.t0 <= t and (self.t1 is None or t <= self.t1)


def program_windows(events: list[dict[str, Any]]) -> list[Window]:
    """Each program run's window, from headless.py's events."""
    windows: list[Window] = []
    for e in events:
        if e.get("what") == "program start":
            windows.append(Window(e.get("run", 0), e.get("ff"), e.get("feed"), e["t"]))
        elif (
            e.get("what") in ("program end", "machine off", "timeout")
            and windows
            and windows[-1].t1 is None
        ):
            windows[-1].t1 = e["t"]
    return windows


def bus_figures(log: Path, res: dict[str, object], period_us: int) -> dict[str, object]:
    """From the drives' bus: setpoints sent, the largest following error per drive (closed
    loop, Servo_N), and after an E-stop the time from the press to the last drive's IDLE
    heartbeat (ms and servo periods) with the setpoints sent after it."""
    proto = Protocol()
    logged = res.get("events")
    events = [e for e in logged if isinstance(e, dict)] if isinstance(logged, list) else []
    press = next((e["t"] for e in events if e.get("what") == "estop press"), None)
    ferr = {1: 0.0, 2: 0.0, 3: 0.0}
    windows = program_windows(events)
    sq: list[dict[int, list[float]]] = [{1: [], 2: [], 3: []} for _ in windows]
    setpoints = after = after_fault = 0
    fault_at: float | None = None
    first_fault = None
    idle_at: dict[int, float] = {}
    prev_t: float | None = None
    stall = 0.0
    for msg in read_candump(log):
        try:
            f = proto.decode(msg)
        except ProtocolError:  # a malformed frame: the check (cnc_check) reports those
            f = None
        if isinstance(f, HostFrame) and f.name == "Setpoint":
            if prev_t is not None:
                stall = max(stall, msg.timestamp - prev_t)
            prev_t = msg.timestamp
            setpoints += 1
            after += int(press is not None and msg.timestamp > press)
            after_fault += int(fault_at is not None)
        elif isinstance(f, Fault) and fault_at is None:
            fault_at = msg.timestamp
            first_fault = f"drive {f.node} {f.fault.name}"
        elif isinstance(f, Servo):
            ferr[f.node] = max(ferr[f.node], abs(f.following_error))
            for w, acc in zip(windows, sq, strict=True):
                if w.holds(msg.timestamp):
                    acc[f.node].append(f.following_error)
        elif (
            isinstance(f, Heartbeat)
            and press is not None
            and msg.timestamp > press
            and f.state != DriveState.ENABLED
            and f.node not in idle_at
        ):
            idle_at[f.node] = msg.timestamp
    out: dict[str, object] = {
        "setpoints": setpoints,
        "following_error_max_rad": ferr,
        "first_fault": first_fault,
        "first_fault_at": fault_at,
        # the largest gap between two setpoints on the bus (s): the servo period plus how
        # late the servo thread was in the guest (the allowance J must cover)
        "setpoint_gap_max_s": round(stall, 4),
        "setpoints_after_fault": after_fault if fault_at is not None else None,
    }
    out["runs"] = [
        {
            "run": w.run,
            "ff": w.ff,
            "feed": w.feed,
            "servo_frames": {n: len(v) for n, v in acc.items()},
            "following_error_rms_rad": {
                n: math.sqrt(sum(x * x for x in v) / len(v)) if v else None for n, v in acc.items()
            },
            "following_error_max_rad": {
                n: max(abs(x) for x in v) if v else None for n, v in acc.items()
            },
        }
        for w, acc in zip(windows, sq, strict=True)
    ]
    if press is not None:
        stop = max(idle_at.values()) - press if len(idle_at) == 3 else None
        out["estop"] = {
            "drives_stopped_ms": None if stop is None else round(stop * 1e3, 2),
            "servo_periods": None if stop is None else round(stop * 1e6 / period_us, 2),
            "setpoints_after_press": after,
        }
    return out


if __name__ == "__main__":
    sys.exit(main())
