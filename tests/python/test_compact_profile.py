"""The compact profile on the bridge's side: SetpointCompact as a drive decodes it, the reference
at the decoded setpoints, and the checker's rules for Compact_N (firmware/protocol/pm3r.dbc,
docs/protocol.md "Profiles").

Expected values are derived by hand from the DBC's rules (the frame's LSBs, the unwrapping, the
difference quotient of ddphi) or come from the reference model at setpoints decoded here from
the raw integers, never from the code under test.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pm3r_hil.can.protocol import (
    CompactDecoder,
    DecodedSetpoint,
    Profile,
    Protocol,
    ProtocolError,
    Variant,
    unwrap_theta,
)
from pm3r_hil.check.checker import THETA_WRAP, TOLERANCES, compact_allowance
from pm3r_hil.model.reference import Reference, Setpoint, default_library_path
from pm3r_hil.run.planning import make_plan
from pm3r_hil.run.records import RunConfig

LIB = default_library_path()
MACHINES = Path(__file__).resolve().parents[2] / "host" / "params"
PHI_LSB = 2.0**-23  # rad
DPHI_LSB = 2.0**-11  # rad/s
DDPHI_LSB = 2.0**-7  # rad/s^2
JERK_LSB = 2.0**-17  # rad/s^3, the Setpoint's


@pytest.fixture(scope="module")
def protocol() -> Protocol:
    return Protocol()


def _sp(phi: float = 0.0, dphi: float = 0.0, ddphi: float = 0.0) -> Setpoint:
    """A setpoint with these x components; y and z distinct multiples of the same LSBs."""
    return Setpoint(
        (phi, -3 * PHI_LSB, 5 * PHI_LSB),
        (dphi, 7 * DPHI_LSB, -9 * DPHI_LSB),
        (ddphi, 11 * DDPHI_LSB, -13 * DDPHI_LSB),
    )


def _take(
    dec: CompactDecoder, protocol: Protocol, seq: int, t_us: int, sp: Setpoint
) -> DecodedSetpoint | None:
    frame = protocol.setpoint_compact_frame(seq, t_us, sp)
    assert len(frame.data) == 24
    return dec.take(bytes(frame.data))


def test_the_frame_is_24_bytes_at_its_own_lsbs(protocol: Protocol) -> None:
    """Values at the frame's LSBs come back exactly; a value between two LSBs comes back within
    half of one; seq and time are cut to 8 and 16 bits; a value beyond its range is refused."""
    dec = protocol.compact_decoder(1e4)
    got = _take(dec, protocol, 0x1234, 0x0001_2345, _sp(0.25 + PHI_LSB, -3.5, 100.0 + DDPHI_LSB))
    assert got is not None
    assert got.seq == 0x34  # the first of a stream: the low 8 bits, high 0
    assert got.time_us == 0x2345  # nearest the clock (0) with the low 16 bits
    assert got.phi == (0.25 + PHI_LSB, -3 * PHI_LSB, 5 * PHI_LSB)
    assert got.dphi == (-3.5, 7 * DPHI_LSB, -9 * DPHI_LSB)
    assert got.ddphi == (100.0 + DDPHI_LSB, 11 * DDPHI_LSB, -13 * DDPHI_LSB)
    assert got.dddphi == (0.0, 0.0, 0.0)  # nothing to take a quotient from yet
    dec = protocol.compact_decoder(1e4)
    got = _take(dec, protocol, 0, 0, _sp(0.1, 1.0 + 0.3 * DPHI_LSB, -0.7 * DDPHI_LSB))
    assert got is not None
    assert abs(got.phi[0] - 0.1) <= PHI_LSB / 2
    assert got.dphi[0] == 1.0
    assert got.ddphi[0] == -DDPHI_LSB
    for bad in (_sp(phi=0.5 + PHI_LSB), _sp(dphi=10.001), _sp(ddphi=-200.01)):
        with pytest.raises(ProtocolError):
            protocol.setpoint_compact_frame(1, 400, bad)


def test_seq_and_time_unwrap_as_the_drive_does(protocol: Protocol) -> None:
    """Steps of 400 us and one seq each across both wraps (seq 255 -> 256, time 65200 ->
    65600); a repeat, a step back and a step of 2^15 us are refused and change nothing; a step
    of 2^15 - 1 us is taken; a new stream starts at the time nearest the clock."""
    dec = protocol.compact_decoder(1e4, clock_us=99000)  # the first at 100000 us, nearest
    for k in range(250, 260):
        got = _take(dec, protocol, k, 400 * k, _sp())
        assert got is not None
        assert (got.seq, got.time_us) == (k, 400 * k)
    newest = dec.newest
    for t in (400 * 259, 400 * 259 - 1, 400 * 259 + 32768):
        assert _take(dec, protocol, 260, t, _sp()) is None
        assert dec.newest is newest
    got = _take(dec, protocol, 262, 400 * 259 + 32767, _sp())
    assert got is not None
    assert (got.seq, got.time_us) == (262, 400 * 259 + 32767)  # a seq gap of one
    # A new stream with the clock at 40000 us: low bits 1000 -> 66536 (26536 ahead, not
    # 39000 behind), 20000 -> 20000, 60000 -> 60000.
    for low, want in ((1000, 66536), (20000, 20000), (60000, 60000)):
        dec.restart(40000)
        got = _take(dec, protocol, 7, low, _sp())
        assert got is not None
        assert (got.seq, got.time_us) == (7, want)


def test_dddphi_is_the_difference_quotient_of_ddphi(protocol: Protocol) -> None:
    """ddphi from 1.0 to 1.5 rad/s^2 in 400 us: 1250 rad/s^3 exactly; -1 LSB in 3 us: 2^-7 /
    3e-6 = 2604.1666 rad/s^3, 341333333.33 in 2^-17, rounded 341333333; a step of 100 rad/s^2
    in 400 us (250000 rad/s^3) clamped to the machine's limit, here 5000 rad/s^3, and on a
    machine with a limit past the Setpoint's range to that range (1e4)."""
    dec = protocol.compact_decoder(5000.0)
    assert _take(dec, protocol, 0, 0, _sp(ddphi=1.0)) is not None
    got = _take(dec, protocol, 1, 400, _sp(ddphi=1.5))
    assert got is not None
    assert got.dddphi[0] == 1250.0
    assert got.dddphi[1:] == (0.0, 0.0)  # y and z did not move
    got = _take(dec, protocol, 2, 403, _sp(ddphi=1.5 - DDPHI_LSB))
    assert got is not None
    assert got.dddphi[0] == -341333333 * JERK_LSB
    got = _take(dec, protocol, 3, 803, _sp(ddphi=101.5 - DDPHI_LSB))
    assert got is not None
    assert got.dddphi[0] == 5000.0
    wide = protocol.compact_decoder(2e4)
    assert _take(wide, protocol, 0, 0, _sp(ddphi=-50.0)) is not None
    got = _take(wide, protocol, 1, 400, _sp(ddphi=-150.0))
    assert got is not None
    assert got.dddphi[0] == -1e4


def test_the_quotient_rounds_to_nearest(protocol: Protocol) -> None:
    """The quotient in 2^-17 rad/s^3 is d 2^16 5^6 / h for d LSBs over h us: one LSB over
    2048 us is 500000 exactly; one over 6 us 170666666.67, rounded up; one over 3 us
    341333333.33, rounded down. (A half would need h to carry 2^17, past the 2^15 us a step
    may take, so only these roundings are reachable.)"""
    dec = protocol.compact_decoder(1e4)
    assert _take(dec, protocol, 0, 0, _sp(ddphi=0.0)) is not None
    got = _take(dec, protocol, 1, 2048, _sp(ddphi=DDPHI_LSB))
    assert got is not None
    assert got.dddphi[0] == 500000 * JERK_LSB
    got = _take(dec, protocol, 2, 2054, _sp(ddphi=2 * DDPHI_LSB))
    assert got is not None
    assert got.dddphi[0] == 170666667 * JERK_LSB  # 170666666.67 up
    got = _take(dec, protocol, 3, 2057, _sp(ddphi=3 * DDPHI_LSB))
    assert got is not None
    assert got.dddphi[0] == 341333333 * JERK_LSB  # 341333333.33 down


def test_theta_unwraps_against_the_previous_answer() -> None:
    """Compact_N's theta_cmd is the angle modulo 16 rad: the unwrapped one is the nearest to
    the previous answer's."""
    assert THETA_WRAP == 16.0
    assert unwrap_theta(-7.9, 7.9) == pytest.approx(8.1)
    assert unwrap_theta(7.9, -7.9) == pytest.approx(-8.1)
    got = unwrap_theta(((1001.25 + 8.0) % 16.0) - 8.0, 1001.0)
    assert got == pytest.approx(1001.25, abs=1e-9)
    assert unwrap_theta(3.0, 0.0) == 3.0


def test_the_allowance_is_half_an_lsb_of_the_compact_field(protocol: Protocol) -> None:
    """Half an LSB of theta_cmd (2^-20 rad) and omega_cmd (2^-7 rad/s) through lead / 2 pi,
    and of tau (2^-19 N*m)."""
    lsb = protocol.compact_lsb()
    assert lsb == {"theta_cmd": 2.0**-20, "omega_cmd": 2.0**-7, "tau": 2.0**-19}
    got = compact_allowance(lsb, 0.005)
    per_rad = 0.005 / (2.0 * math.pi)
    assert got["q"] == pytest.approx(2.0**-21 * per_rad, rel=1e-15)
    assert got["qd"] == pytest.approx(2.0**-8 * per_rad, rel=1e-15)
    assert got["tau"] == 2.0**-20
    assert got["qdd"] == 0.0


@pytest.mark.skipif(not LIB.is_file(), reason=f"{LIB} not built (run via make)")
@pytest.mark.parametrize("machine", ["default.json", "asymmetric.json"])
def test_the_plan_expects_the_reference_at_the_decoded_setpoints(
    protocol: Protocol, machine: str
) -> None:
    """make_plan in the compact profile at 2.5 kHz: every expected value is the reference at
    the setpoint decoded here from the frame's raw integers (x the frame's LSBs), which is
    not the ideal trajectory's: there qd and tau move by more than the float tolerances."""
    ref = Reference(LIB)
    params = ref.load_params(MACHINES / machine)
    cfg = RunConfig(
        trajectory="coning",
        params=MACHINES / machine,
        rate_hz=2500.0,
        duration_s=0.02,
        profile=Profile.COMPACT,
        full_status_every=10,
    )
    plan, expected = make_plan(ref, params, protocol, cfg)
    assert len(plan.frames) == 51
    assert all(f.arbitration_id == 0x082 and len(f.data) == 24 for f in plan.frames)
    msg = protocol.setpoint_compact
    ideal_qd = ideal_tau = 0.0
    with ref.trajectory("coning") as traj:
        for k in (0, 1, 17, 50):
            decoded = msg.decode(bytes(plan.frames[k].data), scaling=False)
            assert isinstance(decoded, dict)
            raw = {n: int(v) for n, v in decoded.items() if isinstance(v, int)}
            assert raw["seq"] == k & 0xFF
            assert raw["time_us"] == (400 * k) & 0xFFFF
            sp = Setpoint(
                [raw[f"phi_{a}"] * PHI_LSB for a in "xyz"],
                [raw[f"dphi_{a}"] * DPHI_LSB for a in "xyz"],
                [raw[f"ddphi_{a}"] * DDPHI_LSB for a in "xyz"],
            )
            ev = ref.evaluate(params, sp)
            for name in ("q", "qd", "qdd", "tau"):
                assert np.array_equal(getattr(expected, name)[k], getattr(ev, name)), (k, name)
            ideal = ref.evaluate(params, traj.sample(400 * k / 1e6))
            ideal_qd = max(ideal_qd, float(np.max(np.abs(ideal.qd - ev.qd))))
            ideal_tau = max(ideal_tau, float(np.max(np.abs(ideal.tau - ev.tau))))
    tol = TOLERANCES[Variant.F32]
    assert ideal_qd > tol.limit("qd", float(np.max(np.abs(expected.qd))))
    assert ideal_tau > tol.limit("tau", float(np.max(np.abs(expected.tau))))
    assert plan.compact_lsb == protocol.compact_lsb()
