"""The fit constrained to physical values (docs/identification.md, "The physical machine").

The unconstrained weighted least squares (pm3r_ref_id_fit_run) gives the base parameters b; a
machine file needs the 30 physical parameters p behind them, and a noisy or biased b can lie
where no physical p has K p = b (a strut's centre off the strut, a negative inertia). Here p is
written through coordinates theta in which every value is physical:

- platform inertia about O': I = tr(S) 1 - S with S = L L^T the body's second-moment matrix,
  L lower triangular with a positive diagonal (log-Cholesky): I is positive definite and keeps
  the triangle inequality (the pseudo-inertia condition for a body about a point);
- strut: mass exp(.), centre l_g = l sigmoid(.) strictly on the strut, transverse inertia about
  its centre exp(.);
- slider mass, screw and rotor inertia, Coulomb and viscous friction: exp(.).

theta minimises the weighted torque residual over the fit's samples plus a weak prior toward the
nominal machine, |(theta - theta_0) / w|^2 with w = PRIOR_WIDTH (relative, in log units): the
data decide every direction they see, the prior only those they do not (the split of each base
combination among its parameters) or barely. The residual is the WLS problem's own (rows divided
by each motor's sigma from the fit's first pass), reduced by the weighted base regressor's R
(W_w = Q R) to r rows: |W_w K p - t_w|^2 = |R K p - Q^T t_w|^2 + const. Levenberg-Marquardt
(Marquardt's diagonal scaling, the Jacobian by hand) from the nominal machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from pm3r_hil.model.reference import ID_PARAMS, IdFitStruct, ParamsStruct, Reference

FloatArray = NDArray[np.float64]

PRIOR_WIDTH: Final = 0.3  # log units: the nominal machine known to about 30 % where data are silent
MAX_ITERATIONS: Final = 200
COM_MARGIN: Final = 1e-3  # nominal centre this close (fraction of l) to an end: start just inside
FRICTION_FLOOR: Final = (1e-6, 1e-9)  # N*m, N*m*s/rad: a nominal zero starts here (log of 0)
# Converged when an iteration gains less than this in the cost, whose unit is one motor's noise
# variance (weighted rows): a change of 1 is one standard deviation of a combination, so 1e-2
# is far below what the data can tell.
COST_TOL: Final = 1e-2
# The base parameters the unconstrained fit held at nominal (their std dev above 10 % of their
# size: the data cannot tell them) stay there to within this many of their std devs.
HELD_WIDTH: Final = 0.1


@dataclass(frozen=True)
class Layout:
    """What maps theta to p besides theta: the strut lengths and the scale of L's off-diagonal."""

    lengths: tuple[float, float, float]  # m
    offdiag: float  # sqrt(kg)*m, off-diagonal entries of L are theta * offdiag


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x >= 0.0 else math.exp(x) / (1.0 + math.exp(x))


def layout_of(nominal: ParamsStruct) -> Layout:
    s = _second_moment(nominal)
    lengths = (
        nominal.chain[0].strut_length,
        nominal.chain[1].strut_length,
        nominal.chain[2].strut_length,
    )
    return Layout(lengths, math.sqrt(float(np.trace(s)) / 3.0))


def _second_moment(params: ParamsStruct) -> FloatArray:
    """S = tr(I)/2 1 - I, moved just inside positive definite where I is on the boundary."""
    i = np.array([[params.platform_inertia[r][c] for c in range(3)] for r in range(3)])
    i = 0.5 * (i + i.T)
    s = 0.5 * np.trace(i) * np.eye(3) - i
    lo, tr = float(np.min(np.linalg.eigvalsh(s))), float(np.trace(s))
    floor = 1e-6 * max(tr, 1e-300)
    if lo < floor:
        s = s + (floor - lo) * np.eye(3)
    return np.asarray(s, dtype=np.float64)


def theta_of(params: ParamsStruct, layout: Layout) -> FloatArray:
    """The coordinates of a machine (nudged just inside where it sits on a bound)."""
    th = np.empty(ID_PARAMS)
    chol = np.linalg.cholesky(_second_moment(params))
    th[0:3] = np.log(np.diag(chol))
    th[3:6] = np.array([chol[1, 0], chol[2, 0], chol[2, 1]]) / layout.offdiag
    for i in range(3):
        ch, at = params.chain[i], 6 + 6 * i
        frac = min(max(ch.strut_com / layout.lengths[i], COM_MARGIN), 1.0 - COM_MARGIN)
        th[at + 0] = math.log(ch.strut_mass)
        th[at + 1] = math.log(frac / (1.0 - frac))
        th[at + 2] = math.log(ch.strut_inertia_t)
        th[at + 3] = math.log(ch.slider_mass)
        th[at + 4] = math.log(ch.screw_inertia)
        th[at + 5] = math.log(ch.rotor_inertia)
        th[24 + 2 * i] = math.log(max(ch.friction_coulomb, FRICTION_FLOOR[0]))
        th[25 + 2 * i] = math.log(max(ch.friction_viscous, FRICTION_FLOOR[1]))
    return th


def _platform(th: FloatArray, layout: Layout) -> FloatArray:
    chol = np.diag(np.exp(th[0:3]))
    chol[1, 0], chol[2, 0], chol[2, 1] = th[3:6] * layout.offdiag
    s = chol @ chol.T
    return np.asarray(np.trace(s) * np.eye(3) - s, dtype=np.float64)


def p_of(th: FloatArray, layout: Layout) -> FloatArray:
    """p (pm3r_ref.h's PM3R_REF_ID_* order) of coordinates theta."""
    p = np.empty(ID_PARAMS)
    i3 = _platform(th, layout)
    p[0:6] = [i3[0, 0], i3[0, 1], i3[0, 2], i3[1, 1], i3[1, 2], i3[2, 2]]
    for i in range(3):
        at = 6 + 6 * i
        m = math.exp(th[at])
        lg = layout.lengths[i] * _sigmoid(th[at + 1])
        p[at + 0] = m
        p[at + 1] = m * lg
        p[at + 2] = math.exp(th[at + 2]) + m * lg * lg
        p[at + 3 : at + 6] = np.exp(th[at + 3 : at + 6])
    p[24:30] = np.exp(th[24:30])
    return p


_PAIRS: Final = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # p[0:6] in I's entries
_OFFDIAG: Final = ((1, 0), (2, 0), (2, 1))  # theta[3:6] in L's entries


def dp_dtheta(th: FloatArray, layout: Layout) -> FloatArray:
    """The Jacobian of p_of (30 x 30), by hand: block-diagonal per body."""
    jac = np.zeros((ID_PARAMS, ID_PARAMS))
    chol = np.diag(np.exp(th[0:3]))
    chol[1, 0], chol[2, 0], chol[2, 1] = th[3:6] * layout.offdiag
    for k in range(6):
        d_l = np.zeros((3, 3))
        if k < 3:
            d_l[k, k] = chol[k, k]
        else:
            d_l[_OFFDIAG[k - 3]] = layout.offdiag
        d_s = d_l @ chol.T + chol @ d_l.T
        d_i = np.trace(d_s) * np.eye(3) - d_s
        jac[0:6, k] = [d_i[a, b] for a, b in _PAIRS]
    for i in range(3):
        at = 6 + 6 * i
        m = math.exp(th[at])
        sig = _sigmoid(th[at + 1])
        lg = layout.lengths[i] * sig
        dlg = layout.lengths[i] * sig * (1.0 - sig)
        jac[at, at] = m
        jac[at + 1, at] = m * lg
        jac[at + 1, at + 1] = m * dlg
        jac[at + 2, at] = m * lg * lg
        jac[at + 2, at + 1] = 2.0 * m * lg * dlg
        jac[at + 2, at + 2] = math.exp(th[at + 2])
        for k in range(3, 6):
            jac[at + k, at + k] = math.exp(th[at + k])
    for j in range(24, 30):
        jac[j, j] = math.exp(th[j])
    return jac


def machine_of(nominal: ParamsStruct, th: FloatArray, layout: Layout) -> ParamsStruct:
    """nominal with the dynamic parameters of theta (everything else as it was)."""
    out = ParamsStruct.from_buffer_copy(nominal)
    i3 = _platform(th, layout)
    for r in range(3):
        for c in range(3):
            out.platform_inertia[r][c] = float(i3[r, c])
    for i in range(3):
        ch, at = out.chain[i], 6 + 6 * i
        ch.strut_mass = math.exp(th[at])
        ch.strut_com = layout.lengths[i] * _sigmoid(th[at + 1])
        ch.strut_inertia_t = math.exp(th[at + 2])
        ch.slider_mass = math.exp(th[at + 3])
        ch.screw_inertia = math.exp(th[at + 4])
        ch.rotor_inertia = math.exp(th[at + 5])
        ch.friction_coulomb = math.exp(th[24 + 2 * i])
        ch.friction_viscous = math.exp(th[25 + 2 * i])
    return out


@dataclass(frozen=True)
class Problem:
    """The fit's weighted problem over the base parameters, reduced to r rows."""

    k_mat: FloatArray  # r x 30, base_k = K p
    r_mat: FloatArray  # r x r, R of the weighted base regressor (W_w^T W_w = R^T R)
    y: FloatArray  # r, R^-T W_w^T t_w (= Q^T t_w)
    unweighted: FloatArray  # 3n x r, the base regressor in N*m per unit base parameter
    tau: FloatArray  # 3n, the measured torques, N*m
    b_fit: FloatArray  # r, the unconstrained fit's estimate (its held ones at nominal)
    held: NDArray[np.int64]  # indices into the base set of the fit's held parameters
    held_width: FloatArray  # their tolerance in the constrained fit: HELD_WIDTH std devs


def problem_of(
    ref: Reference, nominal: ParamsStruct, fit: IdFitStruct, rows: FloatArray
) -> Problem:
    """The fit's weighted problem at its samples (rows: phi, dphi, ddphi, tau), the base
    regressor of the nominal machine (the fit's base set) and the fit's own weights."""
    rank = fit.base.rank
    cols = [fit.base.column[k] for k in range(rank)]
    k_mat = np.array([fit.base.combination[k][:] for k in range(rank)])
    n = len(rows)
    a = np.empty((3 * n, rank))
    for s, row in enumerate(rows):
        a[3 * s : 3 * s + 3] = ref.id_regressor(nominal, row[0:3], row[3:6], row[6:9])[:, cols]
    tau = rows[:, 9:12].reshape(-1)
    w = 1.0 / np.tile(np.array(fit.sigma[:3]), n)
    aw, tw = a * w[:, None], tau * w
    # Unit columns for the factorisation: the base parameters' sizes span ten decades. R from
    # the normal matrix's Cholesky factor (condition number squared: at most 1e6 below the
    # fit's bound of 1000, far from double's limit); einsum rather than BLAS, whose threads
    # crawl on a loaded machine (1000x slower measured for these 3n x r products).
    norms = np.sqrt(np.einsum("ij,ij->j", aw, aw))
    an = aw / norms
    normal = np.einsum("ij,ik->jk", an, an)
    r_up = np.linalg.cholesky(normal).T  # normal = R^T R, R upper triangular
    y = np.linalg.solve(r_up.T, np.einsum("ij,i->j", an, tw))
    held = np.array([k for k in range(rank) if fit.held[k]], dtype=np.int64)
    # A held parameter was free (hence had a std dev) before it was held; the floor is for a
    # std dev of round-off size only.
    held_width = np.array(
        [max(HELD_WIDTH * fit.std_dev[k], 1e-12 * abs(fit.nominal[k]), 1e-300) for k in held],
        dtype=np.float64,
    )
    b_fit = np.array(fit.estimate[:rank], dtype=np.float64)
    return Problem(k_mat, r_up * norms, y, a, tau, b_fit, held, held_width)


@dataclass(frozen=True)
class ConstrainedFit:
    theta: FloatArray
    p: FloatArray
    machine: ParamsStruct
    iterations: int
    data_cost: float  # |R K p - y|^2 (weighted, less the constant the fit cannot change)
    fit_cost: float  # the same at the unconstrained fit's estimate
    prior_cost: float  # |(theta - theta_0) / w|^2
    residual_rms: tuple[float, float, float]  # N*m per motor over the fit's samples
    fit_residual_rms: tuple[float, float, float]  # the same for the unconstrained fit
    shift_rms: float  # N*m, RMS of the torque this fit predicts less the unconstrained one's


def _times(a: FloatArray, x: FloatArray) -> FloatArray:
    """a @ x without BLAS (see problem_of)."""
    return np.asarray(np.einsum("ij,j->i", a, x), dtype=np.float64)


def _rms_per_motor(e: FloatArray) -> tuple[float, float, float]:
    v = np.sqrt(np.mean(e.reshape(-1, 3) ** 2, axis=0))
    return float(v[0]), float(v[1]), float(v[2])


def constrained_fit(
    nominal: ParamsStruct, prob: Problem, *, prior_width: float = PRIOR_WIDTH
) -> ConstrainedFit:
    """The physical machine nearest the data (plus the prior), by Levenberg-Marquardt."""
    layout = layout_of(nominal)
    th0 = theta_of(nominal, layout)

    k_held = prob.k_mat[prob.held]
    b_held = prob.b_fit[prob.held]

    def residual(th: FloatArray) -> FloatArray:
        p = p_of(th, layout)
        data = prob.r_mat @ (prob.k_mat @ p) - prob.y
        hold = (k_held @ p - b_held) / prob.held_width
        return np.concatenate([data, hold, (th - th0) / prior_width])

    th = th0.copy()
    f = residual(th)
    cost = float(f @ f)
    lam = 1e-3
    iterations = 0
    eye = np.eye(ID_PARAMS)
    rk = prob.r_mat @ prob.k_mat
    for iterations in range(1, MAX_ITERATIONS + 1):  # noqa: B007 (reported after the loop)
        dp = dp_dtheta(th, layout)
        jac = np.vstack([rk @ dp, (k_held @ dp) / prob.held_width[:, None], eye / prior_width])
        g = jac.T @ f
        h = jac.T @ jac
        scale = np.sqrt(np.diag(h))
        hs = h / np.outer(scale, scale)
        improved = False
        while lam < 1e12:
            step = -np.linalg.solve(hs + lam * eye, g / scale) / scale
            big = float(np.max(np.abs(step)))
            if big > 2.0:  # at most a factor e^2 on any value per step
                step *= 2.0 / big
            f_new = residual(th + step)
            cost_new = float(f_new @ f_new)
            if cost_new < cost:
                improved = True
                break
            lam *= 4.0
        if not improved:
            break
        gain = cost - cost_new
        th, f, cost = th + step, f_new, cost_new
        lam = max(lam / 3.0, 1e-12)
        if gain < COST_TOL:
            break
    p = p_of(th, layout)
    b = prob.k_mat @ p
    data = prob.r_mat @ b - prob.y
    fit_data = prob.r_mat @ prob.b_fit - prob.y
    prior = (th - th0) / prior_width
    return ConstrainedFit(
        theta=th,
        p=p,
        machine=machine_of(nominal, th, layout),
        iterations=iterations,
        data_cost=float(data @ data),
        fit_cost=float(fit_data @ fit_data),
        prior_cost=float(prior @ prior),
        residual_rms=_rms_per_motor(prob.tau - _times(prob.unweighted, b)),
        fit_residual_rms=_rms_per_motor(prob.tau - _times(prob.unweighted, prob.b_fit)),
        shift_rms=float(np.sqrt(np.mean(_times(prob.unweighted, b - prob.b_fit) ** 2))),
    )
