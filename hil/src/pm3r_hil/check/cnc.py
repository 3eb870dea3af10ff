"""Checks a candump log of the drives' bus against the reference model, for streams the bridge
did not send (LinuxCNC's pm3r_can component, docs/linuxcnc.md): every Status_N is compared with
the reference at the setpoint the drives decoded (the Setpoint frame with that seq in the same
stream, its values as the DBC scales them), with the bridge's tolerance table
(pm3r_hil.check.checker.TOLERANCES, the f32 drive's). A stream begins at each Setpoint with seq 0.

    python -m pm3r_hil.check.cnc --log bus.log --params MACHINE.json [--variant f32|q31]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from pm3r_hil.can.candump import read_candump
from pm3r_hil.can.protocol import DriveState, Fault, HostFrame, Protocol, Status, Variant
from pm3r_hil.check.checker import TOLERANCES
from pm3r_hil.model.reference import Reference, ReferenceModelError, Setpoint

QUANTITIES = ("q", "qd", "qdd", "tau")


@dataclass
class DriveResult:
    statuses: int = 0
    unmatched: int = 0  # a status whose setpoint is not in the log
    flagged: int = 0  # saturated, gap or underrun
    faults: list[str] = field(default_factory=list)
    worst: dict[str, float] = field(default_factory=dict)  # |drive - reference|
    at_t: dict[str, float] = field(default_factory=dict)  # s, log time of the worst
    tolerance: dict[str, float] = field(default_factory=dict)

    def passed(self) -> bool:
        return (
            self.statuses > 0
            and self.unmatched == 0
            and self.flagged == 0
            and all(self.worst[k] <= self.tolerance[k] for k in self.worst)
        )


def check_log(
    log: Path, params_path: Path, variant: Variant = Variant.F32
) -> dict[int, DriveResult]:
    proto = Protocol()
    ref = Reference()
    params = ref.load_params(params_path)
    stream = -1
    setpoints: dict[tuple[int, int], Setpoint] = {}
    pairs: list[tuple[int, Status, Setpoint | None, float]] = []
    faults: dict[int, list[str]] = {1: [], 2: [], 3: []}
    for msg in read_candump(log):
        frame = proto.decode(msg)
        if isinstance(frame, HostFrame) and frame.name == "Setpoint":
            sig = frame.signals
            if int(sig["seq"]) == 0:
                stream += 1
            setpoints[(stream, int(sig["seq"]))] = Setpoint(
                phi=[float(sig[f"phi_{a}"]) for a in "xyz"],
                dphi=[float(sig[f"dphi_{a}"]) for a in "xyz"],
                ddphi=[float(sig[f"ddphi_{a}"]) for a in "xyz"],
                dddphi=[float(sig[f"dddphi_{a}"]) for a in "xyz"],
            )
        elif isinstance(frame, Status) and frame.state == DriveState.ENABLED:
            pairs.append((frame.node, frame, setpoints.get((stream, frame.seq)), msg.timestamp))
        elif isinstance(frame, Fault):
            faults[frame.node].append(f"{frame.fault.name} at {msg.timestamp:.6f}")
    results = {n: DriveResult(faults=faults[n]) for n in (1, 2, 3)}
    expected: list[tuple[int, Status, dict[str, float], float]] = []
    peak = dict.fromkeys(QUANTITIES, 0.0)
    for node, st, sp, t in pairs:
        r = results[node]
        r.statuses += 1
        r.flagged += int(st.flag_saturated or st.flag_seq_gap or st.flag_underrun)
        if sp is None:
            r.unmatched += 1
            continue
        try:
            ev = ref.evaluate(params, sp)
        except ReferenceModelError:
            r.unmatched += 1
            continue
        want = {k: float(getattr(ev, k)[node - 1]) for k in QUANTITIES}
        for k in QUANTITIES:
            peak[k] = max(peak[k], abs(want[k]))
        expected.append((node, st, want, t))
    tol = TOLERANCES[variant]
    for node, st, want, t in expected:
        r = results[node]
        for k in QUANTITIES:
            err = abs(float(getattr(st, k)) - want[k])
            if err >= r.worst.get(k, -1.0):
                r.worst[k] = err
                r.at_t[k] = t
            r.tolerance[k] = tol.limit(k, peak[k])
    return results


def table(results: dict[int, DriveResult]) -> str:
    lines = [f"{'drive':<6}{'check':<8}{'worst error':>14}{'tolerance':>14}  verdict"]
    for node, r in results.items():
        for k in QUANTITIES:
            if k in r.worst:
                ok = r.worst[k] <= r.tolerance[k]
                lines.append(
                    f"{node:<6}{k:<8}{r.worst[k]:>14.3e}{r.tolerance[k]:>14.3e}  "
                    f"{'PASS' if ok else 'FAIL'}"
                )
        lines.append(
            f"{node:<6}statuses {r.statuses}, unmatched {r.unmatched}, flagged {r.flagged}, "
            f"faults {', '.join(r.faults) or 'none'}  {'PASS' if r.passed() else 'FAIL'}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--log", type=Path, required=True)
    ap.add_argument("--params", type=Path, required=True)
    ap.add_argument("--variant", choices=("f32", "q31"), default="f32")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    results = check_log(a.log, a.params, Variant.F32 if a.variant == "f32" else Variant.Q31)
    print(table(results))
    if a.json is not None:
        a.json.write_text(json.dumps({n: r.__dict__ for n, r in results.items()}, indent=1))
    return 0 if all(r.passed() for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
