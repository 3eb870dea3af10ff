"""The compact profile's unwrap rule in Python over the edge cases that the drive's C must give
too (tests/support/compact_unwrap.txt; tests/unit/test_compact_unwrap.c runs the same file
through the drive library and the generated protocol code): SetpointCompact's 16-bit time (a
stream's first against the drive's clock, the next against the newest, a step <= 0 refused),
its 8-bit seq, and Compact_N's 24-bit theta_cmd. The Python rule is pm3r_hil.can.protocol's
unwrap_low, which CompactDecoder (the bridge's and the drive double's decoding) and wrap_theta /
unwrap_theta (the drive double's Compact frames, the checker's reading of them) use."""

from __future__ import annotations

from pathlib import Path

import pytest

from pm3r_hil.can.protocol import (
    COMPACT_THETA_BITS,
    COMPACT_THETA_LSB,
    CompactDecoder,
    Protocol,
    unwrap_low,
    unwrap_theta,
    wrap_theta,
)
from pm3r_hil.model.reference import Setpoint

VECTORS = Path(__file__).resolve().parents[1] / "support" / "compact_unwrap.txt"
ZERO = Setpoint((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
ARITY = {"first": 2, "next": 2, "seq": 2, "theta": 1}  # the integers before WANT


def cases() -> list[tuple[str, list[int], int | None]]:
    """(kind, integers, want: None for refused) per line of the file."""
    out = []
    for n, line in enumerate(VECTORS.read_text().splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        kind, *rest = words
        assert kind in ARITY and len(rest) == ARITY[kind] + 1, f"{VECTORS.name}:{n}: {line}"
        want = None if rest[-1] == "refused" else int(rest[-1])
        out.append((kind, [int(w) for w in rest[:-1]], want))
    return out


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return Protocol()


def _time(dec: CompactDecoder, protocol: Protocol, seq: int, t_us: int) -> tuple[int, int] | None:
    got = dec.take(bytes(protocol.setpoint_compact_frame(seq, t_us, ZERO).data))
    return None if got is None else (got.seq, got.time_us)


def python_rule(protocol: Protocol, kind: str, a: list[int]) -> int | None:
    """What the Python side makes of one case."""
    if kind == "theta":
        return round(wrap_theta(a[0] * COMPACT_THETA_LSB) / COMPACT_THETA_LSB)
    if kind == "first":
        got = _time(protocol.compact_decoder(1e4, clock_us=a[0]), protocol, 0, a[1])
        return None if got is None else got[1]
    dec = protocol.compact_decoder(1e4, clock_us=a[0] if kind == "next" else 0)
    assert _time(dec, protocol, a[0] if kind == "seq" else 0, a[0] if kind == "next" else 0)
    got = _time(dec, protocol, a[1], a[1] if kind == "next" else 400)
    return None if got is None else got[0] if kind == "seq" else got[1]


def test_the_vectors_cover_the_edges() -> None:
    """The file has each kind, refused steps, and both wraps of the time."""
    got = cases()
    kinds = {k for k, _, _ in got}
    assert kinds == set(ARITY)
    nexts = [(a, w) for k, a, w in got if k == "next"]
    assert any(w is None for _, w in nexts) and any(w is not None for _, w in nexts)
    assert any(w is not None and w < a[0] for a, w in nexts)  # across 2^32
    assert any(k == "first" and w is not None and w > 2**31 for k, _, w in got)


def test_python_rule_gives_the_vectors(protocol: Protocol) -> None:
    wrong = []
    for kind, a, want in cases():
        have = python_rule(protocol, kind, a)
        if have != want:
            wrong.append(f"{kind} {a}: Python {have}, file {want}")
    assert wrong == []


def test_theta_unwraps_back() -> None:
    """The bridge's unwrap undoes the drive's wrap from any angle within 8 rad before it."""
    half = 1 << (COMPACT_THETA_BITS - 1)
    for kind, a, _ in cases():
        if kind != "theta":
            continue
        # near - raw in -(2^23 - 1)..2^23: raw - near within the rule's range.
        for back in (0, 1, half, 1 - half):
            field = wrap_theta(a[0] * COMPACT_THETA_LSB)
            near = (a[0] + back) * COMPACT_THETA_LSB
            assert unwrap_theta(field, near) == a[0] * COMPACT_THETA_LSB, (a, back)
    # The difference is taken in -2^(bits-1)..2^(bits-1) - 1: with 4 bits, -8..7.
    assert [unwrap_low(low, 0, 4) for low in (7, 8, 15, 16)] == [7, -8, -1, 0]
    assert unwrap_low(0, 100, 4) == 96 and unwrap_low(4, 100, 4) == 100 + 0


def test_the_vectors_catch_a_moved_boundary(
    protocol: Protocol, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Can fail: a rule taking the difference in -2^(bits-1) + 1..2^(bits-1) (a step of 2^15 us
    ahead, a theta of 2^23 LSB up) disagrees with the file."""

    def moved(low: int, near: int, bits: int) -> int:
        half = 1 << (bits - 1)
        return near + ((low - near + half - 1) & ((1 << bits) - 1)) - half + 1

    monkeypatch.setattr("pm3r_hil.can.protocol.unwrap_low", moved)
    wrong = [(k, a) for k, a, w in cases() if python_rule(protocol, k, a) != w]
    assert ("next", [100000, 1696]) in wrong and ("theta", [8388608]) in wrong
