"""A small analytic stand-in for a `pm3r-ref simulate` run, with its work integrated by hand.

Not the manipulator's model: signals of the same shape and units, chosen so that the motor work
has a closed form. Motor k (0-based, motor k+1 in the file), x = w t + phase_k, w = 2 pi / T:
    q    = Q0 + a sin x            (m)
    qd   = a w cos x               (m/s)
    qdd  = -a w^2 sin x            (m/s^2)
    qddd = -a w^3 cos x            (m/s^3)
    dtheta = C qd, C = 2 pi / LEAD (rad/m: the lead screw turns travel into motor angle)
Torques (N*m) by cause: acc = K_ACC qdd, vel = K_VEL qd^2, grav = G_k (constant),
ext = B_k qd (a viscous load the motor works against). Power of each part = part * dtheta.

Net work from 0 to t, term by term (each is an exact antiderivative):
    acc:  C K_ACC  int qdd qd  = C K_ACC (qd(t)^2 - qd(0)^2) / 2
    vel:  C K_VEL  int qd^3    = C K_VEL a^3 w^2 [sin x - sin^3 x / 3] from x0 to x
          (int cos^3 x dx = sin x - sin^3 x / 3, and dt = dx / w)
    grav: C G_k    int qd      = C G_k (q(t) - q(0))
    ext:  C B_k    int qd^2    = C B_k a^2 w [x/2 + sin(2x)/4] from x0 to x
          (int cos^2 x dx = x/2 + sin 2x / 4)
Over the whole period T the first three vanish and ext leaves C B_k a^2 w^2 T / 2.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

PERIOD = 2.0  # s
SAMPLES = 2001  # so the step is 1 ms
Q0 = 0.055  # m, near the default machine's home travel
AMPLITUDE = 0.01  # m
LEAD = 0.005  # m/rev
C = 2.0 * math.pi / LEAD  # rad/m
OMEGA = 2.0 * math.pi / PERIOD  # rad/s
PHASES = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)  # rad
K_ACC = 5.0  # N*m per m/s^2
K_VEL = 40.0  # N*m per (m/s)^2
GRAVITY_TORQUE = (0.20, 0.25, 0.30)  # N*m
DAMPING = (2.0, 4.0, 6.0)  # N*m per m/s
# How the cause parts are shared among the bodies: each cause's shares add up to 1, so the bodies
# (with the external force as a sixth) add up to the total, as docs/model.md requires.
BODY_SHARES = {
    "platform": {"acc": 0.45, "vel": 0.6, "grav": 0.7},
    "strut": {"acc": 0.2, "vel": 0.4, "grav": 0.2},
    "slider": {"acc": 0.1, "vel": 0.0, "grav": 0.1},
    "screw": {"acc": 0.1, "vel": 0.0, "grav": 0.0},
    "rotor": {"acc": 0.15, "vel": 0.0, "grav": 0.0},
}


def times() -> FloatArray:
    return np.linspace(0.0, PERIOD, SAMPLES)


def columns(t: FloatArray) -> dict[str, FloatArray]:
    """Every column of the results CSV, by name, for the analytic case."""
    col: dict[str, FloatArray] = {"t": t}
    col["phi_x"] = 0.1 * np.sin(OMEGA * t)  # rad: a coning motion, for the orientation plot
    col["phi_y"] = 0.1 * np.cos(OMEGA * t)
    col["phi_z"] = np.zeros_like(t)
    for k in range(3):
        m = k + 1
        x = OMEGA * t + PHASES[k]
        q = Q0 + AMPLITUDE * np.sin(x)
        qd = AMPLITUDE * OMEGA * np.cos(x)
        qdd = -AMPLITUDE * OMEGA**2 * np.sin(x)
        qddd = -AMPLITUDE * OMEGA**3 * np.cos(x)
        cause = {
            "acc": K_ACC * qdd,
            "vel": K_VEL * qd**2,
            "grav": np.full_like(t, GRAVITY_TORQUE[k]),
            "ext": DAMPING[k] * qd,
        }
        tau = cause["acc"] + cause["vel"] + cause["grav"] + cause["ext"]
        dtheta = C * qd
        col |= {f"q_{m}": q, f"qd_{m}": qd, f"qdd_{m}": qdd, f"qddd_{m}": qddd, f"tau_{m}": tau}
        for name, part in cause.items():
            col[f"tau_{name}_{m}"] = part
            col[f"P_{name}_{m}"] = part * dtheta
        for body, shares in BODY_SHARES.items():
            col[f"tau_{body}_{m}"] = sum(
                (share * cause[name] for name, share in shares.items()), np.zeros_like(t)
            )
        col[f"P_{m}"] = tau * dtheta
    # Indices that dip towards a singularity and recover, dimensionless.
    col["inverse_index"] = 0.9 - 0.3 * np.sin(OMEGA * t) ** 2
    col["direct_index"] = 0.5 + 0.2 * np.cos(2.0 * OMEGA * t)
    return col


def net_work_by_hand(t: FloatArray) -> FloatArray:
    """Net work of each motor from 0 to t, (n, 3), J: the closed form in the module docstring."""
    out = np.empty((t.shape[0], 3))
    a, w = AMPLITUDE, OMEGA
    for k in range(3):
        x0 = PHASES[k]
        x = w * t + x0
        qd, qd0 = a * w * np.cos(x), a * w * math.cos(x0)
        q, q0 = Q0 + a * np.sin(x), Q0 + a * math.sin(x0)

        def cube_antiderivative(y: FloatArray | float) -> FloatArray:
            return np.asarray(np.sin(y) - np.sin(y) ** 3 / 3.0)

        def square_antiderivative(y: FloatArray | float) -> FloatArray:
            return np.asarray(y / 2.0 + np.sin(2.0 * y) / 4.0)

        out[:, k] = C * (
            K_ACC * (qd**2 - qd0**2) / 2.0
            + K_VEL * a**3 * w**2 * (cube_antiderivative(x) - cube_antiderivative(x0))
            + GRAVITY_TORQUE[k] * (q - q0)
            + DAMPING[k] * a**2 * w * (square_antiderivative(x) - square_antiderivative(x0))
        )
    return out


def trapezoid_error_bound() -> float:
    """Bound on the trapezoid rule's error for the power of any motor over [0, T], J.

    |error| <= T h^2 max|P''| / 12 on [0, T], and on every [0, t] inside it. P is a trigonometric
    polynomial in x of degree at most 3 (the vel part is C K_VEL qd^3, a cos^3), so
    |P''| <= (3 w)^2 * sum_n |c_n| over its Fourier coefficients; the coefficient sum of a product
    of unit-amplitude sines and cosines is at most 1, so sum_n |c_n| <= M, the sum of the terms'
    magnitudes: M = C (K_ACC a^2 w^3 + K_VEL a^3 w^3 + G a w + B a^2 w^2).
    """
    a, w = AMPLITUDE, OMEGA
    h = PERIOD / (SAMPLES - 1)
    m = C * max(
        K_ACC * a**2 * w**3 + K_VEL * a**3 * w**3 + g * a * w + b * a**2 * w**2
        for g, b in zip(GRAVITY_TORQUE, DAMPING, strict=True)
    )
    return PERIOD * h**2 * (3.0 * w) ** 2 * m / 12.0


def write_csv(
    path: Path,
    col: dict[str, FloatArray],
    order: Sequence[str] | None = None,
) -> Path:
    """Writes the columns as `pm3r-ref simulate` would: a header row, then %.17g numbers."""
    names = list(order) if order is not None else list(col)
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(names)
        for k in range(col["t"].shape[0]):
            writer.writerow([f"{float(col[name][k]):.17g}" for name in names])
    return path


def summary_document(col: dict[str, FloatArray], trajectory: str = "analytic") -> dict[str, object]:
    """An energy summary for the analytic run. Net work is the closed form at T; the figures the
    closed form does not give (no-regeneration work, peaks, RMS) come from numpy, independently of
    the package under test."""
    t = col["t"]
    net_end = net_work_by_hand(t)[-1]
    motors = []
    for k in range(3):
        p, tau = col[f"P_{k + 1}"], col[f"tau_{k + 1}"]
        motors.append(
            {
                "motor": k + 1,
                "work_J": float(net_end[k]),
                "work_no_regen_J": float(np.trapezoid(np.maximum(p, 0.0), t)),
                "tau_peak_Nm": float(np.max(np.abs(tau))),
                "tau_rms_Nm": float(np.sqrt(np.trapezoid(tau**2, t) / PERIOD)),
                "power_peak_W": float(np.max(np.abs(p))),
                "torque_peak_rated_Nm": 3.8,
                "torque_continuous_rated_Nm": 1.3,
            }
        )
    return {
        "motors": motors,
        "trajectory": trajectory,
        "duration_s": PERIOD,
        "quadrature": "trapezoid",
    }


def params_document() -> dict[str, object]:
    """The part of a machine parameter file that the plots read: the guard thresholds."""
    return {
        "description": "analytic test case",
        "limits": {"inverse_index_min": 0.3, "direct_index_min": 0.1, "phi_max": 0.5},
    }


def write_summary(path: Path, doc: dict[str, object]) -> Path:
    path.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return path
