"""CAN FD bit counting of tools/bench_canload.py against frames counted by hand.

Every expected number below is counted in the comments from ISO 11898-1:2015's frame layout
(base format, FD, bit-rate switch): never taken from the code's output.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from pm3r_hil.can.protocol import Protocol

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))

import bench_canload as cl


def test_command_frame_counted_by_hand() -> None:
    """Command_1: identifier 0x021, 8 bytes 01 00 00 00 00 00 00 00.

    Arbitration header, 0 dominant:
      SOF 0 | ID 0x021 = 0 0 0 0 0 1 0 0 0 0 1 | RRS 0 | IDE 0 | FDF 1 | res 0 | BRS 1
      SOF and the first four ID bits are five 0s: one stuff bit (1) after the fourth ID bit.
      Then 0 1 0000 1 00 1 0 1: no run reaches five. Nominal stuff bits: 1.
    ESI 0, DLC 8 = 1 0 0 0: ends with a run of three 0s, no stuff bit.
    Data 0x01 = 0000 0001: two more 0s make five (stuff 1 after data bit 2); data bits 3-7 are
      five 0s after that 1 (stuff 1 after data bit 7); data bit 8 is 1.
    Seven 0x00 bytes, 56 0s after a 1: a stuff bit after every fifth 0, 11 of them (the 11th
      after the 55th 0, followed by the 56th). Data-phase stuff bits: 2 + 11 = 13.
    Nominal bits: 17 header + 1 stuff + 13 (CRC delimiter, ACK slot, ACK delimiter, EOF 7,
      intermission 3) = 31.
    Data bits: ESI 1 + DLC 4 + 64 data + 13 stuff + stuff count 4 + CRC 17 + fixed stuff bits 6
      (one before the stuff count, one after each 4 of its 21 bits: after bits 4, 8, 12, 16,
      20) = 109.
    Time at 1 and 5 Mbit/s: 31 us + 109 / 5 us = 52.8 us."""
    bits = cl.frame_bits_exact(0x021, bytes([0x01, 0, 0, 0, 0, 0, 0, 0]))
    assert bits.stuff_nominal == 1
    assert bits.stuff_data == 13
    assert bits.fixed_stuff == 6
    assert bits.nominal == 31
    assert bits.data == 109
    assert bits.seconds() == pytest.approx(52.8e-6, rel=1e-12)


def test_worst_case_payload_reaches_the_bound() -> None:
    """Command_1 again, 8 bytes. After DLC 1000 the run is three 0s, so the first stuff bit can
    come after 2 data bits and then one every 4: at most 1 + floor((64 - 2) / 4) = 16.
    0x3C repeated, 0011 1100 0011 1100 ..., reaches it: 00 (with the run of three: stuff 1),
    then 1111 (four 1s after the stuff 1: stuff 0), 0000 (stuff 1), ... 15 groups of 4 after
    the first 2 bits, 2 bits left over: 1 + 15 = 16 stuff bits. With no stuff bit at all in the
    data (the best case) the data phase is 109 - 13 = 96 bits."""
    best, worst = cl.frame_bits_bounds(0x021, 8)
    assert worst.stuff_data == 16
    assert cl.frame_bits_exact(0x021, bytes([0x3C] * 8)).stuff_data == 16
    assert best.stuff_data == 0
    assert best.data == 96
    assert worst.data == 96 + 16


def test_setpoint_header_and_long_crc() -> None:
    """Setpoint: identifier 0x080 = 000 1000 0000, 64 bytes.
    Header: SOF 0, ID 0 0 0 (four 0s), 1, then seven 0s (stuff 1 after the fifth), two more 0s,
    RRS 0, IDE 0 (four 0s after the stuff bit), FDF 1, res 0, BRS 1: 1 nominal stuff bit.
    ESI 0, DLC 15 = 1111: four 1s, no stuff bit; a 64-byte frame uses the 21-bit CRC and 7 fixed
    stuff bits (after bits 4, 8, ..., 24 of the 25-bit stuff count + CRC, and one before).
    Best data phase: 1 + 4 + 512 + 4 + 21 + 7 = 549 bits. Worst: the run of four 1s lets the
    first stuff bit come after 1 data bit, then every 4: 1 + floor(511 / 4) = 128 more."""
    best, worst = cl.frame_bits_bounds(0x080, 64)
    assert best.stuff_nominal == 1
    assert best.nominal == 31
    assert best.fixed_stuff == 7
    assert best.data == 549
    assert worst.data == 549 + 128


def test_lengths_and_dlc() -> None:
    # ISO 11898-1 DLC codes 9..15 stand for 12, 16, 20, 24, 32, 48, 64 bytes
    assert [cl.dlc_of(n) for n in (0, 8, 12, 16, 20, 24, 32, 48, 64)] == [
        0,
        8,
        9,
        10,
        11,
        12,
        13,
        14,
        15,
    ]
    for bad in (9, 13, 65, -1):
        with pytest.raises(ValueError, match="not a CAN FD data length"):
            cl.dlc_of(bad)
    with pytest.raises(ValueError, match="11-bit"):
        cl.header(0x800)
    assert cl.crc_bits(16) == 17
    assert cl.crc_bits(20) == 21


def test_load_is_linear_and_the_rate_solves_it() -> None:
    """load(r) = r T + L: the highest whole rate at 70% has load <= 0.7 and the next one above."""
    uses = cl.protocol_frames(Protocol(cl.DEFAULT_DBC))
    for worst in (False, True):
        r = cl.max_rate(uses, worst=worst)
        assert r > 0
        assert cl.load_at(uses, r, worst) <= cl.LOAD_LIMIT
        assert cl.load_at(uses, r + 1, worst) > cl.LOAD_LIMIT
    # per setpoint: one 64-byte Setpoint and three 48-byte Status frames, by hand from their
    # best-case bit counts: Setpoint 31 + 549/5 = 140.8 us; Status (0x101..0x103, each with
    # one nominal stuff bit and 21-bit CRC) 31 + (1 + 4 + 384 + 4 + 21 + 7)/5 = 115.2 us
    t1 = cl.load_at(uses, 1.0, worst=False) - cl.load_at(uses, 0.0, worst=False)
    assert t1 == pytest.approx((140.8 + 3 * 115.2) * 1e-6, rel=1e-12)


def test_compact_profile_counted_by_hand() -> None:
    """The compact profile: SetpointCompact (0x082, 24 bytes) and Compact_1..3 (0x131..0x133,
    12 bytes) per setpoint.

    SetpointCompact header: SOF 0, ID 000 1000 0010: SOF and three 0s (four), 1, five 0s
    (stuff 1 after the fifth), 1, 0, RRS 0, IDE 0, FDF 1, res 0, BRS 1: 1 nominal stuff bit,
    31 nominal bits. ESI 0, DLC 12 = 1100; 24 bytes: 21-bit CRC, 7 fixed stuff bits. Best data
    phase 1 + 4 + 192 + 4 + 21 + 7 = 229 bits: 31 + 229 / 5 = 76.8 us. Worst: DLC ends in two
    0s, so the first stuff bit can come after 3 data bits, then every 4: 1 + (192 - 3) // 4 =
    48 more: 31 + 277 / 5 = 86.4 us.
    Compact_1, ID 001 0011 0001: runs of at most three (SOF and 00, then 1, 00, 11, 000, 1, RRS
    and IDE 00, 1, 0, 1): no stuff bit, 30 nominal bits; Compact_2 (...0010) and Compact_3
    (...0011) likewise. DLC 9 = 1001, 12 bytes: 17-bit CRC, 6 fixed stuff bits. Best data
    phase 1 + 4 + 96 + 4 + 17 + 6 = 128 bits: 30 + 25.6 = 55.6 us; worst, DLC ending in one 1:
    1 + (96 - 4) // 4 = 24 more, 30 + 152 / 5 = 60.4 us.
    Per setpoint: best 76.8 + 3 x 55.6 = 243.6 us, worst 86.4 + 3 x 60.4 = 267.6 us, so at
    2.5 kHz the worst case is 66.9% plus the heartbeats (3 x 32 bytes each 100 ms, about
    0.3%): under 70%, the goal."""
    uses = cl.protocol_frames(Protocol(cl.DEFAULT_DBC), profile="compact")
    names = sorted(u.name for u in uses if u.per_setpoint)
    assert names == ["Compact_1", "Compact_2", "Compact_3", "SetpointCompact"]
    best, worst = cl.frame_bits_bounds(0x082, 24)
    assert (best.nominal, best.data, worst.data) == (31, 229, 277)
    for ident in (0x131, 0x132, 0x133):
        best, worst = cl.frame_bits_bounds(ident, 12)
        assert (best.nominal, best.data, worst.data) == (30, 128, 152)
    t_best = cl.load_at(uses, 1.0, worst=False) - cl.load_at(uses, 0.0, worst=False)
    t_worst = cl.load_at(uses, 1.0) - cl.load_at(uses, 0.0)
    assert t_best == pytest.approx(243.6e-6, rel=1e-12)
    assert t_worst == pytest.approx(267.6e-6, rel=1e-12)
    assert cl.load_at(uses, 0.0) == pytest.approx(0.003, abs=0.0005)
    assert cl.load_at(uses, 2500.0) <= cl.LOAD_LIMIT
    assert cl.load_at(uses, 2500.0) == pytest.approx(2500.0 * 267.6e-6 + cl.load_at(uses, 0.0))
    with pytest.raises(ValueError, match="profile"):
        cl.protocol_frames(Protocol(cl.DEFAULT_DBC), profile="fast")
