"""TEST DOUBLE of the drive, for the host-side tests of pm3r_hil.run.runner only. Not the drive.

The real drive is firmware/src/app (the pm3r-drive program); the HIL suite (tests/hil) checks
that one over real vcan. This stand-in speaks the DBC's protocol on python-can's in-process
`virtual` bus, in lockstep only, so that the runner's bookkeeping (matching statuses to
setpoints, timeouts, faults, counters, logs) can be tested here without a CAN kernel. Its
values come from the reference model at the setpoint as received (decoded from the frame),
so its only errors are the protocol's rounding, plus whatever a test injects:

    q_offset[node]      m added to that node's q (a drive that is wrong by that much)
    drop_status[node]   setpoint indices whose status that node never sends
    fault_at[node]      setpoint index at which that node raises a CORE fault (status -7)
    ignore_wrench       nodes that compute as if no Wrench frame had come
    drop_decomp[node]   setpoint indices whose Decomp that node never sends
    decomp_offset[node] (part, N*m) added to that part of that node's Decomps

Like the drive (firmware/protocol/README.md), it keeps the newest Wrench frame (any state) and
uses it from the next setpoint on, takes SET_MODE in IDLE only, and with decomp_stream sends a
Decomp_N after every status in ENABLED, its parts the reference's tau_cause / tau_body. In the
compact profile (SET_MODE profile COMPACT) it answers with Compact_N instead of Status_N, but
with the full Status_N after a REQUEST_STATUS (ENABLED only); it takes SetpointCompact in
either profile, as the Setpoint that pm3r_hil.can.protocol.CompactDecoder makes of it (the drive's
rules: seq and time unwrapped, a time not after the newest refused, dddphi derived), restarted
at each ENABLE. q_offset moves the Compact frame's theta_cmd by 2 pi / lead as much.

Its guard is the reference's verdict (PM3R_REF_ERR_* = pm3r_status): a refused sample gives a
Fault frame, then a status in FAULT.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

import can

from pm3r_hil.can.protocol import (
    AXES,
    Command,
    CommandResult,
    DriveState,
    FaultCode,
    HostFrame,
    Profile,
    Protocol,
    wrap_theta,
)
from pm3r_hil.model.reference import (
    BODY_NAMES,
    CAUSE_NAMES,
    InputStruct,
    OutputStruct,
    ParamsStruct,
    Reference,
)


@dataclass
class Injections:
    q_offset: dict[int, float] = field(default_factory=dict)
    drop_status: dict[int, set[int]] = field(default_factory=dict)
    fault_at: dict[int, int] = field(default_factory=dict)
    ignore_wrench: set[int] = field(default_factory=set)
    drop_decomp: dict[int, set[int]] = field(default_factory=dict)
    decomp_offset: dict[int, tuple[str, float]] = field(default_factory=dict)


class DriveDouble:
    """Three stand-in drives (nodes 1..3) in one thread on a virtual bus channel."""

    def __init__(
        self,
        channel: str,
        protocol: Protocol,
        ref: Reference,
        params: ParamsStruct,
        injections: Injections | None = None,
    ) -> None:
        self.protocol = protocol
        self.ref = ref
        self.params = params
        self.inj = injections or Injections()
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.state = dict.fromkeys((1, 2, 3), DriveState.IDLE)
        self.fault = dict.fromkeys((1, 2, 3), FaultCode.NONE)
        self.core_status = dict.fromkeys((1, 2, 3), 0)
        self.last = dict.fromkeys((1, 2, 3), (0, 0, 0))  # last_command, last_result, token
        self.counters = {n: dict.fromkeys(("setpoints", "refused"), 0) for n in (1, 2, 3)}
        self.held_q = dict.fromkeys((1, 2, 3), 0.0)
        self.decomp_stream = dict.fromkeys((1, 2, 3), False)
        self.profile = dict.fromkeys((1, 2, 3), Profile.VERIFICATION)
        self.status_once = dict.fromkeys((1, 2, 3), False)
        # The newest Wrench frame's values as decoded (force N, point m, moment N*m).
        self.wrench: dict[str, tuple[float, float, float]] = {}
        self.index = 0  # setpoints accepted since the start, to find injections by index
        self.decoder = protocol.compact_decoder(float(params.limits.dddphi_max))
        self.clock_us = 0  # the newest setpoint's time: where a new compact stream starts
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self) -> DriveDouble:
        self._thread.start()
        for node in (1, 2, 3):
            self._heartbeat(node)  # the boot heartbeat
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bus.shutdown()

    def _send(self, name: str, values: Mapping[str, float | int]) -> None:
        msg = self.protocol.db.get_message_by_name(name)
        data = msg.encode(dict(values), strict=True)
        self.bus.send(
            can.Message(
                arbitration_id=msg.frame_id,
                is_extended_id=False,
                is_fd=True,
                bitrate_switch=True,
                data=data,
            )
        )

    def _heartbeat(self, node: int) -> None:
        cmd, result, token = self.last[node]
        counters = {f"cnt_{k}": 0 for k in ("bad_length", "bad_range", "unknown_id")}
        counters |= {f"cnt_{k}": 0 for k in ("seq_gap", "underrun", "tx_error")}
        counters |= {f"cnt_{k}": v for k, v in self.counters[node].items()}
        self._send(
            f"Heartbeat_{node}",
            {
                "state": int(self.state[node]),
                "output_mode": 1,
                "decomp_stream": int(self.decomp_stream[node]),
                "variant": 0,
                "profile": int(self.profile[node]),
                "fault": int(self.fault[node]),
                "core_status": self.core_status[node],
                "last_command": cmd,
                "last_result": result,
                "token": token,
                "node": node,
                "time_us": 0,
                "param_id": 0,
                **counters,
            },
        )

    def _serve(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None:
                continue
            frame = self.protocol.decode(msg)
            if not isinstance(frame, HostFrame):
                continue
            if frame.name.startswith("Command_"):
                self._command(int(frame.name[-1]), frame.signals)
            elif frame.name == "Setpoint":
                self._setpoint(frame.signals)
            elif frame.name == "SetpointCompact":
                got = self.decoder.take(bytes(msg.data))
                if got is None:
                    for node in (1, 2, 3):
                        self.counters[node]["refused"] += 1
                    continue
                values: dict[str, float | int] = {"seq": got.seq, "time_us": got.time_us}
                for name in ("phi", "dphi", "ddphi", "dddphi"):
                    for axis, v in zip(AXES, getattr(got, name), strict=True):
                        values[f"{name}_{axis}"] = v
                self._setpoint(values)
            elif frame.name == "Wrench":
                self.wrench = {
                    name: (
                        float(frame.signals[f"{name}_x"]),
                        float(frame.signals[f"{name}_y"]),
                        float(frame.signals[f"{name}_z"]),
                    )
                    for name in ("force", "point", "moment")
                }

    def _command(self, node: int, sig: Mapping[str, float | int]) -> None:
        command = Command(int(sig["command"]))
        allowed = {
            Command.PING: set(DriveState),
            Command.ENABLE: {DriveState.IDLE},
            Command.DISABLE: {DriveState.ENABLED},
            Command.CLEAR_FAULT: {DriveState.FAULT},
            Command.SET_MODE: {DriveState.IDLE},
            Command.REQUEST_STATUS: {DriveState.ENABLED},
        }.get(command, set())
        result = CommandResult.OK
        if self.state[node] not in allowed:
            result = CommandResult.REFUSED_STATE
            self.counters[node]["refused"] += 1
        elif command == Command.ENABLE:
            self.state[node] = DriveState.ENABLED
            self.decoder.restart(self.clock_us)
        elif command == Command.SET_MODE:
            self.decomp_stream[node] = bool(sig["decomp_stream"])
            self.profile[node] = Profile(int(sig["profile"]))
        elif command == Command.REQUEST_STATUS:
            self.status_once[node] = True
        elif command in (Command.DISABLE, Command.CLEAR_FAULT):
            self.state[node] = DriveState.IDLE
            self.fault[node] = FaultCode.NONE
        self.last[node] = (int(command), int(result), int(sig["token"]))
        self._heartbeat(node)

    def _setpoint(self, sig: Mapping[str, float | int]) -> None:
        k = self.index
        self.clock_us = int(sig["time_us"])
        self.index += 1
        inp = InputStruct()
        for name in ("phi", "dphi", "ddphi", "dddphi"):
            getattr(inp, name)[:] = [float(sig[f"{name}_{a}"]) for a in AXES]
        bare = self.ref.evaluate_raw(self.params, inp)
        for name, vec in self.wrench.items():
            getattr(inp, name)[:] = vec
        loaded = self.ref.evaluate_raw(self.params, inp)
        for node in (1, 2, 3):
            ev = bare if node in self.inj.ignore_wrench else loaded
            if self.state[node] != DriveState.ENABLED:
                self.counters[node]["refused"] += 1
                continue
            self.counters[node]["setpoints"] += 1
            verdict = ev.guard
            if self.inj.fault_at.get(node) == k:
                verdict = -7
            if verdict != 0:
                self.state[node] = DriveState.FAULT
                self.fault[node] = FaultCode.CORE
                self.core_status[node] = verdict
                self._send(
                    f"Fault_{node}",
                    {
                        "fault": 1,
                        "core_status": verdict,
                        "state_before": 2,
                        "seq": int(sig["seq"]),
                        "time_us": int(sig["time_us"]),
                        "detail": 0,
                        "param_id": 0,
                        "peer_param_id": 0,
                    },
                )
            if k in self.inj.drop_status.get(node, set()):
                continue
            faulted = self.state[node] == DriveState.FAULT
            axis = node - 1
            if not faulted:
                self.held_q[node] = float(ev.q[axis]) + self.inj.q_offset.get(node, 0.0)
            values = {
                "seq": int(sig["seq"]),
                "time_us": int(sig["time_us"]),
                "state": int(self.state[node]),
                "output_mode": 1,
                "flag_saturated": 0,
                "flag_seq_gap": 0,
                "flag_underrun": 0,
                "fault": int(self.fault[node]),
                "q": self.held_q[node],
                "qd": 0.0 if faulted else float(ev.qd[axis]),
                "qdd": 0.0 if faulted else float(ev.qdd[axis]),
                "tau": 0.0 if faulted else float(ev.tau[axis]),
                "power": 0.0 if faulted else float(ev.power[axis]),
                "theta_cmd": float(ev.theta[axis]),
                "omega_cmd": 0.0 if faulted else float(ev.dtheta[axis]),
                "tau_cmd": 0.0 if faulted else float(ev.tau[axis]),
                "compute_ns": 0,
            }
            if self.profile[node] == Profile.COMPACT and not self.status_once[node]:
                self._compact(node, values)
            else:
                self.status_once[node] = False
                self._send(f"Status_{node}", values)
            if self.decomp_stream[node] and not faulted:
                self._decomp(node, k, sig, ev)

    def _compact(self, node: int, status: Mapping[str, float | int]) -> None:
        """Compact_N from the Status_N values it stands for; theta_cmd carries q_offset."""
        lead = float(self.params.chain[node - 1].lead)
        offset = self.inj.q_offset.get(node, 0.0) * 2.0 * math.pi / lead
        self._send(
            f"Compact_{node}",
            {
                "seq": int(status["seq"]) & 0xFF,
                "state": int(status["state"]),
                "fault": int(status["fault"]),
                "flag_saturated": 0,
                "flag_seq_gap": 0,
                "flag_underrun": 0,
                "tau": status["tau"],
                "theta_cmd": wrap_theta(float(status["theta_cmd"]) + offset),
                "omega_cmd": status["omega_cmd"],
                "following_error": 0.0,
            },
        )

    def _decomp(self, node: int, k: int, sig: Mapping[str, float | int], ev: OutputStruct) -> None:
        if k in self.inj.drop_decomp.get(node, set()):
            return
        axis = node - 1
        parts = {name: float(ev.tau_cause[row][axis]) for row, name in enumerate(CAUSE_NAMES)}
        parts |= {
            name: float(ev.tau_body[row][axis])
            for row, name in enumerate(BODY_NAMES)
            if name != "ext"
        }
        if node in self.inj.decomp_offset:
            part, offset = self.inj.decomp_offset[node]
            parts[part] += offset
        self._send(
            f"Decomp_{node}",
            {
                "seq": int(sig["seq"]),
                "time_us": int(sig["time_us"]),
                "flag_saturated": 0,
                **{f"tau_{name}": v for name, v in parts.items()},
            },
        )
