"""Writes the seed corpora of tests/fuzz/corpus/<target>/ (committed; rerun after a change of a
harness's input format, see the head comment of each tests/fuzz/fuzz_<target>.c).

drive: ENABLE, a coning stream, a wrench, a Decomp, DISABLE, a watchdog hole and CLEAR_FAULT,
for each variant and timing mode; core: the coning's setpoints, with and without a wrench, on
the default machine and on changed ones; params: the machines of host/params/; trajectory: a
coning file in LF and CRLF line ends.
"""

from __future__ import annotations

import json
import math
import shutil
import struct
from pathlib import Path

TOP = Path(__file__).resolve().parents[2]
OUT = TOP / "tests" / "fuzz" / "corpus"
MACHINE = json.loads((TOP / "host" / "params" / "default.json").read_text())
LIMITS = MACHINE["limits"]
A, W = 0.15, 2.0 * math.pi


def coning(t: float) -> list[list[float]]:
    s, c = math.sin(W * t), math.cos(W * t)
    return [
        [A * s, A * c, 0.0],
        [A * W * c, -A * W * s, 0.0],
        [-A * W * W * s, -A * W * W * c, 0.0],
        [-A * W**3 * c, A * W**3 * s, 0.0],
    ]


def scaled(v: float, limit: float) -> bytes:
    """The harnesses' two-byte scaled value: limit * n / 32767."""
    return struct.pack("<h", max(-32767, min(32767, round(v / limit * 32767))))


LIMIT_OF = [LIMITS["phi_max"], LIMITS["dphi_max"], LIMITS["ddphi_max"], LIMITS["dddphi_max"]]


def drive_setpoint(t: float, dt_ms: int) -> bytes:
    # op 0, flags 3 (dt in ms, scaled values), dt
    out = bytes([0, 3, dt_ms])
    for q, row in enumerate(coning(t)):
        out += b"".join(scaled(v, LIMIT_OF[q]) for v in row)
    return out


def drive_command(cmd: int, mode: int = 1, decomp: int = 0, token: int = 1) -> bytes:
    return bytes([1, cmd, mode, decomp, token])


def drive_seeds() -> dict[str, bytes]:
    seeds: dict[str, bytes] = {}
    for variant in (0, 1):
        for realtime in (0, 1):
            head = variant | realtime << 1
            ticks = bytes([3, 9]) if realtime else b""  # ten 100 us cycles a 1 ms setpoint
            # Real time: one setpoint ahead of the drive's clock, as a host streams.
            stream = drive_setpoint(0.0, 1) if realtime else b""
            stream += b"".join(
                drive_setpoint(k * 1e-3, 0 if k == 0 and not realtime else 1) + ticks
                for k in range(1 if realtime else 0, 12)
            )
            wrench = bytes([2, 0]) + b"".join(scaled(v, 1.0) for v in [0.01, 0.0, -0.02] * 3)
            name = f"{'q31' if variant else 'f32'}_{'realtime' if realtime else 'lockstep'}"
            seeds[f"{name}_stream"] = (
                bytes([head])
                + drive_command(1)
                + stream
                + wrench
                + drive_command(5)
                + drive_setpoint(0.012, 1)
                + ticks
                + drive_command(2)
            )
            # A hole of 200 ms in the stream: the watchdog faults; then CLEAR_FAULT and ENABLE.
            seeds[f"{name}_watchdog"] = (
                bytes([head])
                + drive_command(1)
                + drive_setpoint(0.0, 1)
                + bytes([0, 3, 200])
                + b"\0" * 24
                + (bytes([3, 63]) if realtime else b"")
                + drive_command(3)
                + drive_command(1)
            )
    # Decomp streaming in POSITION mode, node 2, through pm3r_drive_poll (opcode bit 3).
    seeds["f32_node2_position_decomp"] = (
        bytes([0x04 | 0x10])
        + bytes([1 | 8, 4, 0, 1, 7])
        + bytes([1 | 8, 1, 0, 1, 8])
        + b"".join(drive_setpoint(k * 1e-3, 1) for k in range(4))
    )
    # Frames the drive must ignore or refuse: unknown and extended IDs, wrong lengths, other nodes.
    seeds["bad_frames"] = (
        bytes([0])
        + bytes([4]) + struct.pack("<I", 0x555) + bytes([1, 8]) + b"\x11" * 8
        + bytes([4]) + struct.pack("<I", 0x80) + bytes([5, 64]) + b"\x22" * 64
        + bytes([4]) + struct.pack("<I", 0x80) + bytes([1, 63]) + b"\x33" * 63
        + bytes([4]) + struct.pack("<I", 0x21) + bytes([0, 200])
        + bytes([5]) + b"\xff" * 64
        + bytes([6, 0x12, 1, 8]) + b"\x01" * 8
        + bytes([6, 0x24, 1, 32]) + b"\x02" * 32
    )  # fmt: skip
    return seeds


def core_setpoint(t: float, op: int, wrench: list[float] | None) -> bytes:
    out = bytes([op])
    for q, row in enumerate(coning(t)):
        out += b"".join(scaled(v, LIMIT_OF[q]) for v in row)
    if wrench is not None:
        lim = [LIMITS["force_max"], LIMITS["point_max"], LIMITS["moment_max"]]
        for i in range(3):
            out += (
                scaled(wrench[i], lim[0])
                + scaled(wrench[3 + i], lim[1])
                + scaled(wrench[6 + i], lim[2])
            )
    return out


def core_seeds() -> dict[str, bytes]:
    seeds: dict[str, bytes] = {}
    wrench = [20.0, -10.0, 50.0, 0.05, 0.0, 0.02, 1.0, -2.0, 0.5]
    for variant in (0, 1):
        v = "q31" if variant else "f32"
        calls = b"".join(core_setpoint(k * 0.05, 0, None) for k in range(8))
        seeds[f"{v}_coning"] = bytes([variant]) + calls
        calls = b"".join(core_setpoint(k * 0.05, 2, wrench) for k in range(8))
        seeds[f"{v}_coning_wrench"] = bytes([variant]) + calls
        # Gravity along +x, leads doubled, strut masses twice: a changed machine.
        tweaks = bytes([127, 0, 0]) + bytes([4, 4, 4]) + bytes([112, 112, 112])
        calls = b"".join(core_setpoint(k * 0.05, 2, wrench) for k in range(4))
        seeds[f"{v}_tilted_machine"] = bytes([variant | 0x0E]) + tweaks + calls
        # Raw values: NaN, infinities and int32 extremes.
        raw = bytes([1]) + struct.pack(
            "<12I", *([0x7FC00000] * 6 + [0x7F800000] * 3 + [0x80000000] * 3)
        )
        seeds[f"{v}_raw"] = bytes([variant]) + raw
    return seeds


def trajectory_seeds() -> dict[str, bytes]:
    head = ",".join(["t"] + [f"{d}phi_{a}" for d in ("", "d", "dd", "ddd") for a in "xyz"])
    rows = [head]
    for k in range(6):
        t = k * 0.1
        rows.append(",".join([f"{t:.3f}"] + [f"{v:.9g}" for row in coning(t) for v in row]))
    lf = "\n".join(rows) + "\n"
    return {
        "coning_lf.csv": lf.encode(),
        "coning_crlf.csv": lf.replace("\n", "\r\n").encode(),
        "short.csv": ("\n".join(rows[:3]) + "\n").encode(),
        # As spreadsheets and other systems write them (docs/input.md): accepted ...
        "bom_crlf.csv": b"\xef\xbb\xbf" + lf.replace("\n", "\r\n").encode(),
        "cr_blank.csv": (lf.replace("\n", "\r") + "\r\r").encode(),
        # ... and refused: semicolons with decimal commas.
        "semicolon.csv": lf.replace(",", ";").replace(".", ",").encode(),
    }


def params_seeds() -> dict[str, bytes]:
    seeds = {p.name: p.read_bytes() for p in sorted((TOP / "host" / "params").glob("*.json"))}
    default = seeds["default.json"].decode()
    # A key twice (refused), and the same machine with a BOM and CRLF (accepted).
    seeds["duplicate_key.json"] = default.replace('"mass": ', '"mass": 1.0, "mass": ', 1).encode()
    seeds["bom_crlf.json"] = b"\xef\xbb\xbf" + default.replace("\n", "\r\n").encode()
    return seeds


def plant_seeds() -> dict[str, bytes]:
    """fuzz_plant.c's input: header (bit 0 real time), the start cycle, operations."""
    seeds = {}
    for mode, name in ((0, "lockstep"), (1, "realtime")):
        head = bytes([mode]) + struct.pack("<I", 7)
        # Three drives' torques for cycle 7 (tau = 0.5 * 128 N*m scaled), the next cycle, a
        # duplicate, one from the future, a query, an encoder frame round trip.
        ops = b"".join(bytes([1, n, 0, 0]) + struct.pack("<h", 16384) for n in range(3))
        ops += bytes([2]) + bytes([1, 0, 1, 0]) + struct.pack("<h", -100) * 2
        ops += bytes([1, 1, 5, 6]) + struct.pack("<h", 1000) + bytes([4, 2])
        ops += bytes([3]) + struct.pack("<iiiII", 1, -2, 3, 8, 800)
        # A raw PlantTorque_1 (ID 513) of the wrong length, and an extended-ID one.
        ops += bytes([0]) + struct.pack("<I", 513) + bytes([1, 11]) + bytes(11)
        ops += bytes([0]) + struct.pack("<I", 513) + bytes([3, 12]) + bytes(12)
        seeds[f"{name}.bin"] = head + ops
    return seeds


def main() -> None:
    sets = {
        "drive": drive_seeds(),
        "core": core_seeds(),
        "params": params_seeds(),
        "trajectory": trajectory_seeds(),
        "plant": plant_seeds(),
    }
    for target, seeds in sets.items():
        d = OUT / target
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        for name, data in seeds.items():
            (d / name).write_bytes(data)
        print(f"{d.relative_to(TOP)}: {len(seeds)} seeds")


if __name__ == "__main__":
    main()
