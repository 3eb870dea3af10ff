#!/usr/bin/python3
"""LinuxCNC's DISPLAY for runs without a person (docs/linuxcnc.md): E-stop reset, machine on,
home all joints, the MDI commands, then the program in AUTO, through the `linuxcnc` module
(run by /usr/bin/python3, which has it). LinuxCNC writes no log without a terminal, so this
writes its own: every step with its time (CLOCK_REALTIME, as candump's stamps), the outcome, and
the error messages LinuxCNC reported. LinuxCNC shuts down when this exits.

The plan is a JSON file named by $PM3R_CNC_PLAN: {"program": path or null, "mdi": [...],
"estop_after_s": s or null (an E-stop that long into the program, by the HAL signal
estop-button), "timeout_s": s, "log": path}.
"""

import json
import os
import sys
import time

import hal  # type: ignore[import-not-found]
import linuxcnc  # type: ignore[import-not-found]

plan = json.load(open(os.environ["PM3R_CNC_PLAN"]))
log = {"events": [], "errors": [], "outcome": "started"}


def event(what, **more):
    log["events"].append(dict(t=time.time(), what=what, **more))


def save():
    with open(plan["log"], "w") as f:
        json.dump(log, f, indent=1)


s = linuxcnc.stat()
c = linuxcnc.command()
e = linuxcnc.error_channel()


def poll_errors():
    while True:
        err = e.poll()
        if not err:
            return
        log["errors"].append({"t": time.time(), "kind": err[0], "text": err[1]})


def wait(cond, timeout, what):
    end = time.time() + timeout
    while time.time() < end:
        s.poll()
        poll_errors()
        if cond():
            return True
        time.sleep(0.01)
    event("timeout", step=what)
    return False


def fail(outcome):
    log["outcome"] = outcome
    s.poll()
    log["joints"] = [
        dict(fault=j["fault"], enabled=j["enabled"], ferror=j["ferror_current"], homed=j["homed"])
        for j in s.joint[:3]
    ]
    save()
    sys.exit(0)


try:
    event("start")
    c.state(linuxcnc.STATE_ESTOP_RESET)
    wait(lambda: s.task_state == linuxcnc.STATE_ESTOP_RESET, 60, "estop reset") or fail(
        "no estop reset"
    )
    if plan.get("ready_file"):
        # closed loop: the plant starts now (a platform without torque falls), then machine on
        open(plan["ready_file"], "w").close()
        event("ready")
        wait(lambda: os.path.exists(plan["go_file"]), 30, "plant start") or fail("no plant")
    c.state(linuxcnc.STATE_ON)
    wait(lambda: s.task_state == linuxcnc.STATE_ON, 30, "machine on") or fail("no machine on")
    event("machine on")
    c.mode(linuxcnc.MODE_MANUAL)
    c.wait_complete()
    c.home(-1)
    wait(lambda: all(s.homed[k] for k in range(3)), 30, "home") or fail("not homed")
    event("homed", position=list(s.actual_position[3:6]))
    c.mode(linuxcnc.MODE_MDI)
    c.wait_complete()
    for cmd in plan.get("mdi", []):
        event("mdi", command=cmd)
        c.mdi(cmd)
        c.wait_complete(60)
        time.sleep(0.2)
        wait(
            lambda: (
                s.interp_state == linuxcnc.INTERP_IDLE
                and s.queue == 0
                and s.inpos
                and s.current_vel == 0.0
            ),
            60,
            "mdi",
        )
        if s.task_state != linuxcnc.STATE_ON:
            fail("stopped during MDI")
    event("mdi done", position=list(s.actual_position[3:6]))
    if plan.get("program"):
        c.mode(linuxcnc.MODE_AUTO)
        c.wait_complete()
        c.program_open(plan["program"])
        c.wait_complete()
        event("program start", program=plan["program"])
        c.auto(linuxcnc.AUTO_RUN, 0)
        t0 = time.time()
        estop_after = plan.get("estop_after_s")
        button = None
        if estop_after is not None:
            button = hal.component("pm3r-test-estop")
            button.newpin("ok", hal.HAL_BIT, hal.HAL_OUT)
            button["ok"] = True
            button.ready()
            hal.connect("pm3r-test-estop.ok", "estop-button")
        stopped = False
        while time.time() - t0 < plan.get("timeout_s", 300):
            s.poll()
            poll_errors()
            if button is not None and not stopped and time.time() - t0 >= estop_after:
                event("estop press")
                button["ok"] = False
                stopped = True
            if s.task_state != linuxcnc.STATE_ON:
                event("machine off", task_state=s.task_state)
                break
            if s.interp_state == linuxcnc.INTERP_IDLE and time.time() - t0 > 0.5:
                event("program end", position=list(s.actual_position[3:6]))
                break
            time.sleep(0.005)
        else:
            event("timeout", step="program")
        s.poll()
        if any(s.joint[k]["fault"] for k in range(3)):
            event("amp fault", joints=[k for k in range(3) if s.joint[k]["fault"]])
        log["outcome"] = (
            "program done"
            if s.task_state == linuxcnc.STATE_ON and s.interp_state == linuxcnc.INTERP_IDLE
            else "stopped"
        )
    else:
        log["outcome"] = "mdi done"
    s.poll()
    log["joints"] = [
        dict(fault=j["fault"], enabled=j["enabled"], ferror=j["ferror_highmark"], homed=j["homed"])
        for j in s.joint[:3]
    ]
    log["position"] = list(s.actual_position[3:6])
    # machine off: amp-enable falls and the component DISABLEs the drives before LinuxCNC
    # stops (an unloaded component would leave them to their watchdog)
    c.state(linuxcnc.STATE_OFF)
    wait(lambda: s.task_state == linuxcnc.STATE_OFF, 5, "machine off")
    event("machine off at the end")
    time.sleep(0.5)
    poll_errors()
    save()
except Exception as exc:  # the log must say what went wrong
    log["outcome"] = f"exception: {exc!r}"
    save()
