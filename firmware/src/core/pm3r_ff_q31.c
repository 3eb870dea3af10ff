/* pm3r_ff_q31.c: the feedforward torque in fixed point, fast (total) and full (split by cause
 * and body), on the kinematics of pm3r_kin_q31.c.
 *
 * The solve (docs/model.md, "The cheap form in the cores": virtual work reduced per chain):
 * with Jq_i = m_i^T / ue_i, m_i = r_i x u_i, the generalised force is
 *   G = sum_i Jq_i^T c_i + V,
 * c_i a scalar per chain (N along e_i) and V one vector (N*m), and
 *   tau_i = -(lead_i / 2 pi) c_i - h_i . V,
 *   h_i = (lead_i / 2 pi) ue_i (n_j x n_k) / (|a_i| l_i det N)   ((i, j, k) cyclic),
 * n_i = m_i / (|a_i| l_i) the normalised rows of M (Cramer's rule on M^T y = V). Bodies:
 *   strut:  F = m_s (g - a_c), a_c = qdd e + k udd (k = l_g / l); zero spin and an
 *           axisymmetric strut make N_s = -(I_t / l^2) u x udd (the axial inertia drops out and
 *           omega_s x I_s omega_s = 0), so with P = (N_s x u) / l^2
 *           = -(I_t / l^2)(udd + (ud.ud / l^2) u):
 *           c = (1 - k) e.F - e.P,  V += r x (k F + P);
 *   slider: c = m_sl (e.g - qdd);  screw and rotor: tau = I (2 pi / lead) qdd;
 *   platform: V += -R (I_b alpha_b + omega_b x I_b omega_b), alpha_b = R^T alpha etc.;
 *   external: V += (R p) x F + M.
 * Each of these is linear in one cause (alpha, the omega products, g, the wrench), so the full
 * path runs the same formulas on each cause's part and sums the parts exactly in integers. */
#include "pm3r_kin_q31.h"
#include "pm3r_math_q31.h"

#include <stddef.h>

PM3R_POISON_FLOAT

/* tau_per_v_i = -h_i (Q30, dimensionless: N*m of torque per N*m of V, as in the float core;
 * negated here once so that each torque of a moment is a plain rounded dot), |h_i| < 1
 * (checked), so that h . V fits int64 for any V. With s1 = ue / (|a| l) <= 1/|a| <= 100 /m (Q24) and
 * s3 = s1 / det <= 6400 /m (Q18, det >= 1/64): t = (lead / 2 pi) s3. */
static void solve_rows(const pm3r_instance_q31 *S, const pm3r_kin_state_q31 *st,
                       int32_t tau_per_v[3][3], uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    const int64_t det = st->det;
    const uint32_t adet = (uint32_t)(det < 0 ? -det : det); /* >= direct_index_min > 0 */
    const int32_t inv_det = pm3r_recip_q_chk(adet, PM3R_QF_UNIT, 24, ovf); /* <= 64, Q24 */
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_const_q31 *C = &S->chain[i];
        const int32_t s1 = pm3r_mulq_leaf(st->chain[i].ue, C->inv_al, 22); /* Q28 x Q18 -> Q24 */
        const int32_t s3 = pm3r_mulq_leaf(s1, inv_det, 30);             /* Q24 x Q24 -> Q18 */
        const int64_t t64 = pm3r_mul64_leaf(s3, C->m_per_rev) >> 22;    /* Q18 x Q34 -> Q30 */
        const int32_t tn = pm3r_narrow_half(det < 0 ? t64 : -t64, ovf); /* -t */
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            /* |t| < 1, |n_j x n_k| <= 1 */
            tau_per_v[i][k] = pm3r_mulq_leaf(tn, st->ncross[i][k], 30);
        }
    }
    *ovf_out |= o_;
}

/* -h . V from tau_per_v = -h: Q30 x Q17 = Q47 -> Q21 rounded (|h| < 2^30 per component: the dot
 * fits) */
PM3R_INLINE int32_t torque_of_moment(const int32_t tau_per_v[3], const int32_t v[3], uint32_t *ovf)
{
    return pm3r_rnd_chk(pm3r_dot3_64(tau_per_v, v), 26, ovf);
}

/* The platform's inertial moments, base frame, N*m Q17: acc = -R I_b R^T alpha,
 * vel = -R (omega_b x I_b omega_b); with n_vel NULL (the fast path), their sum into n_acc,
 * summed in platform axes and turned to base axes once. */
static void platform_moments(const pm3r_instance_q31 *S, const pm3r_kin_state_q31 *st,
                             int32_t n_acc[3], int32_t n_vel[3], uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    int32_t wb[3], ab[3], lb[3], nb_acc[3], nb_vel[3];
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        const int32_t col[3] = { st->R[0][k], st->R[1][k], st->R[2][k] };
        wb[k] = pm3r_shr_chk(pm3r_dot3_64(col, st->omega), 30, ovf); /* Q25 */
        ab[k] = pm3r_shr_chk(pm3r_dot3_64(col, st->alpha), 30, ovf); /* Q20 */
    }
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        /* inertia entries within 2 kg m^2 (2^30 raw): these dots fit */
        lb[k] = pm3r_shr_chk(pm3r_dot3_64(S->platform_inertia[k], wb), 29, ovf); /* Q25 */
        nb_acc[k] = pm3r_narrow32(-(pm3r_dot3_64(S->platform_inertia[k], ab) >> 32), ovf);
    }
    pm3r_cross_chk(lb, wb, 33, nb_vel, ovf); /* -(w x L) = L x w: Q25 x Q25 -> Q17 */
    if (n_vel == NULL) {
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            nb_acc[k] = pm3r_narrow32((int64_t)nb_acc[k] + nb_vel[k], ovf);
        }
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            n_acc[k] = pm3r_shr_chk(pm3r_dot3_64(st->R[k], nb_acc), 30, ovf);
        }
    } else {
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            n_acc[k] = pm3r_shr_chk(pm3r_dot3_64(st->R[k], nb_acc), 30, ovf);
            n_vel[k] = pm3r_shr_chk(pm3r_dot3_64(st->R[k], nb_vel), 30, ovf);
        }
    }
    *ovf_out |= o_;
}

/* (R p) x F + M, N*m Q17 */
static void external_moment(const pm3r_kin_state_q31 *st, const pm3r_wrench_q31 *ext,
                            int32_t v[3], uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    int32_t rp[3], pxf[3];
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        rp[k] = (int32_t)(pm3r_dot3_64(st->R[k], ext->point) >> 30); /* |p| <= 4 m sqrt 3 < 8 m */
    }
    pm3r_cross_chk(rp, ext->force, 25, pxf, ovf); /* Q28 x Q14 -> Q17 */
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        v[k] = pm3r_narrow32((int64_t)pxf[k] + ext->moment[k], ovf);
    }
    *ovf_out |= o_;
}

/* One chain's strut for the motion part given by qdd (Q22) and sdd (Q22; udd = sdd - qdd e),
 * gravity excluded (its constant part is the instance's): returns the torque through c (N*m,
 * Q21) and sets f, the force whose moment r x f enters V (N, Q14). ws2 (Q22) is the omega
 * part's only. With F = -m_s a_c, a_c = qdd e + k udd, P = -(I_t/l^2)(udd + ws2 u):
 *   c = (1 - k) e.F - e.P = -m_s (1 - k)(qdd + k e.udd) + (I_t/l^2)(e.udd + ws2 u.e),
 *   tau = -(lead / 2 pi) c
 *       = (lead/2 pi) m_s (1 - k) qdd + (lead/2 pi)(m_s k (1 - k) - I_t/l^2) e.udd
 *         - (lead/2 pi)(I_t/l^2) ws2 u.e      (three products of init's coefficients),
 *   f = k F + P = -(m_s k qdd) e - (m_s k^2 + I_t/l^2) udd - (I_t/l^2) ws2 u
 *     = -((m_s k - m_s k^2 - I_t/l^2) qdd) e - (m_s k^2 + I_t/l^2) sdd - (I_t/l^2) ws2 u
 * (scalars first). */
PM3R_INLINE int32_t strut_part_in(const pm3r_chain_const_q31 *C, const pm3r_chain_state_q31 *cs,
                                  int32_t qdd, const int32_t sdd[3], int with_ws2, int32_t ws2,
                                  int32_t f[3], uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    /* e.udd = e.sdd - qdd, Q22: Q30 x Q22 -> Q52 (|e.sdd| <= sqrt(3) 2^61, with qdd 2^30
     * times below 2^63), then Q22 */
    const int32_t eu = pm3r_shr_chk(pm3r_dot3_64(C->e, sdd) - (int64_t)qdd * (1 << 30), 30, ovf);
    /* kg*m x m/s^2: Q26 x Q22 = Q48, each coefficient within 2^30, so each product within
     * 2^61 and the sum within 3 2^61; then Q21 */
    int64_t tau48 = pm3r_mul64_sum(C->strut_tau_qdd, qdd, C->strut_tau_eu, eu);
    /* f's scalars: (m_s k - m_s k^2 - I_t/l^2) qdd (N, Q15: Q23 x Q22 -> Q15, refused past
     * 65 kN, 20 times the envelope's largest strut force) and (I_t/l^2) ws2 (N/m, Q17) */
    const int32_t s1 = pm3r_shr_chk(pm3r_mul64_leaf(C->strut_e_mass, qdd), 30, ovf);
    int32_t s3 = 0;
    /* Without with_ws2 (the alpha part, ws2 = 0) its terms are left out: on the M0+ a product
     * is a call, which the compiler cannot fold for a zero factor. */
    if (with_ws2) {
        /* ws2 u.e, m/s^2: Q22 x Q28 -> Q22 */
        const int32_t w2u = pm3r_shr_chk(pm3r_mul64_leaf(ws2, cs->ue), 28, ovf);
        tau48 += pm3r_mul64_leaf(C->strut_tau_w2, w2u);
        s3 = pm3r_shr_chk(pm3r_mul64_leaf(C->strut_it_over_l2, ws2), 28, ovf);
    }
    const int32_t tau = pm3r_rnd_chk(tau48, 27, ovf);
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        /* the three products all in Q45, summed exact (one multiply-accumulate each):
         * |s1 e_k| <= 2^31 2^30, |m_f sdd_k| <= 2^31 2^31, |s3 u_k| <= 2^31 2^28 (|u| = l
         * <= 1 m), so the sum stays below 2^62 + 2^61 + 2^59 < 2^63; then Q45 -> Q14 */
        int64_t f45 = pm3r_mul64_sum(s1, C->e[k],                    /* Q15 x Q30 */
                                     C->strut_f_mass, sdd[k]);       /* Q23 x Q22 */
        if (with_ws2) {
            f45 += pm3r_mul64_leaf(s3, cs->u[k]);                         /* Q17 x Q28 */
        }
        f[k] = pm3r_shr_chk(-f45, 31, ovf);
    }
    *ovf_out |= o_;
    return tau;
}

/* The strut for any part, and for the alpha part (ws2 = 0: its terms left out). */
static int32_t strut_part(const pm3r_chain_const_q31 *C, const pm3r_chain_state_q31 *cs,
                          int32_t qdd, const int32_t sdd[3], int32_t ws2, int32_t f[3],
                          uint32_t *ovf_out)
{
    return strut_part_in(C, cs, qdd, sdd, 1, ws2, f, ovf_out);
}

static int32_t strut_part_acc(const pm3r_chain_const_q31 *C, const pm3r_chain_state_q31 *cs,
                              int32_t qdd, const int32_t sdd[3], int32_t f[3], uint32_t *ovf_out)
{
    return strut_part_in(C, cs, qdd, sdd, 0, 0, f, ovf_out);
}

/* kg*m (Q26) x m/s^2 (Q22) -> N*m (Q21) */
PM3R_INLINE int32_t torque_of_acc(int32_t tau_per_acc, int32_t acc, uint32_t *ovf)
{
    return pm3r_rnd_chk(pm3r_mul64(tau_per_acc, acc), 27, ovf);
}

/* dtheta_i = (2 pi / lead) qd: Q18 x Q25 -> Q18 rad/s (a motor speed past 8192 rad/s, 78,000
 * rpm, is refused as OVERFLOW); then P = tau dtheta: Q21 x Q18 -> Q14 W */
PM3R_INLINE int32_t motor_rate(const pm3r_chain_const_q31 *C, int32_t qd, uint32_t *ovf)
{
    return pm3r_rnd_chk(pm3r_mul64(C->rad_per_m, qd), 25, ovf);
}

/* Powers saturate at +-INT32_MAX (+-131 kW, 35 times the motors' rating) instead of refusing
 * the step: they are diagnostics of torques that are themselves in range and exact. */
PM3R_INLINE int32_t power_of(int32_t tau, int32_t dtheta)
{
    const int64_t p = pm3r_rnd64(pm3r_mul64(tau, dtheta), 25);
    const int32_t lo = (int32_t)p;
    if (__builtin_expect((int32_t)(p >> 32) != (lo >> 31), 0)) {
        return p > 0 ? INT32_MAX : -INT32_MAX;
    }
    return lo;
}

/* sum_i r_i x f_i, N*m Q17 (Q28 x Q14 -> Q42 summed, then Q17). |r_i| <= 1 m, so each
 * product is at most 2^59 and the six of a component fit int64. */
PM3R_INLINE void moment_sum(const pm3r_kin_state_q31 *st, const int32_t f[PM3R_NUM_CHAINS][3],
                            int32_t v[3], uint32_t *ovf)
{
    int64_t x = 0, y = 0, z = 0;
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const int32_t *r = st->chain[i].r;
        x += pm3r_mul64_diff(r[1], f[i][2], r[2], f[i][1]);
        y += pm3r_mul64_diff(r[2], f[i][0], r[0], f[i][2]);
        z += pm3r_mul64_diff(r[0], f[i][1], r[1], f[i][0]);
    }
    v[0] = pm3r_shr_chk(x, 25, ovf);
    v[1] = pm3r_shr_chk(y, 25, ovf);
    v[2] = pm3r_shr_chk(z, 25, ovf);
}

pm3r_status pm3r_ff_step_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             const pm3r_wrench_q31 *ext, pm3r_ff_q31 *out)
{
    pm3r_kin_state_q31 st;
    const pm3r_status status = pm3r_kin_run_q31(S, in, ext, 0, &st);
    if (status != PM3R_OK) {
        return status;
    }
    /* flags of the inlined arithmetic (ovf, in a register) and of the calls (ovf_calls) */
    uint32_t ovf = 0u, ovf_calls = 0u;
    int32_t tau_per_v[3][3], n_plat[3], v_ext[3] = { 0, 0, 0 };
    solve_rows(S, &st, tau_per_v, &ovf_calls);
    platform_moments(S, &st, n_plat, NULL, &ovf_calls);
    if (ext != NULL) {
        external_moment(&st, ext, v_ext, &ovf_calls);
    }
    int64_t tau64[3];
    int32_t f[PM3R_NUM_CHAINS][3];
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_const_q31 *C = &S->chain[i];
        const pm3r_chain_state_q31 *cs = &st.chain[i];
        const int32_t qdd = st.kin.qdd[i];
        /* pm3r_chain_rates_q31 formed this sum checked (the step is refused as OVERFLOW otherwise):
         * it fits, and is not checked again */
        int32_t sdd[3];
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            sdd[k] = (int32_t)((int64_t)cs->sdd_acc[k] + cs->sdd_vel[k]);
        }
        tau64[i] = strut_part(C, cs, qdd, sdd, cs->ws2, f[i], &ovf_calls);
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            f[i][k] = pm3r_narrow32((int64_t)f[i][k] + C->strut_grav_f[k], &ovf);
        }
        /* gravity's constant parts; slider m_sl (lead / 2 pi) qdd; screw and rotor I theta_dd */
        tau64[i] += (int64_t)C->strut_grav_tau + C->slider_grav_tau
                    + torque_of_acc(C->slider_tau_per_acc, qdd, &ovf)
                    + torque_of_acc(C->spin_tau_per_acc, qdd, &ovf);
    }
    int32_t vs[3], v[3];
    moment_sum(&st, (const int32_t(*)[3])f, vs, &ovf);
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        v[k] = pm3r_narrow32((int64_t)n_plat[k] + v_ext[k] + vs[k], &ovf);
    }
    /* every check first, then *out written once (the powers saturate, never fail) */
    int32_t tau[PM3R_NUM_CHAINS], dtheta[PM3R_NUM_CHAINS];
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        tau[i] = pm3r_narrow32(tau64[i] + torque_of_moment(tau_per_v[i], v, &ovf), &ovf);
        dtheta[i] = motor_rate(&S->chain[i], st.kin.qd[i], &ovf);
    }
    if ((ovf | ovf_calls) != 0u) {
        return PM3R_ERR_OVERFLOW;
    }
    out->kin = st.kin;
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        out->tau[i] = tau[i];
        out->power[i] = power_of(tau[i], dtheta[i]);
    }
    return PM3R_OK;
}

/* The full path stages its torques over the dead state, past the kinematics both begin with. */
_Static_assert(offsetof(pm3r_kin_state_q31, kin) == 0 && offsetof(pm3r_ff_full_q31, kin) == 0,
               "the kinematics lead both the state and the full results");

pm3r_status pm3r_ff_step_full_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                                  const pm3r_wrench_q31 *ext, pm3r_ff_full_q31 *out)
{
    /* The kinematic state is dead once the pieces are formed: the results take its place on
     * the stack (320 bytes fewer on a 2 KiB part). */
    union {
        pm3r_kin_state_q31 st;
        pm3r_ff_full_q31 res;
    } u;
    pm3r_kin_state_q31 *const stp = &u.st;
    const pm3r_status status = pm3r_kin_run_q31(S, in, ext, 1, stp);
    if (status != PM3R_OK) {
        return status;
    }
    /* flags of the inlined arithmetic (ovf, in a register) and of the calls (ovf_calls) */
    uint32_t ovf = 0u, ovf_calls = 0u;
    int32_t tau_per_v[3][3], n_acc[3], n_vel[3], v_ext[3] = { 0, 0, 0 };
    solve_rows(S, stp, tau_per_v, &ovf_calls);
    platform_moments(S, stp, n_acc, n_vel, &ovf_calls);
    if (ext != NULL) {
        external_moment(stp, ext, v_ext, &ovf_calls);
    }
    /* per chain: the pieces through c; the struts' moments summed over chains per cause */
    /* [acc, vel][i]: the strut's torque through c by cause (gravity's is the instance's
     * strut_grav_tau) */
    int32_t strut[2][PM3R_NUM_CHAINS];
    int32_t slider_acc[PM3R_NUM_CHAINS], slider_vel[PM3R_NUM_CHAINS];
    int32_t screw_acc[PM3R_NUM_CHAINS], screw_vel[PM3R_NUM_CHAINS];
    int32_t rotor_acc[PM3R_NUM_CHAINS], rotor_vel[PM3R_NUM_CHAINS];
    int32_t vs[3][3]; /* [acc, vel, grav][k]: the struts' moments in V */
    int32_t f[PM3R_NUM_CHAINS][3];  /* one cause's strut forces at a time */
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_const_q31 *C = &S->chain[i];
        const pm3r_chain_state_q31 *cs = &stp->chain[i];
        strut[0][i] = strut_part_acc(C, cs, cs->qdd_acc, cs->sdd_acc, f[i], &ovf_calls);
        slider_acc[i] = torque_of_acc(C->slider_tau_per_acc, cs->qdd_acc, &ovf);
        slider_vel[i] = torque_of_acc(C->slider_tau_per_acc, cs->qdd_vel, &ovf);
        screw_acc[i] = torque_of_acc(C->screw_tau_per_acc, cs->qdd_acc, &ovf);
        screw_vel[i] = torque_of_acc(C->screw_tau_per_acc, cs->qdd_vel, &ovf);
        rotor_acc[i] = torque_of_acc(C->rotor_tau_per_acc, cs->qdd_acc, &ovf);
        rotor_vel[i] = torque_of_acc(C->rotor_tau_per_acc, cs->qdd_vel, &ovf);
    }
    moment_sum(stp, (const int32_t(*)[3])f, vs[0], &ovf);
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_state_q31 *cs = &stp->chain[i];
        strut[1][i] = strut_part(&S->chain[i], cs, cs->qdd_vel, cs->sdd_vel, cs->ws2, f[i],
                                 &ovf_calls);
    }
    moment_sum(stp, (const int32_t(*)[3])f, vs[1], &ovf);
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            f[i][k] = S->chain[i].strut_grav_f[k];
        }
    }
    moment_sum(stp, (const int32_t(*)[3])f, vs[2], &ovf);
    /* The state is read no more but for its kinematics (its first member, bytes the staged
     * torques, which follow the results' own first member pm3r_kin_q31, do not touch): the
     * torques take the rest of its place. They are staged there and checked; only then are
     * they, the kinematics and the powers (which saturate, never fail) written to *out, each
     * once. */
    pm3r_ff_full_q31 *const resp = &u.res;
    /* the motor speeds (rad/s, Q18) are staged in the place of the powers they scale */
    int32_t *const dtheta = resp->power;
    PM3R_UNROLL3
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        dtheta[i] = motor_rate(&S->chain[i], stp->kin.qd[i], &ovf);
    }
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_const_q31 *C = &S->chain[i];
        const int64_t plat_acc = torque_of_moment(tau_per_v[i], n_acc, &ovf);
        const int64_t plat_vel = torque_of_moment(tau_per_v[i], n_vel, &ovf);
        const int64_t st_acc = (int64_t)strut[0][i] + torque_of_moment(tau_per_v[i], vs[0], &ovf);
        const int64_t st_vel = (int64_t)strut[1][i] + torque_of_moment(tau_per_v[i], vs[1], &ovf);
        const int64_t st_grav =
            (int64_t)C->strut_grav_tau + torque_of_moment(tau_per_v[i], vs[2], &ovf);
        const int32_t ext_t = torque_of_moment(tau_per_v[i], v_ext, &ovf);
        /* every piece is one (cause, body) pair; the tables are their exact sums, each
         * narrowed as it is formed (no table of 64-bit sums on the stack) */
        const int64_t c_acc = plat_acc + st_acc + slider_acc[i] + screw_acc[i] + rotor_acc[i];
        const int64_t c_vel = plat_vel + st_vel + slider_vel[i] + screw_vel[i] + rotor_vel[i];
        const int64_t c_grav = st_grav + C->slider_grav_tau;
        resp->tau_cause[PM3R_CAUSE_ACC][i] = pm3r_narrow32(c_acc, &ovf);
        resp->tau_cause[PM3R_CAUSE_VEL][i] = pm3r_narrow32(c_vel, &ovf);
        resp->tau_cause[PM3R_CAUSE_GRAV][i] = pm3r_narrow32(c_grav, &ovf);
        resp->tau_cause[PM3R_CAUSE_EXT][i] = ext_t;
        resp->tau[i] = pm3r_narrow32(c_acc + c_vel + c_grav + ext_t, &ovf);
        resp->tau_body[PM3R_BODY_PLATFORM][i] = pm3r_narrow32(plat_acc + plat_vel, &ovf);
        resp->tau_body[PM3R_BODY_STRUT][i] = pm3r_narrow32(st_acc + st_vel + st_grav, &ovf);
        resp->tau_body[PM3R_BODY_SLIDER][i] = pm3r_narrow32(
            (int64_t)slider_acc[i] + slider_vel[i] + C->slider_grav_tau, &ovf);
        resp->tau_body[PM3R_BODY_SCREW][i] = pm3r_narrow32((int64_t)screw_acc[i] + screw_vel[i],
                                                           &ovf);
        resp->tau_body[PM3R_BODY_ROTOR][i] = pm3r_narrow32((int64_t)rotor_acc[i] + rotor_vel[i],
                                                           &ovf);
        resp->tau_body[PM3R_BODY_EXT][i] = ext_t;
    }
    if ((ovf | ovf_calls) != 0u) {
        return PM3R_ERR_OVERFLOW;
    }
    out->kin = stp->kin;
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        PM3R_UNROLL6
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            out->tau_cause[c][i] = resp->tau_cause[c][i];
            out->power_cause[c][i] = power_of(resp->tau_cause[c][i], dtheta[i]);
        }
        PM3R_UNROLL6
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            out->tau_body[b][i] = resp->tau_body[b][i];
            out->power_body[b][i] = power_of(resp->tau_body[b][i], dtheta[i]);
        }
        out->tau[i] = resp->tau[i];
        out->power[i] = power_of(resp->tau[i], dtheta[i]);
    }
    return PM3R_OK;
}
