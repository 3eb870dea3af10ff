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
    event("timeout", step=what, task_state=s.task_state, task_mode=s.task_mode)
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


# This script's HAL component: the python hal module sets pins (the component's ff) only from
# a process that has one, and its pin "ok" is the test's E-stop button (connected to the
# signal estop-button by the first run that presses it).
button = hal.component("pm3r-headless")
button.newpin("ok", hal.HAL_BIT, hal.HAL_OUT)
button["ok"] = True
button.ready()
button_wired = False
watch_pins = True
last_pins = None


def watch():
    """Logs the component's per-drive state, fault and why pins when they change (what the
    component made of the drives' frames, beside the bus log's view)."""
    global watch_pins, last_pins
    if not watch_pins:
        return
    try:
        pins = [hal.get_value(f"pm3r-can.{p}{i}") for p in ("state", "fault", "why") for i in range(3)]
        pins.append(hal.get_value("pm3r-can.setpoints"))
    except Exception as exc:  # an older hal module without get_value: no watch
        event("no pin watch", error=repr(exc))
        watch_pins = False
        return
    if last_pins is None or pins[:9] != last_pins[:9]:
        event("pins", state=pins[0:3], fault=pins[3:6], why=pins[6:9], setpoints=pins[9])
    last_pins = pins


def run_program(n, run):
    """Program run n of the plan: the feedforward pin and the feed override set first when the
    run names them (the component sends SET_FF on the change), an E-stop or the jam request
    that long into it when it names one. Returns the outcome: "program done", or "stopped"
    (the machine left ON: E-stop, amp fault)."""
    global button_wired
    if run.get("ff") is not None:
        hal.set_p("pm3r-can.ff", "1" if run["ff"] else "0")
        event("ff", on=bool(run["ff"]))
        time.sleep(0.2)
    estop_after = run.get("estop_after_s")
    jam_after = run.get("jam_after_s")
    # the feed override (1 unless the run names one): G1 moves at that fraction of their feed
    c.feedrate(run.get("feed") or 1.0)
    if estop_after is not None and not button_wired:
        hal.connect("pm3r-headless.ok", "estop-button")
        button_wired = True
    event(
        "program start", program=plan["program"], run=n, ff=run.get("ff"), feed=run.get("feed")
    )
    c.auto(linuxcnc.AUTO_RUN, 0)
    t0 = time.time()
    pressed = False
    while time.time() - t0 < plan.get("timeout_s", 300):
        s.poll()
        poll_errors()
        watch()
        if estop_after is not None and not pressed and time.time() - t0 >= estop_after:
            event("estop press", run=n)
            button["ok"] = False
            pressed = True
        if jam_after is not None and not pressed and time.time() - t0 >= jam_after:
            # run.py signals the plant (its --fault jam:NODE@usr1)
            open(plan["jam_file"], "w").close()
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
        runs = plan.get("runs") or [{"estop_after_s": plan.get("estop_after_s")}]
        for n, run in enumerate(runs):
            log["outcome"] = run_program(n, run)
            if log["outcome"] != "program done":
                break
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
    # (LinuxCNC reports a machine turned off as STATE_ESTOP_RESET, not STATE_OFF)
    wait(lambda: s.task_state != linuxcnc.STATE_ON, 5, "machine off")
    event("machine off at the end")
    time.sleep(0.5)
    poll_errors()
    save()
except Exception as exc:  # the log must say what went wrong
    log["outcome"] = f"exception: {exc!r}"
    save()
