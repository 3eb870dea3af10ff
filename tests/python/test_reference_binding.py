"""pm3r_hil.model.reference: the ctypes binding of libpm3r_ref.so, against hand values and pm3r-ref.

The library comes from $PM3R_REF_LIB (`make test-python` sets it) or build/host/ of this tree;
with neither present (outside make, before `make host`) the tests are skipped with that reason.
Hand values are for the default machine (host/params/default.json, README "The default machine"):
h = 0.3 z, a_i = 0.12 n_i, b_i + d_i = 0.12 n_i + 0.05 t_i (t_i = z x n_i), e_i = z, l = 0.25,
lead 0.005 m/rev, slider 1.2 kg, strut 0.6 kg with l_g = l/2, g = 9.81 m/s^2 along -z.
"""

from __future__ import annotations

import ctypes
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from programs import DEFAULT_MACHINE

from pm3r_hil.model.reference import (
    MAP_EXACT,
    MAP_PAPER,
    InputStruct,
    OutputStruct,
    ParamsStruct,
    Reference,
    ReferenceModelError,
    Setpoint,
    default_library_path,
)
from pm3r_hil.model.results import CAUSES, read_results

PARAMS = DEFAULT_MACHINE
REF_CLI = os.environ.get("PM3R_REF_CLI", "")
LIB = default_library_path()

pytestmark = pytest.mark.skipif(
    not os.environ.get("PM3R_REF_LIB") and not LIB.is_file(),
    reason=f"{LIB} not built and PM3R_REF_LIB not set (run via make)",
)


def test_struct_mirrors_match_the_library(ref: Reference) -> None:
    # The constructor refuses a mismatch; here the three sizes are read again one by one, so a
    # mirror that drifted would be named in the failure.
    for name, struct in (
        ("params", ParamsStruct),
        ("input", InputStruct),
        ("output", OutputStruct),
    ):
        assert getattr(ref.lib, f"pm3r_ref_sizeof_{name}")() == ctypes.sizeof(struct), name


def test_params_file_fields_land_in_the_right_places(params: ParamsStruct) -> None:
    # Values of host/params/default.json (docs/model.md), read back through the mirror.
    assert list(params.h) == [0.0, 0.0, 0.30]
    assert list(params.gravity) == [0.0, 0.0, -9.81]
    assert params.platform_mass == 8.0
    assert [params.platform_inertia[k][k] for k in range(3)] == [0.05, 0.05, 0.09]
    for i in range(3):
        chain = params.chain[i]
        assert chain.strut_length == 0.25
        assert chain.lead == 0.005
        assert chain.slider_mass == 1.2
        assert (chain.stroke_min, chain.stroke_max) == (0.0, 0.12)
        assert chain.torque_peak == 3.8
        gamma = math.radians(90.0 + 120.0 * i)
        assert chain.a[0] == pytest.approx(0.12 * math.cos(gamma), abs=1e-15)
        assert chain.a[1] == pytest.approx(0.12 * math.sin(gamma), abs=1e-15)
    assert 0.0 < params.limits.direct_index_min < 1.0


def test_home_pose_by_hand(ref: Reference, params: ParamsStruct) -> None:
    # At phi = 0: s = h + a - b - d = 0.3 z - 0.05 t, e.s = 0.3, s.s = 0.0925, so
    # q = 0.3 - sqrt(0.09 - 0.0925 + 0.0625) = 0.3 - sqrt(0.06) m on every chain.
    home = ref.evaluate(params, Setpoint((0.0, 0.0, 0.0)))
    np.testing.assert_allclose(home.q, 0.3 - math.sqrt(0.06), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(home.qd, 0.0)
    # theta = 2 pi q / lead.
    np.testing.assert_allclose(home.theta, 2 * math.pi * home.q / 0.005, rtol=1e-15)
    # Static: only gravity. The energy balance along the symmetric direction gives
    # tau = g (lead / 2 pi) (m_slider + m_strut (1 - l_g / l)) = 9.81 * 0.005/(2 pi) * 1.5 N*m.
    static = 9.81 * 0.005 / (2 * math.pi) * (1.2 + 0.6 * 0.5)
    np.testing.assert_allclose(home.tau, static, rtol=1e-12)
    np.testing.assert_allclose(home.tau_cause[2], static, rtol=1e-12)  # the gravity part
    assert home.guard == 0


def test_pure_yaw_position_by_hand(ref: Reference, params: ParamsStruct) -> None:
    # Yaw psi alone: s_xy = 0.12 (Rz n - n) - 0.05 t, so
    # |s_xy|^2 = 0.0288 (1 - cos psi) - 0.012 sin psi + 0.0025 and q = 0.3 - sqrt(l^2 - |s_xy|^2)
    # on all three chains (the yaw keeps the threefold symmetry).
    psi = 0.2
    sxy2 = 0.0288 * (1 - math.cos(psi)) - 0.012 * math.sin(psi) + 0.0025
    got = ref.evaluate(params, Setpoint((0.0, 0.0, psi)))
    np.testing.assert_allclose(got.q, 0.3 - math.sqrt(0.0625 - sxy2), rtol=0, atol=1e-15)


def test_maps_agree_at_zero_and_part_when_tilted(ref: Reference, params: ParamsStruct) -> None:
    # At phi = 0 both maps give omega = dphi; at 0.4 rad of tilt they differ (README).
    rates = (1.0, -0.5, 0.7)
    at_zero = [
        ref.evaluate(params, Setpoint((0.0, 0.0, 0.0), rates), model_map=m).qd
        for m in (MAP_EXACT, MAP_PAPER)
    ]
    np.testing.assert_allclose(at_zero[0], at_zero[1], rtol=0, atol=1e-15)
    tilted = [
        ref.evaluate(params, Setpoint((0.0, 0.4, 0.0), rates), model_map=m).qd
        for m in (MAP_EXACT, MAP_PAPER)
    ]
    assert float(np.max(np.abs(tilted[0] - tilted[1]))) > 1e-3


def test_against_pm3r_ref_simulate(tmp_path: Path, ref: Reference, params: ParamsStruct) -> None:
    # The CLI prints 17 significant digits, so its CSV and this binding (the same library, the
    # same t = k / rate) must agree to the last bits.
    if not REF_CLI:
        pytest.skip("PM3R_REF_CLI not set (run via make)")
    for name in ("coning", "point_to_point", "random_sines:3"):
        out = tmp_path / f"{name.replace(':', '_')}.csv"
        argv = [REF_CLI, "simulate", "--params", str(PARAMS), "--trajectory", name]
        argv += ["--rate", "200", "--duration", "1", "--out", str(out)]
        proc = subprocess.run(
            argv,
            capture_output=True,
            text=True,
            check=False,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
        csv = read_results(out)
        with ref.trajectory(name) as traj:
            exp = ref.expected(params, traj, csv.t)
            for k in (0, csv.samples // 2, csv.samples - 1):
                one = ref.evaluate(params, traj.sample(float(csv.t[k])))
                for c, cause in enumerate(CAUSES):
                    np.testing.assert_allclose(
                        one.tau_cause[c], csv.tau_cause[cause][k], rtol=1e-15, atol=1e-300
                    )
                np.testing.assert_allclose(one.qddd, csv.qddd[k], rtol=1e-15)
                np.testing.assert_allclose(one.power, csv.power[k], rtol=1e-15, atol=1e-300)
        np.testing.assert_allclose(exp.phi, csv.phi, rtol=1e-15, atol=1e-300)
        for field in ("q", "qd", "qdd", "tau"):
            np.testing.assert_allclose(
                getattr(exp, field), getattr(csv, field), rtol=1e-15, atol=1e-300, err_msg=field
            )
        assert not exp.guard.any()


def test_guard_verdict_crosses_the_abi(ref: Reference, params: ParamsStruct) -> None:
    # singularity_approach yaws towards the direct singularity at 0.42 rad (README): the guard's
    # verdict must be PM3R_REF_ERR_DIRECT_SINGULAR (-7) before the end, and 0 at the start.
    with ref.trajectory("singularity_approach") as traj:
        exp = ref.expected(params, traj, np.linspace(0.0, traj.duration * 0.9, 50))
    assert exp.guard[0] == 0
    assert -7 in exp.guard.tolist()


def test_trajectory_file_is_interpolated(tmp_path: Path, ref: Reference) -> None:
    # Two rows of phi_x = t (dphi_x = 1, the rest 0): the septic Hermite interpolant between them
    # reproduces any polynomial of degree <= 7, so phi_x(0.3) = 0.3 and dphi_x = 1 exactly.
    header = ",".join(["t"] + [f"{d}phi_{c}" for d in ("", "d", "dd", "ddd") for c in "xyz"])
    rows = ["0,0,0,0,1,0,0,0,0,0,0,0,0", "1,1,0,0,1,0,0,0,0,0,0,0,0"]
    path = tmp_path / "line.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    with ref.trajectory(path) as traj:
        assert traj.duration == pytest.approx(1.0, abs=1e-15)
        sp = traj.sample(0.3)
    np.testing.assert_allclose(sp.phi, (0.3, 0.0, 0.0), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sp.dphi, (1.0, 0.0, 0.0), rtol=0, atol=1e-13)


def test_built_in_names(ref: Reference) -> None:
    names = [name for name, _ in ref.trajectory_names()]
    assert names[0] == "coning"
    assert {"coning", "yaw_sweep", "point_to_point", "random_sines"} <= set(names)


def test_errors_are_clear(tmp_path: Path, ref: Reference) -> None:
    with pytest.raises(ReferenceModelError, match="no_such") as info:
        ref.trajectory("no_such_trajectory")
    assert info.value.code == -20
    bad = tmp_path / "bad.json"
    bad.write_text('{"gravity": [0, 0]}')
    with pytest.raises(ReferenceModelError) as pinfo:
        ref.load_params(bad)
    assert pinfo.value.code in (-1, -21)
    with pytest.raises(ReferenceModelError, match="not found"):
        Reference(tmp_path / "missing.so")
    traj = ref.trajectory("coning")
    traj.close()
    with pytest.raises(ReferenceModelError, match="closed"):
        traj.sample(0.0)
