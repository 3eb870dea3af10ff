"""pm3r_hil.check.cnc on candump logs written here: statuses computed by the reference at each
setpoint pass; one status off by 1e-6 m in q (ten times the f32 q tolerance) fails that drive's
q row only; a status whose setpoint is not in the log is counted unmatched."""

from __future__ import annotations

import math
from pathlib import Path

import can

from pm3r_hil.can.candump import LoggedFrame, write_candump
from pm3r_hil.can.protocol import Protocol
from pm3r_hil.check.cnc import check_log
from pm3r_hil.model.reference import Reference, Setpoint

TOP = Path(__file__).resolve().parents[2]


def default_params_path() -> Path:
    return TOP / "host/params/default.json"


def _frame(proto: Protocol, name: str, values: dict[str, float | int]) -> can.Message:
    msg = proto.db.get_message_by_name(name)
    return can.Message(
        arbitration_id=msg.frame_id,
        is_extended_id=False,
        is_fd=True,
        bitrate_switch=True,
        data=msg.encode(values, strict=True),
    )


def _log(path: Path, q_offset: float = 0.0, orphan: bool = False) -> Path:
    proto, ref = Protocol(), Reference()
    params = ref.load_params(default_params_path())
    frames: list[LoggedFrame] = []
    t = 0.0
    for k in range(20):
        phi = (0.05 * math.sin(0.3 * k), 0.04 * math.cos(0.2 * k), 0.01 * k)
        sp = Setpoint(phi=phi, dphi=(0.1, -0.2, 0.3))
        frames.append(LoggedFrame(t, proto.setpoint_frame(k, k * 1000, sp), sent=True))
        # the status as the drives decode the setpoint: the frame's own values
        dec = proto.decode(frames[-1].msg)
        sig = dec.signals  # type: ignore[union-attr]
        sp_dec = Setpoint(
            phi=[float(sig[f"phi_{a}"]) for a in "xyz"],
            dphi=[float(sig[f"dphi_{a}"]) for a in "xyz"],
        )
        ev = ref.evaluate(params, sp_dec)
        for node in (1, 2, 3):
            q = float(ev.q[node - 1]) + (q_offset if (node == 2 and k == 7) else 0.0)
            values: dict[str, float | int] = {
                "seq": k + 100 if (orphan and node == 3 and k == 5) else k,
                "time_us": k * 1000,
                "state": 2,
                "output_mode": 1,
                "flag_saturated": 0,
                "flag_seq_gap": 0,
                "flag_underrun": 0,
                "fault": 0,
                "q": q,
                "qd": float(ev.qd[node - 1]),
                "qdd": float(ev.qdd[node - 1]),
                "tau": float(ev.tau[node - 1]),
                "power": 0.0,
                "theta_cmd": 0.0,
                "omega_cmd": 0.0,
                "tau_cmd": 0.0,
                "compute_ns": 0,
            }
            t += 1e-4
            frames.append(LoggedFrame(t, _frame(proto, f"Status_{node}", values), sent=False))
        t += 1e-3
    write_candump(path, "vcan0", frames)
    return path


def test_reference_statuses_pass(tmp_path: Path) -> None:
    res = check_log(_log(tmp_path / "ok.log"), default_params_path())
    assert all(r.passed() for r in res.values())
    assert all(r.statuses == 20 for r in res.values())


def test_a_wrong_q_fails_that_drive_only(tmp_path: Path) -> None:
    res = check_log(_log(tmp_path / "bad.log", q_offset=1e-6), default_params_path())
    assert not res[2].passed()
    assert res[2].worst["q"] > res[2].tolerance["q"]
    assert res[2].worst["qd"] <= res[2].tolerance["qd"]
    assert res[1].passed() and res[3].passed()


def test_an_unmatched_status_fails(tmp_path: Path) -> None:
    res = check_log(_log(tmp_path / "orphan.log", orphan=True), default_params_path())
    assert res[3].unmatched == 1 and not res[3].passed()
    assert res[1].passed()
