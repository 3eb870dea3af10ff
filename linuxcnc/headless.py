#!/usr/bin/python3
"""LinuxCNC's DISPLAY for runs without a person (docs/linuxcnc.md): E-stop reset, machine on,
home all joints, the MDI commands, then the program in AUTO, through the `linuxcnc` module
(run by /usr/bin/python3, which has it). LinuxCNC writes no log without a terminal, so this
writes its own: every step with its time (CLOCK_REALTIME, as candump's stamps), the outcome, and
the error messages LinuxCNC reported. LinuxCNC shuts down when this exits.

The plan is a JSON file named by $PM3R_CNC_PLAN: {"program": path or null, "mdi": [...],
"runs": [{"ff": true, false or null (the component's ff pin set before the run, null: left),
"estop_after_s": s or null (an E-stop that long into the run, by the HAL signal
estop-button), "jam_after_s": s or null (that long into the run, the file "jam_file" made: the
plant's jam then), "feed": the feed override 0..1 or null (1)}, ...] (the program run once
per entry, one after the other while each ends with the machine ON; default one run with the
plan's "estop_after_s"), "timeout_s": s, "log": path}.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import hal
import linuxcnc

plan: dict[str, Any] = json.loads(Path(os.environ["PM3R_CNC_PLAN"]).read_text())
log: dict[str, Any] = {"events": [], "errors": [], "outcome": "started"}


def event(what: str, **more: object) -> None:
    log["events"].append({"t": time.time(), "what": what, **more})


def save() -> None:
    with Path(plan["log"]).open("w") as f:
        json.dump(log, f, indent=1)


s = linuxcnc.stat()
c = linuxcnc.command()
e = linuxcnc.error_channel()


def poll_errors() -> None:
    while True:
        err = e.poll()
        if not err:
            return
        log["errors"].append({"t": time.time(), "kind": err[0], "text": err[1]})


def wait(cond: Callable[[], bool], timeout: float, what: str) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        s.poll()
        poll_errors()
        if cond():
            return True
        time.sleep(0.01)
    event("timeout", step=what, task_state=s.task_state, task_mode=s.task_mode)
    return False


def joints(ferror: str) -> list[dict[str, object]]:
    """The first three joints' fault, enabled and homed flags and their following error (the
    joint's key ferror: ferror_current or ferror_highmark)."""
    return [
        {"fault": j["fault"], "enabled": j["enabled"], "ferror": j[ferror], "homed": j["homed"]}
        for j in s.joint[:3]
    ]


def fail(outcome: str) -> NoReturn:
    log["outcome"] = outcome
    s.poll()
    log["joints"] = joints("ferror_current")
    save()
    sys.exit(0)


class PinWatch:
    """Logs the component's per-drive state, fault and why pins when they change (what the
    component made of the drives' frames, beside the bus log's view)."""

    def __init__(self) -> None:
        self.on = True
        self.last: list[bool | float] | None = None

    def __call__(self) -> None:
        if not self.on:
            return
        try:
            pins = [
                hal.get_value(f"pm3r-can.{p}{i}")
                for p in ("state", "fault", "why")
                for i in range(3)
            ]
            pins.append(hal.get_value("pm3r-can.setpoints"))
        except Exception as exc:  # an older hal module without get_value: no watch
            event("no pin watch", error=repr(exc))
            self.on = False
            return
        if self.last is None or pins[:9] != self.last[:9]:
            event("pins", state=pins[0:3], fault=pins[3:6], why=pins[6:9], setpoints=pins[9])
        self.last = pins


class EstopButton:
    """This script's HAL component: the python hal module sets pins (the component's ff) only
    from a process that has one, and its pin "ok" is the test's E-stop button (connected to the
    signal estop-button by the first run that presses it)."""

    def __init__(self) -> None:
        self.comp = hal.component("pm3r-headless")
        self.comp.newpin("ok", hal.HAL_BIT, hal.HAL_OUT)
        self.comp["ok"] = True
        self.comp.ready()
        self.wired = False

    def wire(self) -> None:
        if not self.wired:
            hal.connect("pm3r-headless.ok", "estop-button")
            self.wired = True

    def press(self) -> None:
        self.comp["ok"] = False


button = EstopButton()
watch = PinWatch()


def run_program(n: int, run: dict[str, Any]) -> str:
    """Program run n of the plan: the feedforward pin and the feed override set first when the
    run names them (the component sends SET_FF on the change), an E-stop or the jam request
    that long into it when it names one. Returns the outcome: "program done", or "stopped"
    (the machine left ON: E-stop, amp fault)."""
    if run.get("ff") is not None:
        hal.set_p("pm3r-can.ff", "1" if run["ff"] else "0")
        event("ff", on=bool(run["ff"]))
        time.sleep(0.2)
    estop_after = run.get("estop_after_s")
    jam_after = run.get("jam_after_s")
    # the feed override (1 unless the run names one): G1 moves at that fraction of their feed
    c.feedrate(run.get("feed") or 1.0)
    if estop_after is not None:
        button.wire()
    event("program start", program=plan["program"], run=n, ff=run.get("ff"), feed=run.get("feed"))
    c.auto(linuxcnc.AUTO_RUN, 0)
    t0 = time.time()
    pressed = False
    while time.time() - t0 < plan.get("timeout_s", 300):
        s.poll()
        poll_errors()
        watch()
        if estop_after is not None and not pressed and time.time() - t0 >= estop_after:
            event("estop press", run=n)
            button.press()
            pressed = True
        if jam_after is not None and not pressed and time.time() - t0 >= jam_after:
            # run.py signals the plant (its --fault jam:NODE@usr1)
            Path(plan["jam_file"]).touch()
            event("jam request", run=n)
            pressed = True
        if s.task_state != linuxcnc.STATE_ON:
            event("machine off", task_state=s.task_state, run=n)
            break
        if s.interp_state == linuxcnc.INTERP_IDLE and time.time() - t0 > 0.5:
            event("program end", position=list(s.actual_position[3:6]), run=n)
            break
        time.sleep(0.005)
    else:
        event("timeout", step="program", run=n)
    s.poll()
    if any(s.joint[k]["fault"] for k in range(3)):
        event("amp fault", joints=[k for k in range(3) if s.joint[k]["fault"]], run=n)
    done = s.task_state == linuxcnc.STATE_ON and s.interp_state == linuxcnc.INTERP_IDLE
    return "program done" if done else "stopped"


def mdi_idle() -> bool:
    return (
        s.interp_state == linuxcnc.INTERP_IDLE and s.queue == 0 and s.inpos and s.current_vel == 0.0
    )


def main() -> None:
    event("start")
    c.state(linuxcnc.STATE_ESTOP_RESET)
    if not wait(lambda: s.task_state == linuxcnc.STATE_ESTOP_RESET, 60, "estop reset"):
        fail("no estop reset")
    if plan.get("ready_file"):
        # closed loop: the plant starts now (a platform without torque falls), then machine on
        Path(plan["ready_file"]).touch()
        event("ready")
        if not wait(lambda: Path(plan["go_file"]).exists(), 30, "plant start"):
            fail("no plant")
    c.state(linuxcnc.STATE_ON)
    if not wait(lambda: s.task_state == linuxcnc.STATE_ON, 30, "machine on"):
        fail("no machine on")
    event("machine on")
    c.mode(linuxcnc.MODE_MANUAL)
    c.wait_complete()
    c.home(-1)
    if not wait(lambda: all(s.homed[k] for k in range(3)), 30, "home"):
        fail("not homed")
    event("homed", position=list(s.actual_position[3:6]))
    c.mode(linuxcnc.MODE_MDI)
    c.wait_complete()
    for cmd in plan.get("mdi", []):
        event("mdi", command=cmd)
        c.mdi(cmd)
        c.wait_complete(60)
        time.sleep(0.2)
        wait(mdi_idle, 60, "mdi")
        if s.task_state != linuxcnc.STATE_ON:
            fail("stopped during MDI")
    event("mdi done", position=list(s.actual_position[3:6]))
    if plan.get("program"):
        c.mode(linuxcnc.MODE_AUTO)
        c.wait_complete()
        c.program_open(plan["program"])
        c.wait_complete()
        runs = plan.get("runs") or [{"estop_after_s": plan.get("estop_after_s")}]
        for n, run in enumerate(runs):
            log["outcome"] = run_program(n, run)
            if log["outcome"] != "program done":
                break
    else:
        log["outcome"] = "mdi done"
    s.poll()
    log["joints"] = joints("ferror_highmark")
    log["position"] = list(s.actual_position[3:6])
    # machine off: amp-enable falls and the component DISABLEs the drives before LinuxCNC
    # stops (an unloaded component would leave them to their watchdog)
    c.state(linuxcnc.STATE_OFF)
    # (LinuxCNC reports a machine turned off as STATE_ESTOP_RESET, not STATE_OFF)
    wait(lambda: s.task_state != linuxcnc.STATE_ON, 5, "machine off")
    event("machine off at the end")
    time.sleep(0.5)
    poll_errors()
    save()


try:
    main()
except Exception as exc:  # the log must say what went wrong
    log["outcome"] = f"exception: {exc!r}"
    save()
