"""LinuxCNC drives the simulated pm3r table (docs/linuxcnc.md): three pm3r-drive processes in
real time and closed loop on the drives' bus, pm3r-plant in real time on its own bus, candump
recording the drives' bus, and LinuxCNC headless with the pm3r_can component. Runs where the
buses are (inside the test bed's guest, as root); prints a summary and writes OUT/result.json.

    run.py --out DIR [--gcode FILE] [--mdi CMD]... [--ff on|off] [--estop-after S]
           [--jam NODE@T] [--machine FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TOP = HERE.parent
sys.path.insert(0, str(HERE))

import gen_config  # noqa: E402

from pm3r_hil.run.realtime import CYCLE_US_VM  # noqa: E402

DRIVE = TOP / "build/drive/pm3r-drive"
PLANT = TOP / "build/host/pm3r-plant"
DRIVES_BUS = "vcan0"
PLANT_BUS = "vcan1"
# The guest's timing: the drives' control cycle is the bridge's (CYCLE_US_VM); LinuxCNC runs at
# 50 Hz with 200 ms of lateness allowed (lead 220 ms, watchdog 240 ms, group stop after 11
# periods, by pm3r_hil.run.realtime's rule). At 1 kHz with the bridge's JITTER_MS_VM (20 ms; lead
# 24 ms, group stop after 21 periods) the drives stopped each other on PEER within 60 ms of the
# stream in the UML guest on this shared machine: its processes stall longer than that
# (docs/linuxcnc.md, "Measured here"). Drives, plant and candump run under SCHED_FIFO 80 in the
# guest (chrt): below LinuxCNC's servo thread (98), above LinuxCNC's user-space programs, which
# otherwise take the guest's one CPU for 100 ms at a time.
CYCLE_US = CYCLE_US_VM
PERIOD_US = 20000
JITTER_MS = 200.0
RT_PRIO = ("chrt", "-f", "80")


def start(cmd: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        cmd, stdout=open(log, "wb"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
    )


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
    """The E-stop and fault runs' verdicts from their result.json: an E-stop run must have
    stopped all three drives within three servo periods of the press, with at most one setpoint
    after it (the one of the period the press fell in); a jam run must have ended with an
    amp-fault and the program stopped."""
    bad = 0
    for d in dirs:
        res = json.loads((Path(d) / "result.json").read_text())
        cnc = json.loads((Path(d) / "linuxcnc.json").read_text())
        whats = [e["what"] for e in cnc["events"]]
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
        else:
            amp = "amp fault" in whats or any(
                "amplifier fault" in e["text"] for e in cnc.get("errors", [])
            )
            ok = res["outcome"] == "stopped" and amp
            print(
                f"{d}: fault: outcome {res['outcome']}, events {whats}: {'PASS' if ok else 'FAIL'}"
            )
        bad += not ok
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--judge"]:
        return judge(args[1:])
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
    ap.add_argument("--estop-after", type=float, default=None)
    ap.add_argument("--jam", default=None, help="NODE@T: pm3r-plant --fault jam:NODE@T")
    ap.add_argument("--profile", choices=("full", "compact"), default="full")
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--period-us", type=int, default=PERIOD_US, help="LinuxCNC's servo period")
    ap.add_argument(
        "--jitter-ms",
        type=float,
        default=JITTER_MS,
        help="how late the servo thread and the drives may be",
    )
    a = ap.parse_args(argv)
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    cfg = out / "config"
    vals = gen_config.values(a.machine, a.period_us, a.jitter_ms, CYCLE_US)
    ini = gen_config.write(
        cfg, vals, {"IFACE": DRIVES_BUS, "PROFILE": a.profile, "DISPLAY": str(HERE / "headless.py")}
    )
    mdi = a.mdi if a.mdi is not None else ["G0 A2 B-2 C5", "G0 A0 B0 C0"]
    plan = {
        "program": str(a.gcode.resolve()),
        "mdi": mdi,
        "estop_after_s": a.estop_after,
        "timeout_s": a.timeout,
        "log": str(out / "linuxcnc.json"),
    }
    ready, go = out / "ready", out / "go"
    for f in (ready, go):
        f.unlink(missing_ok=True)
    if a.closed_loop:
        plan.update(ready_file=str(ready), go_file=str(go))
    (out / "plan.json").write_text(json.dumps(plan, indent=1))
    procs: list[subprocess.Popen[bytes]] = []
    plant_cmd = [
        *RT_PRIO,
        str(PLANT),
        "--params",
        str(a.machine),
        "--channel",
        PLANT_BUS,
        "--realtime",
        "--cycle-us",
        str(CYCLE_US),
        "--substeps",
        "1",
        "--log",
        str(out / "plant.csv"),
    ]
    if a.jam:
        plant_cmd += ["--fault", f"jam:{a.jam}"]
    bus = open(out / "bus.log", "wb")  # noqa: SIM115 (held by candump until the end)
    procs.append(
        subprocess.Popen(
            [*RT_PRIO, "candump", "-L", f"{DRIVES_BUS},0:0"],
            stdout=bus,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
        )
    )
    for node in (1, 2, 3):
        procs.append(
            start(
                [
                    *RT_PRIO,
                    str(DRIVE),
                    "--channel",
                    DRIVES_BUS,
                    "--node",
                    str(node),
                    "--realtime",
                    "--params",
                    str(a.machine),
                    "--cycle-rate",
                    f"{1e6 / CYCLE_US:g}",
                    "--peer-timeout-periods",
                    vals["PEER_PERIODS"],
                ]
                + (
                    ["--closed-loop", "--plant-channel", PLANT_BUS, "--ff", a.ff]
                    if a.closed_loop
                    else []
                ),
                out / f"drive-{node}.log",
            )
        )
    time.sleep(1.0)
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
    with open(out / "linuxcnc.log", "wb") as lg:
        cnc = subprocess.Popen(
            ["linuxcnc", str(ini)],
            stdout=lg,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=cfg,
        )
        end = time.time() + a.timeout + 120
        while cnc.poll() is None and time.time() < end:
            if a.closed_loop and ready.exists() and not go.exists():
                # the plant starts at rest at home just before machine on
                procs.append(start(plant_cmd, out / "plant.log"))
                time.sleep(0.3)
                go.touch()
            time.sleep(0.05)
        if cnc.poll() is None:
            cnc.terminate()
        try:
            rc = cnc.wait(30)
        except subprocess.TimeoutExpired:
            cnc.kill()
            rc = cnc.wait(10)
    elapsed = time.time() - t0
    time.sleep(0.2)
    for p in reversed(procs):
        p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
    bus.close()
    res = (
        json.loads((out / "linuxcnc.json").read_text()) if (out / "linuxcnc.json").exists() else {}
    )
    summary: dict[str, object] = {
        "linuxcnc_rc": rc,
        "elapsed_s": round(elapsed, 1),
        "outcome": res.get("outcome"),
        "errors": res.get("errors"),
        "joints": res.get("joints"),
        "timing": vals,
    }
    summary.update(bus_figures(out / "bus.log", res, int(vals["PERIOD_US"])))
    (out / "result.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps({k: v for k, v in summary.items() if k != "timing"}, indent=1))
    want = "stopped" if (a.estop_after is not None or a.jam) else "program done"
    return 0 if res.get("outcome") == want else 1


def bus_figures(log: Path, res: dict[str, object], period_us: int) -> dict[str, object]:
    """From the drives' bus: setpoints sent, the largest following error per drive (closed
    loop, Servo_N), and after an E-stop the time from the press to the last drive's IDLE
    heartbeat (ms and servo periods) with the setpoints sent after it."""
    from pm3r_hil.can.candump import read_candump
    from pm3r_hil.can.protocol import (
        DriveState,
        Heartbeat,
        HostFrame,
        Protocol,
        ProtocolError,
        Servo,
    )

    proto = Protocol()
    events = res.get("events") if isinstance(res.get("events"), list) else []
    press = next(
        (
            e["t"]
            for e in events  # type: ignore[union-attr]
            if isinstance(e, dict) and e.get("what") == "estop press"
        ),
        None,
    )
    ferr = {1: 0.0, 2: 0.0, 3: 0.0}
    setpoints = after = 0
    idle_at: dict[int, float] = {}
    for msg in read_candump(log):
        try:
            f = proto.decode(msg)
        except ProtocolError:  # a malformed frame: the check (cnc_check) reports those
            f = None
        if isinstance(f, HostFrame) and f.name == "Setpoint":
            setpoints += 1
            after += int(press is not None and msg.timestamp > press)
        elif isinstance(f, Servo):
            ferr[f.node] = max(ferr[f.node], abs(f.following_error))
        elif (
            isinstance(f, Heartbeat)
            and press is not None
            and msg.timestamp > press
            and f.state != DriveState.ENABLED
            and f.node not in idle_at
        ):
            idle_at[f.node] = msg.timestamp
    out: dict[str, object] = {"setpoints": setpoints, "following_error_max_rad": ferr}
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
