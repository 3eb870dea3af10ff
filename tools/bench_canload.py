"""CAN FD bus load of the pm3r protocol (firmware/protocol/pm3r.dbc), for `make bench`.

Bit counts of an ISO 11898-1:2015 CAN FD data frame in base format (11-bit identifier), with the
bit-rate switch: the arbitration phase at the nominal rate, the data phase at the data rate.

    arbitration phase, nominal rate:
        SOF 1, identifier 11, RRS 1, IDE 1, FDF 1, res 1, BRS 1              17 bits
        + the dynamic stuff bits among them (the identifier is known: counted exactly)
        CRC delimiter 1, ACK slot 1, ACK delimiter 1, EOF 7, intermission 3  13 bits
    data phase, data rate:
        ESI 1, DLC 4                                                          5 bits
        data field                                                         8 n bits
        + the dynamic stuff bits from ESI to the end of the data field
        stuff count 4 (3-bit Gray-coded count of dynamic stuff bits mod 8, parity 1)
        CRC 17 (n <= 16) or 21 (n > 16)
        fixed stuff bits: one before the stuff count and one after every 4 bits of
        stuff count + CRC: 1 + floor((4 + 17 - 1) / 4) = 6, or 1 + floor((4 + 21 - 1) / 4) = 7

Dynamic stuffing (SOF to the end of the data field): after 5 consecutive bits of one value a bit
of the other value is inserted, and it counts towards the next run. The header and ESI/DLC are
known for a given frame (ESI = 0, error active), so they are stuffed exactly; the data bytes are
not known in advance, so the data field gets a lower bound (no stuff bit: payloads without 5
equal bits in a row) and a worst case: with r equal bits ending the known part (1 <= r <= 5,
r counting a stuff bit just inserted as 1), the first stuff bit can come after 5 - r data bits
and then one every 4, so m data bits get at most 1 + floor((m - (5 - r)) / 4) stuff bits
(0 when m < 5 - r). A stuff bit inserted after BRS is sent after the switch, at the data rate.

BRS and the CRC delimiter switch the rate at their sample points; both are counted whole at the
nominal rate here (the slower one: an upper bound, by under one nominal bit per frame).
Bus idle between frames is not load. A frame's time is nominal_bits / f_nominal +
data_bits / f_data; the load of a set of frames sent at their rates is the sum of time x rate.

Frames per setpoint (the DBC's comment and its GenMsgCycleTime attributes): the Setpoint
broadcast once, the three drives' Status frames once each, and each drive's Heartbeat at its
cycle time (100 ms), independent of the setpoint rate; optionally the three Decomp frames after
the statuses (SET_MODE decomp_stream 1). The compact profile (SET_MODE profile COMPACT) streams
SetpointCompact and the three drives' Compact frames instead; the full Status it sends on
REQUEST_STATUS is on demand, not part of the stream.

What the compact profile's resolutions cost against the ideal trajectory (`quantisation_cost`,
with the reference library): every built-in trajectory sampled at GOAL_RATE_HZ, the reference at
each ideal setpoint against the reference at the setpoint as the drives decode it from its
SetpointCompact frame (pm3r_hil.run.planning.compact_stream), the largest |difference| of q, qd,
qdd and tau over the samples and motors, each as a share of that quantity's peak over the
trajectory (q: of its peak travel from the first sample), on each machine given. A trajectory
stops at its first setpoint the frame cannot carry or the guard refuses.

    .venv/bin/python tools/bench_canload.py [--dbc FILE] [--json FILE] [--ref LIB PARAMS...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Final

from pm3r_hil.can.protocol import Protocol, default_dbc_path

DEFAULT_DBC: Final = default_dbc_path()
NOMINAL_BPS: Final = 1_000_000.0  # arbitration phase, bit/s
DATA_BPS: Final = 5_000_000.0  # data phase, bit/s
LOAD_LIMIT: Final = 0.70  # the most of the bus the protocol may take
RATES_HZ: Final = (250.0, 500.0, 1000.0, 2000.0, 2500.0, 4000.0)
GOAL_RATE_HZ: Final = 2500.0  # three drives at this setpoint rate under LOAD_LIMIT: the goal
PROFILES: Final = ("verification", "compact")
STUFF_RUN: Final = 5  # equal bits that force a stuff bit
# Fixed field lengths (bits) of an FD base-format frame; see the module docstring.
HEADER_BITS: Final = 17  # SOF .. BRS
TRAILER_BITS: Final = 13  # CRC delimiter, ACK slot and delimiter, EOF, intermission
STUFF_COUNT_BITS: Final = 4
FD_DLC: Final = {12: 9, 16: 10, 20: 11, 24: 12, 32: 13, 48: 14, 64: 15}


def dlc_of(length: int) -> int:
    """The DLC code of an FD data field of `length` bytes."""
    if 0 <= length <= 8:
        return length
    if length in FD_DLC:
        return FD_DLC[length]
    raise ValueError(f"{length} bytes is not a CAN FD data length (0-8, 12-24 by 4, 32, 48, 64)")


def crc_bits(length: int) -> int:
    return 17 if length <= 16 else 21


def fixed_stuff_bits(length: int) -> int:
    """Fixed stuff bits of the CRC field: one before the stuff count, one after every 4 bits."""
    return 1 + (STUFF_COUNT_BITS + crc_bits(length) - 1) // 4


def msb_first(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def header(frame_id: int) -> list[int]:
    """SOF .. BRS of a base-format FD frame with bit-rate switch (0 dominant, 1 recessive)."""
    if not 0 <= frame_id < 1 << 11:
        raise ValueError(f"identifier 0x{frame_id:X} is not an 11-bit identifier")
    # SOF, ID, RRS, IDE, FDF, res, BRS
    return [0, *msb_first(frame_id, 11), 0, 0, 1, 0, 1]


@dataclass
class Stuffer:
    """Dynamic bit stuffing: feeds bits, counts the stuff bits inserted after each."""

    last: int = -1  # value of the run in progress (-1 before the first bit)
    run: int = 0  # its length, a stuff bit counting as the first of a run

    def feed(self, bit: int) -> int:
        """Sends one bit; returns 1 if a stuff bit follows it, else 0."""
        if bit == self.last:
            self.run += 1
        else:
            self.last, self.run = bit, 1
        if self.run == STUFF_RUN:
            self.last, self.run = 1 - bit, 1
            return 1
        return 0

    def feed_all(self, bits: Iterable[int]) -> int:
        return sum(self.feed(b) for b in bits)


@dataclass(frozen=True)
class FrameBits:
    """The bits of one frame, split by phase."""

    nominal: int  # at the nominal (arbitration) rate, stuff bits included
    data: int  # at the data rate, stuff bits included
    stuff_nominal: int  # dynamic stuff bits among `nominal`
    stuff_data: int  # dynamic stuff bits among `data`
    fixed_stuff: int  # fixed stuff bits of the CRC field (in `data`)

    def seconds(self, nominal_bps: float = NOMINAL_BPS, data_bps: float = DATA_BPS) -> float:
        return self.nominal / nominal_bps + self.data / data_bps


def _known_part(frame_id: int, length: int) -> tuple[Stuffer, int, int]:
    """Stuffs SOF .. DLC; returns the stuffer and the stuff bits in each phase."""
    st = Stuffer()
    hdr = header(frame_id)
    stuff_nominal = sum(st.feed(b) for b in hdr[:-1])
    # a stuff bit after BRS comes after the switch: data rate
    stuff_data = st.feed(hdr[-1])
    stuff_data += st.feed_all([0, *msb_first(dlc_of(length), 4)])  # ESI (error active), DLC
    return st, stuff_nominal, stuff_data


def _assemble(length: int, stuff_nominal: int, stuff_data: int) -> FrameBits:
    fsb = fixed_stuff_bits(length)
    return FrameBits(
        nominal=HEADER_BITS + TRAILER_BITS + stuff_nominal,
        data=1 + 4 + 8 * length + stuff_data + STUFF_COUNT_BITS + crc_bits(length) + fsb,
        stuff_nominal=stuff_nominal,
        stuff_data=stuff_data,
        fixed_stuff=fsb,
    )


def frame_bits_exact(frame_id: int, data: bytes) -> FrameBits:
    """The bits of one frame with this very payload (bytes sent in order, each MSB first).
    A stuff bit that falls right after the last data bit is counted (an upper bound by one)."""
    st, s_nom, s_data = _known_part(frame_id, len(data))
    for byte in data:
        s_data += st.feed_all(msb_first(byte, 8))
    return _assemble(len(data), s_nom, s_data)


def worst_data_stuff(run: int, bits: int) -> int:
    """Most stuff bits that `bits` free bits can get after a run of `run` equal bits."""
    first = STUFF_RUN - run
    return 0 if bits < first else 1 + (bits - first) // (STUFF_RUN - 1)


def frame_bits_bounds(frame_id: int, length: int) -> tuple[FrameBits, FrameBits]:
    """(fewest, most) bits of a frame of this identifier and length over all payloads."""
    st, s_nom, s_data = _known_part(frame_id, length)
    best = _assemble(length, s_nom, s_data)
    worst = _assemble(length, s_nom, s_data + worst_data_stuff(st.run, 8 * length))
    return best, worst


@dataclass(frozen=True)
class FrameUse:
    """One frame of the protocol and how often it is sent."""

    name: str
    frame_id: int
    length: int
    per_setpoint: int  # sent this many times per setpoint (0: on its own cycle only)
    period_s: float | None  # its own cycle (heartbeats), or None
    best: FrameBits
    worst: FrameBits


def protocol_frames(
    protocol: Protocol, decomp: bool = False, profile: str = "verification"
) -> list[FrameUse]:
    """The frames the protocol sends while streaming in a profile, from the DBC (commands,
    faults, the wrench and requested statuses are not part of the steady stream)."""
    if profile not in PROFILES:
        raise ValueError(f"profile {profile!r}: one of {', '.join(PROFILES)}")
    if profile == "compact":
        streamed = [protocol.setpoint_compact, *protocol.compact.values()]
    else:
        streamed = [protocol.setpoint, *protocol.status.values()]
    if decomp:
        streamed += protocol.decomp.values()
    uses: list[FrameUse] = []
    for msg in sorted([*streamed, *protocol.heartbeat.values()], key=lambda m: m.frame_id):
        if msg.is_extended_frame or not msg.is_fd:
            raise ValueError(f"{msg.name}: the protocol is CAN FD with 11-bit identifiers")
        per_setpoint, period = 0, None
        if msg in streamed:
            per_setpoint = 1
        elif not msg.cycle_time:
            raise ValueError(f"{msg.name}: no GenMsgCycleTime in the DBC")
        else:
            period = msg.cycle_time / 1000.0
        best, worst = frame_bits_bounds(msg.frame_id, msg.length)
        uses.append(FrameUse(msg.name, msg.frame_id, msg.length, per_setpoint, period, best, worst))
    return uses


def load_at(uses: Sequence[FrameUse], rate_hz: float, worst: bool = True) -> float:
    """Fraction of the bus used at `rate_hz` setpoints per second."""
    total = 0.0
    for u in uses:
        t = (u.worst if worst else u.best).seconds()
        total += t * rate_hz * u.per_setpoint
        if u.period_s:
            total += t / u.period_s
    return total


def max_rate(uses: Sequence[FrameUse], limit: float = LOAD_LIMIT, worst: bool = True) -> float:
    """Highest whole setpoint rate (Hz) whose load stays at or under `limit`: the load is
    linear in the rate, load(r) = r * T_setpoint + L_cyclic."""
    cyclic = load_at(uses, 0.0, worst)
    per_hz = load_at(uses, 1.0, worst) - cyclic
    if cyclic >= limit or per_hz <= 0.0:
        return 0.0
    return float(math.floor((limit - cyclic) / per_hz))


def analyse(dbc: Path, rates: Sequence[float] = RATES_HZ) -> dict[str, object]:
    protocol = Protocol(dbc)
    result: dict[str, object] = {
        "dbc": str(dbc),
        "nominal_bps": NOMINAL_BPS,
        "data_bps": DATA_BPS,
        "limit": LOAD_LIMIT,
    }
    for mode, decomp, profile in (
        ("status", False, "verification"),
        ("status_decomp", True, "verification"),
        ("compact", False, "compact"),
    ):
        uses = protocol_frames(protocol, decomp, profile)
        result[mode] = {
            "frames": [
                {
                    "name": u.name,
                    "id": u.frame_id,
                    "bytes": u.length,
                    "per_setpoint": u.per_setpoint,
                    "period_s": u.period_s,
                    "best": asdict(u.best),
                    "worst": asdict(u.worst),
                    "best_us": u.best.seconds() * 1e6,
                    "worst_us": u.worst.seconds() * 1e6,
                }
                for u in uses
            ],
            "per_setpoint_us": {
                "best": (load_at(uses, 1.0, False) - load_at(uses, 0.0, False)) * 1e6,
                "worst": (load_at(uses, 1.0, True) - load_at(uses, 0.0, True)) * 1e6,
            },
            "cyclic_load": {
                "best": load_at(uses, 0.0, False),
                "worst": load_at(uses, 0.0, True),
            },
            "loads": [
                {
                    "rate_hz": r,
                    "best": load_at(uses, r, False),
                    "worst": load_at(uses, r, True),
                }
                for r in rates
            ],
            "max_rate_hz": {
                "best": max_rate(uses, worst=False),
                "worst": max_rate(uses),
            },
        }
    goal: dict[str, object] = {"rate_hz": GOAL_RATE_HZ, "limit": LOAD_LIMIT}
    for mode in ("status", "compact"):
        uses = protocol_frames(protocol, False, "compact" if mode == "compact" else "verification")
        load = load_at(uses, GOAL_RATE_HZ)
        goal[mode] = {"load_worst": load, "met": load <= LOAD_LIMIT}
    result["goal"] = goal
    return result


COST_QUANTITIES: Final = ("q", "qd", "qdd", "tau")


def quantisation_cost(
    dbc: Path, library: Path, machines: Sequence[Path], rate_hz: float = GOAL_RATE_HZ
) -> dict[str, object]:
    """Per machine and trajectory: the compact setpoint's cost against the ideal trajectory
    (see the module docstring), and the worst over the trajectories."""
    import numpy as np  # noqa: PLC0415 (only this part needs numpy and the reference)

    from pm3r_hil.can.protocol import ProtocolError  # noqa: PLC0415
    from pm3r_hil.model.reference import Reference, Setpoint  # noqa: PLC0415
    from pm3r_hil.run.planning import compact_stream  # noqa: PLC0415

    protocol = Protocol(dbc)
    ref = Reference(library)
    out: dict[str, object] = {"rate_hz": rate_hz, "machines": {}}
    machines_doc: dict[str, object] = {}
    for path in machines:
        params = ref.load_params(path)
        per_traj: dict[str, dict[str, float]] = {}
        for name, _ in ref.trajectory_names():
            with ref.trajectory(name) as traj:
                n = math.floor(traj.duration * rate_hz) + 1
                us = [round(k * 1e6 / rate_hz) for k in range(n)]
                ideal = ref.expected(params, traj, [u / 1e6 for u in us])
            sps = [Setpoint(ideal.phi[k], ideal.dphi[k], ideal.ddphi[k]) for k in range(n)]
            try:
                _, dec = compact_stream(protocol, params.limits.dddphi_max, us, sps)
            except ProtocolError as exc:
                n = int(exc.args[1]) if len(exc.args) > 1 else 0
                _, dec = compact_stream(protocol, params.limits.dddphi_max, us[:n], sps[:n])
            got = ref.expected_at_setpoints(
                params,
                [u / 1e6 for u in us[:n]],
                phi=dec["phi"],
                dphi=dec["dphi"],
                ddphi=dec["ddphi"],
                dddphi=dec["dddphi"],
            )
            bad = np.flatnonzero((ideal.guard[:n] != 0) | (got.guard != 0))
            rows = np.arange(int(bad[0]) if bad.size else n)
            if rows.size < 2:
                continue
            doc: dict[str, float] = {"samples": float(rows.size)}
            for q in COST_QUANTITIES:
                a, b = getattr(ideal, q)[rows], getattr(got, q)[rows]
                base = a - a[0] if q == "q" else a
                peak = float(np.max(np.abs(base)))
                worst = float(np.max(np.abs(b - a)))
                doc[f"{q}_worst"] = worst
                doc[f"{q}_share"] = worst / peak if peak > 0.0 else 0.0
            per_traj[name] = doc
        shares = {
            q: max((d[f"{q}_share"] for d in per_traj.values()), default=0.0)
            for q in COST_QUANTITIES
        }
        machines_doc[path.name] = {"trajectories": per_traj, "worst_share": shares}
    out["machines"] = machines_doc
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--dbc", type=Path, default=DEFAULT_DBC)
    ap.add_argument("--json", type=Path, default=None, help="write the analysis here")
    ap.add_argument(
        "--ref",
        nargs="+",
        metavar=("LIB", "PARAMS"),
        default=None,
        help="also the compact profile's quantisation cost: the reference library, machines",
    )
    args = ap.parse_args(argv)
    try:
        res = analyse(args.dbc)
        if args.ref:
            lib, *machines = (Path(p) for p in args.ref)
            res["quantisation"] = quantisation_cost(args.dbc, lib, machines)
    except (OSError, ValueError) as exc:
        print(f"bench_canload: {exc}", file=sys.stderr)
        return 1
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    for mode, title in (
        ("status", "verification profile"),
        ("compact", "compact profile"),
    ):
        status = res[mode]
        assert isinstance(status, dict)
        print(title)
        for row in status["loads"]:
            print(
                f"{row['rate_hz']:>7.0f} Hz: load {100 * row['best']:5.1f}% .. "
                f"{100 * row['worst']:5.1f}% (payload stuffing none .. worst case)"
            )
        print(f"highest rate under {100 * LOAD_LIMIT:.0f}%: {status['max_rate_hz']}")
    goal = res["goal"]
    assert isinstance(goal, dict)
    for mode in ("status", "compact"):
        g = goal[mode]
        print(
            f"goal, three drives at {goal['rate_hz']:.0f} Hz under {100 * LOAD_LIMIT:.0f}%: "
            f"{'compact' if mode == 'compact' else 'verification'} "
            f"{100 * g['load_worst']:.1f}% ({'met' if g['met'] else 'not met'})"
        )
    cost = res.get("quantisation")
    if isinstance(cost, dict):
        for machine, doc in cost["machines"].items():
            w = doc["worst_share"]
            shares = ", ".join(f"{q} {w[q]:.2e}" for q in COST_QUANTITIES)
            print(f"compact setpoint vs ideal, {machine}: worst share of peak {shares}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
