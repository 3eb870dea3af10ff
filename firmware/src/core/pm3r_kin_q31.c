/* pm3r_kin_q31.c: input checks, attitude, inverse kinematics to jerk and the guard, in fixed
 * point; and pm3r_ik_step_q31. Formats are those of pm3r_core_q31.h; each product's shift is
 * written as (format in) -> (format out). */
#include "pm3r_kin_q31.h"
#include "pm3r_math_q31.h"

#include <stddef.h>

PM3R_POISON_FLOAT

/* A chain's rates as a function of its own on ARMv6-M: inlined into the kinematics, their
 * values spill from its eight low registers in one large frame (measured: out of line, the
 * M0+ full path 28,176 -> 27,986 instructions, 276 bytes less flash, 68 less stack); on
 * ARMv7-M inlined is faster (out of line +24, and 116 bytes more stack). */
#if defined(__ARM_ARCH_6M__)
#define PM3R_V6M_NOINLINE PM3R_NOINLINE
#define PM3R_V6M_SPLIT 1
#else
#define PM3R_V6M_NOINLINE
#define PM3R_V6M_SPLIT 0
#endif

/* |v_k| <= lim for every k. init keeps every limit in [1, 2^30], so 2 lim fits uint32 and
 * |v| <= lim <=> v + lim in [0, 2 lim], tested as one unsigned compare: v + lim as an integer
 * lies in (-2^31, 2^31 + 2^30), so its value mod 2^32 falls in [0, 2 lim] only when the
 * integer itself does (negative sums map above 2^31 >= 2 lim). The && chain stops at the first
 * value past its limit (a load, an add, a compare and a branch a value). */
PM3R_INLINE int within3(const int32_t v[3], int32_t lim)
{
    const uint32_t l = (uint32_t)lim, w = 2u * l;
    return (uint32_t)v[0] + l <= w && (uint32_t)v[1] + l <= w && (uint32_t)v[2] + l <= w;
}

/* The input checks: PM3R_OK or INPUT_LIMIT (an int32 is always finite). */
static pm3r_status check_inputs(const pm3r_limits_q31 *L, const pm3r_setpoint_q31 *in,
                                const pm3r_wrench_q31 *ext)
{
    int ok = within3(in->phi, L->phi_max) && within3(in->dphi, L->dphi_max)
          && within3(in->ddphi, L->ddphi_max) && within3(in->dddphi, L->dddphi_max);
    if (ext != NULL) {
        ok = ok && within3(ext->force, L->force_max) && within3(ext->moment, L->moment_max)
          && within3(ext->point, L->point_max);
    }
    return ok ? PM3R_OK : PM3R_ERR_INPUT_LIMIT;
}

/* omega, alpha and jerk by the exact map. With ex = Rz Ry x (R's first column), ey = Rz y,
 * xz = Rz x and B = ey x ex = -(cz sy, sz sy, cy), differentiating
 *   omega = dx ex + dy ey + dz z   (d ey/dt = dz z x ey = -dz xz,
 *                                   d ex/dt = (dz z + dy ey) x ex = dz cy ey + dy B)
 * gives
 *   alpha = ddx ex + (ddy + dx dz cy) ey + ddz z + dx dy B - dy dz xz
 *   jerk  = (dddx - dx dy^2) ex
 *         + (dddy + (2 ddx dz + dx ddz) cy - 2 dx dy dz sy - dy dz^2) ey + dddz z
 *         + (2 ddx dy + dx ddy) B - (2 ddy dz + dy ddz + dx dz^2 cy) xz
 * (z x ex = cy ey, xz x ex = sy ey, ey x B = -ex, z x B = -sy ey). The inputs are within half
 * their formats (init's envelope), so each rate or acceleration product is <= 2^60 and sums of
 * five fit int64. */
static void attitude(const pm3r_setpoint_q31 *in, pm3r_kin_state_q31 *st, pm3r_q_angjerk jerk[3],
                     uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    pm3r_q_unit sx, cx, sy, cy, sz, cz;
    pm3r_sincos_q31(in->phi[0], &sx, &cx);
    pm3r_sincos_q31(in->phi[1], &sy, &cy);
    pm3r_sincos_q31(in->phi[2], &sz, &cz);
    /* R = Rz Ry Rx; every entry a product of unit factors (Q30 x Q30 -> Q30), |.| <= 1 */
    const int32_t czsy = pm3r_mulq(cz, sy, 30), szsy = pm3r_mulq(sz, sy, 30);
    int32_t(*R)[3] = st->R;
    R[0][0] = pm3r_mulq(cz, cy, 30);
    R[0][1] = (int32_t)(pm3r_mul64_diff(czsy, sx, sz, cx) >> 30);
    R[0][2] = (int32_t)(pm3r_mul64_sum(czsy, cx, sz, sx) >> 30);
    R[1][0] = pm3r_mulq(sz, cy, 30);
    R[1][1] = (int32_t)(pm3r_mul64_sum(szsy, sx, cz, cx) >> 30);
    R[1][2] = (int32_t)(pm3r_mul64_diff(szsy, cx, cz, sx) >> 30);
    R[2][0] = -sy;
    R[2][1] = pm3r_mulq(cy, sx, 30);
    R[2][2] = pm3r_mulq(cy, cx, 30);

    const int32_t dx = in->dphi[0], dy = in->dphi[1], dz = in->dphi[2];       /* Q25 */
    const int32_t ddx = in->ddphi[0], ddy = in->ddphi[1], ddz = in->ddphi[2]; /* Q20 */

    /* omega, Q25 x Q30 -> Q25 */
    st->omega[0] = pm3r_shr_chk(pm3r_mul64_diff(dx, R[0][0], dy, sz), 30, ovf);
    st->omega[1] = pm3r_shr_chk(pm3r_mul64_sum(dx, R[1][0], dy, cz), 30, ovf);
    st->omega[2] = pm3r_narrow32((int64_t)dz + (pm3r_mul64(dx, R[2][0]) >> 30), ovf);

    /* rate products, Q25 x Q25 -> Q20 (rad^2/s^2), each <= 32^2 = 2^30 raw */
    const int32_t pxy = pm3r_mulq(dx, dy, 30), pxz = pm3r_mulq(dx, dz, 30);
    const int32_t pyz = pm3r_mulq(dy, dz, 30);
    const int32_t pxzcy = pm3r_mulq(pxz, cy, 30); /* Q20 */
    /* alpha, Q20 x Q30 -> Q20 */
    st->alpha[0] = pm3r_shr_chk(pm3r_mul64_diff(ddx, R[0][0], ddy, sz)
                                - pm3r_mul64_sum(pxzcy, sz, pxy, czsy)
                                - pm3r_mul64(pyz, cz), 30, ovf);
    st->alpha[1] = pm3r_shr_chk(pm3r_mul64_sum(ddx, R[1][0], ddy, cz)
                                + pm3r_mul64_diff(pxzcy, cz, pxy, szsy)
                                - pm3r_mul64(pyz, sz), 30, ovf);
    st->alpha[2] = pm3r_narrow32((int64_t)ddz
                              + (pm3r_mul64_diff(ddx, R[2][0], pxy, cy) >> 30), ovf);

    /* jerk coefficients in Q44 (products Q45 halved, a pair at a time, so that five of them
     * fit: each product <= 2^60, a pair <= 2^61), then Q15 */
    const int32_t dzcy = pm3r_mulq(dz, cy, 30), dzsy = pm3r_mulq(dz, sy, 30); /* Q25 */
    const int32_t ddzcy = pm3r_mulq(ddz, cy, 30);                            /* Q20 */
    const int64_t j_ex = (int64_t)in->dddphi[0] * (1 << 29) - (pm3r_mul64(pxy, dy) >> 1);
    const int64_t j_ey = (int64_t)in->dddphi[1] * (1 << 29) + pm3r_mul64_diff(ddx, dzcy, pxy, dzsy)
                         + (pm3r_mul64_diff(dx, ddzcy, pyz, dz) >> 1);
    const int64_t j_b = pm3r_mul64(ddx, dy) + (pm3r_mul64(dx, ddy) >> 1);
    const int64_t j_xz = -pm3r_mul64(ddy, dz) - (pm3r_mul64_sum(dy, ddz, pxz, dzcy) >> 1);
    const int32_t cex = pm3r_rnd_chk(j_ex, 29, ovf); /* Q44 -> Q15 */
    const int32_t cey = pm3r_rnd_chk(j_ey, 29, ovf);
    const int32_t cb = pm3r_rnd_chk(j_b, 29, ovf);
    const int32_t cxz = pm3r_rnd_chk(j_xz, 29, ovf);
    /* jerk = sum of coefficient x frame vector, Q15 x Q30 = Q45 (each <= 2^61, a pair
     * <= 2^62), halved a pair at a time -> Q44 -> Q15 */
    jerk[0] = pm3r_rnd_chk((pm3r_mul64_diff(cex, R[0][0], cey, sz) >> 1)
                           - (pm3r_mul64_diff(cb, czsy, cxz, cz) >> 1), 29, ovf);
    jerk[1] = pm3r_rnd_chk((pm3r_mul64_sum(cex, R[1][0], cey, cz) >> 1)
                           - (pm3r_mul64_diff(cb, szsy, cxz, sz) >> 1), 29, ovf);
    jerk[2] = pm3r_narrow32((int64_t)in->dddphi[2]
                         + pm3r_rnd64(pm3r_mul64_diff(cex, R[2][0], cb, cy) >> 1, 29), ovf);
    *ovf_out |= o_;
}

/* Chain positions: r, u, ue, q. Returns 0, or 1 when the chain cannot be assembled. All values
 * are bounded by the geometry envelope (components of h, a, b, d within 1 m, l <= 1 m):
 * |r| = |a| <= 1 m, |s| <= 4 m * sqrt(3) < 8 m, so nothing here needs a check. */
static int chain_position(const pm3r_chain_const_q31 *C, const pm3r_q_unit R[3][3],
                          pm3r_chain_state_q31 *cs, pm3r_q_len *q)
{
    int32_t s[3], sp[3];
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        cs->r[k] = (int32_t)(pm3r_dot3_64(R[k], C->a) >> 30); /* Q30 x Q28 -> Q28 */
        s[k] = C->hbd[k] + cs->r[k];
    }
    const int32_t es = (int32_t)(pm3r_dot3_64(C->e, s) >> 30); /* Q28 */
    /* s_perp = s - (e.s) e; the discriminant is l^2 - |s_perp|^2 (no cancellation of
     * (e.s)^2 - s.s); a component beyond l already makes it negative. */
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        sp[k] = s[k] - pm3r_mulq(es, C->e[k], 30);
        if (sp[k] > C->strut_length || sp[k] < -C->strut_length) {
            return 1;
        }
    }
    const int64_t disc =
        pm3r_mul64(C->strut_length, C->strut_length) - pm3r_dot3_64(sp, sp); /* Q56 */
    if (disc < 0) {
        return 1;
    }
    /* the root with w.e > 0: q = e.s - sqrt(disc), and then u.e = sqrt(disc) */
    cs->ue = (int32_t)pm3r_isqrt_u64_est((uint64_t)disc); /* Q56 -> Q28, within 4 LSB */
    *q = es - cs->ue;
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        cs->u[k] = sp[k] + pm3r_mulq(cs->ue, C->e[k], 30); /* u = s - q e = s_perp + ue e */
    }
    return 0;
}

/* Velocity, acceleration and jerk of one chain (docs/model.md; the paper's Eq. 6 and
 * derivatives), with the triple products u.(x x r) = x.(r x u) = x.m and u.(x x y) = x.(y x u):
 *   qd = omega.m / ue,  qdd = (alpha.m + ud.ud + omega.(sd x u)) / ue,
 *   qddd = (3 ud.udd + jerk.m + 2 alpha.(sd x u) + omega.(sdd x u)) / ue,
 * so that the numerators come from the inputs and m with few roundings. */
PM3R_V6M_NOINLINE static void pm3r_chain_rates_q31(const pm3r_chain_const_q31 *C,
                                                   const pm3r_kin_state_q31 *st,
                                                   const pm3r_q_angjerk jerk[3],
                                                   pm3r_chain_state_q31 *cs, int i, int split,
                                                   pm3r_kin_q31 *kin, uint32_t *ovf_out)
{
    /* overflow flags gathered in a register, written out once */
    uint32_t o_ = 0u;
    uint32_t *ovf = &o_;
    const int32_t *e = C->e;
    /* 1/ue in Q24 (1/m): the guard passed, so ue >= l inverse_index_min >= 1/64 m */
    const int32_t inv_ue = pm3r_recip_q_chk((uint32_t)cs->ue, PM3R_QF_LEN, 24, ovf);

    int32_t sd[3], sdd[3], sdxu[3], sddxu[3];
    pm3r_q_vel ud[3]; /* m/s */
    int32_t *sdd_acc = cs->sdd_acc, *sdd_vel = cs->sdd_vel;
    pm3r_cross_chk(st->omega, cs->r, 28, sd, ovf); /* Q25 x Q28 -> Q25 */
    /* m^2/s in Q28 (|m| <= 1 m^2, so the dot fits) */
    const int32_t num_qd = pm3r_shr_chk(pm3r_dot3_64(cs->m, st->omega), 27, ovf);
    const int32_t qd = pm3r_rnd_chk(pm3r_mul64(num_qd, inv_ue), 27, ovf); /* Q52 */
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        /* within +-32 m/s (2^30 raw): ud is the bounded factor of ud.sdd below */
        ud[k] = pm3r_narrow_half((int64_t)sd[k] - pm3r_mulq(qd, e[k], 30), ovf);
    }
    pm3r_cross_chk(st->alpha, cs->r, 26, sdd_acc, ovf); /* Q20 x Q28 -> Q22 */
    pm3r_cross_chk(st->omega, sd, 28, sdd_vel, ovf);    /* Q25 x Q25 -> Q22 */
    /* Q25 x Q28 -> Q25, m^2/s, within +-32 m^2/s: the bounded factor of alpha.sdxu */
    pm3r_cross_chk_half(sd, cs->u, 28, sdxu, ovf);

    /* numerators of qdd's parts, m^2/s^2: Q50 sums, then Q26. Each dot fits: m and sdxu are
     * within 2^30 a component, and so is ud (checked above), so ud.ud <= 3 2^60 and
     * ud.ud + omega.sdxu <= 3 2^60 + 3 2^61 < 2^63. */
    const int64_t udud = pm3r_dot3_64(ud, ud);                                    /* Q50 */
    const int32_t num_acc = pm3r_shr_chk(pm3r_dot3_64(cs->m, st->alpha), 24, ovf); /* Q50 */
    const int32_t num_vel = pm3r_shr_chk(udud + pm3r_dot3_64(sdxu, st->omega), 24, ovf);
    /* Q26 x Q24 = Q50 -> Q22 */
    const int32_t num = pm3r_narrow32((int64_t)num_acc + num_vel, ovf);
    const int32_t qdd = pm3r_rnd_chk(pm3r_mul64(num, inv_ue), 28, ovf);
    if (split || !PM3R_V6M_SPLIT) {
        /* the parts by cause, for the full path's decomposition: left out of the fast path on
         * ARMv6-M, where the product is a call (measured: the M0+ fast path 19,323 -> 19,190);
         * on ARMv7-M the test cost more than it saved (M3 full path +37, fast -18) */
        cs->qdd_acc = pm3r_rnd_chk(pm3r_mul64(num_acc, inv_ue), 28, ovf);
        cs->qdd_vel = pm3r_narrow32((int64_t)qdd - cs->qdd_acc, ovf);
    }
    /* |omega_strut|^2 = ud.ud / l^2 (u.ud = 0), 1/s^2 in Q22 */
    const int32_t udud22 = pm3r_shr_chk(udud, 28, ovf);
    cs->ws2 = pm3r_shr_chk(pm3r_mul64(udud22, C->inv_l2), 18, ovf); /* Q22 x Q18 -> Q22 */
    PM3R_UNROLL3
    for (int k = 0; k < 3; ++k) {
        sdd[k] = pm3r_narrow32((int64_t)sdd_acc[k] + sdd_vel[k], ovf);
    }

    /* qddd numerator in Q40, with ud.udd = ud.sdd - qdd (ud.e). Each dot is exact in int64
     * (one factor of each within 2^30 per component: ud, sdxu and sddxu are checked so,
     * |m| <= |a| l <= 1 m^2; so each dot is below 3 2^61) and cut to Q40 once; qdd (ud.e)
     * (at most 2^31 sqrt(3) 2^30) is cut on its own, as the sum with ud.sdd might not fit.
     * Q22 x Q28 -> Q22, m^2/s^2, within +-256 m^2/s^2: */
    pm3r_cross_chk_half(sdd, cs->u, 28, sddxu, ovf);
    const int32_t ud_e = pm3r_shr_chk(pm3r_dot3_64(e, ud), 30, ovf);     /* Q25 */
    const int64_t n3_ud = (pm3r_dot3_64(ud, sdd) >> 7)                 /* Q25 x Q22 -> Q40 */
                          - (pm3r_mul64(qdd, ud_e) >> 7);
    const int64_t n3_alpha = pm3r_dot3_64(sdxu, st->alpha) >> 5;        /* Q25 x Q20 -> Q40 */
    /* 3 n3_ud + 2 n3_alpha as sums (on ARMv6-M a 64-bit multiply by a constant is a call of
     * __aeabi_lmul) */
    const int64_t n3_2 = n3_ud + n3_alpha;
    const int64_t n3 = (pm3r_dot3_64(cs->m, jerk) >> 5)                 /* Q30 x Q15 -> Q40 */
                       + (pm3r_dot3_64(sddxu, st->omega) >> 7)          /* Q22 x Q25 -> Q40 */
                       + n3_2 + n3_2 + n3_ud;
    const int32_t num_qddd = pm3r_rnd_chk(n3, 20, ovf); /* Q20, m^2/s^3 */

    kin->qd[i] = qd;
    kin->qdd[i] = qdd;
    kin->qddd[i] = pm3r_rnd_chk(pm3r_mul64(num_qddd, inv_ue), 26, ovf); /* Q44 */
    *ovf_out |= o_;
}

pm3r_status pm3r_kin_run_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             const pm3r_wrench_q31 *ext, int split, pm3r_kin_state_q31 *st)
{
    if (check_inputs(&S->limits, in, ext) != PM3R_OK) {
        return PM3R_ERR_INPUT_LIMIT;
    }
    /* flags of the inlined arithmetic stay in a register (ovf); the called functions' go to
     * ovf_calls, whose address escapes */
    uint32_t ovf = 0u, ovf_calls = 0u;
    pm3r_q_angjerk jerk[3];
    attitude(in, st, jerk, &ovf_calls);

    /* positions of every chain first: the guard's verdicts go in order over all chains */
    int unreachable = 0;
    PM3R_UNROLL_CHAINS
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        unreachable |= chain_position(&S->chain[i], (const int32_t(*)[3])st->R, &st->chain[i],
                                      &st->kin.q[i]);
    }
    if (unreachable) {
        return PM3R_ERR_UNREACHABLE;
    }
    PM3R_UNROLL_CHAINS
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        if (st->kin.q[i] < S->chain[i].stroke_min || st->kin.q[i] > S->chain[i].stroke_max) {
            return PM3R_ERR_STROKE;
        }
    }
    /* inverse index = min_i ue_i / l_i (Q30) */
    int32_t inv_index = INT32_MAX;
    PM3R_UNROLL_CHAINS
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        /* ue <= l, so ue / l <= 1 (Q28 x Q20 -> Q30) */
        const int32_t w_e = pm3r_mulq(st->chain[i].ue, S->chain[i].inv_l, 18);
        inv_index = w_e < inv_index ? w_e : inv_index;
    }
    if (inv_index < S->limits.inverse_index_min) {
        return PM3R_ERR_INVERSE_SINGULAR;
    }
    /* rows of M: m = r x u (Q28 x Q28 -> Q30, |m| <= |a| l <= 1 m^2), normalised by |a| l:
     * n = m / (|a| l), |n| <= 1 (Q1.30) */
    pm3r_q_unit n[PM3R_NUM_CHAINS][3];
    PM3R_UNROLL_CHAINS
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        pm3r_chain_state_q31 *cs = &st->chain[i];
        pm3r_cross_chk(cs->r, cs->u, 26, cs->m, &ovf);
        PM3R_UNROLL3
        for (int k = 0; k < 3; ++k) {
            n[i][k] = pm3r_mulq(cs->m[k], S->chain[i].inv_al, 18); /* |n| <= 1: Q30 x Q18 */
        }
    }
    PM3R_UNROLL_CHAINS
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        /* (i, j, k) cyclic, without a division (a call of __aeabi_idivmod on ARMv6-M) */
        const int j = i == PM3R_NUM_CHAINS - 1 ? 0 : i + 1;
        const int k = i == 0 ? PM3R_NUM_CHAINS - 1 : i - 1;
        pm3r_cross_chk(n[j], n[k], 30, st->ncross[i], &ovf); /* unit vectors */
    }
    st->det = pm3r_shr_chk(pm3r_dot3_64(n[0], st->ncross[0]), 30, &ovf);
    const int32_t dir_index = (int32_t)(st->det < 0 ? -(int64_t)st->det : st->det);
    if (dir_index < S->limits.direct_index_min) {
        return PM3R_ERR_DIRECT_SINGULAR;
    }
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        pm3r_chain_rates_q31(&S->chain[i], st, jerk, &st->chain[i], i, split, &st->kin,
                             &ovf_calls);
    }
    if ((ovf | ovf_calls) != 0u) {
        return PM3R_ERR_OVERFLOW;
    }
    st->kin.inverse_index = inv_index;
    st->kin.direct_index = dir_index;
    return PM3R_OK;
}

pm3r_status pm3r_ik_step_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             pm3r_kin_q31 *out)
{
    pm3r_kin_state_q31 st;
    const pm3r_status status = pm3r_kin_run_q31(S, in, NULL, 0, &st);
    if (status == PM3R_OK) {
        *out = st.kin;
    }
    return status;
}
