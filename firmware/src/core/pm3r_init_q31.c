/* pm3r_init_q31.c: checks the machine parameters against the fixed-point envelope
 * (pm3r_core_q31.h) and precomputes the q31 core's constants, in integers only. */
#include "pm3r/pm3r_core_q31.h"
#include "pm3r_math_q31.h"

#include <stddef.h>

PM3R_POISON_FLOAT

#define LEN_1M ((int32_t)1 << PM3R_QF_LEN)          /* 1 m, Q28 */
#define LEN_1CM ((int32_t)2684355)                  /* 1 cm, Q28 (0.01 * 2^28, rounded up) */
#define LEN_2CM ((int32_t)5368710)                  /* 2 cm, Q28 */
#define LEN_64TH ((int32_t)1 << 22)                 /* 1/64 m, Q28 */
#define UNIT_64TH ((int32_t)1 << 24)                /* 1/64, Q30 */
#define LEAD_MIN ((int32_t)214748)                  /* 0.8 mm, Q28: 2 pi / lead < 8192 rad/m */
#define LEAD_MAX ((int32_t)209379655)               /* 0.78 m, Q28: lead / 2 pi < 0.125 m */
#define HALF_SCALE ((int32_t)1 << 30)               /* half of any int32 format */
#define UNIT_SQ ((int64_t)1 << 60)                  /* 1, Q60 */
/* |e.e - 1| allowed: 2^-20 (1e-6), well above the rounding of a unit vector to Q30 (3 2^-30) */
#define UNIT_SQ_TOL ((int64_t)1 << 40)
#define TWO_PI_Q29 ((int64_t)3373259426)            /* 2 pi, Q29 */
#define INV_TWO_PI_Q32 ((int64_t)683565276)         /* 1 / (2 pi), Q32 */

static int within3(const int32_t v[3], int32_t lim)
{
    for (int k = 0; k < 3; ++k) {
        if (v[k] > lim || v[k] < -lim) {
            return 0;
        }
    }
    return 1;
}

static int in_range(int32_t v, int32_t lo, int32_t hi)
{
    return v >= lo && v <= hi;
}

static int chain_ok(const pm3r_chain_params_q31 *c)
{
    if (!within3(c->a, LEN_1M) || !within3(c->b, LEN_1M) || !within3(c->d, LEN_1M)) {
        return 0;
    }
    const int64_t ee = pm3r_dot3_64(c->e, c->e);
    if (ee > UNIT_SQ + UNIT_SQ_TOL || ee < UNIT_SQ - UNIT_SQ_TOL) {
        return 0;
    }
    /* |a| in [1 cm, 1 m]: a_i = 0 would leave the chain no lever (det M = 0 everywhere) */
    const int64_t aa = pm3r_dot3_64(c->a, c->a); /* Q56 */
    if (aa > (int64_t)1 << 56 || aa < pm3r_mul64(LEN_1CM, LEN_1CM)) {
        return 0;
    }
    if (!in_range(c->strut_length, LEN_2CM, LEN_1M) || !in_range(c->lead, LEAD_MIN, LEAD_MAX)) {
        return 0;
    }
    if (c->strut_mass <= 0 || c->strut_inertia_t <= 0 || c->strut_inertia_a <= 0
        || c->slider_mass <= 0 || c->screw_inertia <= 0 || c->rotor_inertia <= 0) {
        return 0;
    }
    /* the strut's centre of mass lies strictly between its ends C_i (0) and A_i (l), as the
     * float core and the reference require (docs/params.md) */
    if (c->strut_com <= 0 || c->strut_com >= c->strut_length) {
        return 0;
    }
    return c->stroke_min < c->stroke_max;
}

static int limits_ok(const pm3r_limits_q31 *L)
{
    const int32_t one = (int32_t)1 << PM3R_QF_UNIT;
    if (!(L->inverse_index_min > 0 && L->inverse_index_min < one)
        || !(L->direct_index_min >= UNIT_64TH && L->direct_index_min < one)) {
        return 0;
    }
    const int32_t lim[7] = { L->phi_max, L->dphi_max, L->ddphi_max, L->dddphi_max,
                             L->force_max, L->moment_max, L->point_max };
    for (int k = 0; k < 7; ++k) {
        if (!in_range(lim[k], 1, HALF_SCALE)) {
            return 0;
        }
    }
    return 1;
}

/* Constants of one chain; returns 0 when one of them leaves its format. */
static int chain_const(const pm3r_params_q31 *P, const pm3r_chain_params_q31 *c,
                       pm3r_chain_const_q31 *C)
{
    uint32_t ovf = 0u;
    for (int k = 0; k < 3; ++k) {
        C->a[k] = c->a[k];
        C->e[k] = c->e[k];
        C->hbd[k] = P->h[k] - c->b[k] - c->d[k]; /* within 3 m */
    }
    C->stroke_min = c->stroke_min;
    C->stroke_max = c->stroke_max;
    C->strut_length = c->strut_length;
    /* u.e >= l inverse_index_min >= 1/64 m at every pose the guard passes: 1/(u.e) <= 64 /m */
    if (pm3r_mul64(c->strut_length, P->limits.inverse_index_min) < (int64_t)LEN_64TH << 30) {
        return 0;
    }
    /* 1/l (Q20), 1/l^2 (Q18) and 1/(|a| l) (Q18): l >= 2 cm and |a| >= 1 cm bound them */
    C->inv_l = pm3r_recip_q_chk((uint32_t)c->strut_length, PM3R_QF_LEN, 20, &ovf);
    const uint32_t l2 = (uint32_t)(pm3r_mul64(c->strut_length, c->strut_length) >> 28); /* Q28 */
    C->inv_l2 = pm3r_recip_q_chk(l2, 28, 18, &ovf);
    const uint32_t a_norm = pm3r_isqrt_u64((uint64_t)pm3r_dot3_64(c->a, c->a)); /* Q28 */
    const uint32_t al = (uint32_t)(((uint64_t)a_norm * (uint64_t)c->strut_length) >> 26); /* Q30 */
    C->inv_al = pm3r_recip_q_chk(al, 30, 18, &ovf);
    /* k = l_g / l and I_t / l^2 through 1/l with 30 significant bits */
    pm3r_scale_q31 inv_l = pm3r_recip_u32((uint32_t)c->strut_length);
    inv_l.e -= PM3R_QF_LEN;
    const pm3r_scale_q31 inv_l2 = pm3r_scale_mul(inv_l, inv_l);
    const int32_t k_g = pm3r_mul_scale(c->strut_com, PM3R_QF_LEN, inv_l, PM3R_QF_UNIT, &ovf);
    C->strut_it_over_l2 =
        pm3r_mul_scale(c->strut_inertia_t, PM3R_QF_INERTIA, inv_l2, PM3R_QF_MASS, &ovf);
    const int32_t k_mass = pm3r_mulq(k_g, c->strut_mass, 30); /* m_s k, k <= 1 */
    C->strut_f_mass = pm3r_narrow32(
        (int64_t)pm3r_mulq(k_g, k_mass, 30) + C->strut_it_over_l2, &ovf);
    C->strut_e_mass = pm3r_narrow32((int64_t)k_mass - C->strut_f_mass, &ovf);
    /* lead / 2 pi: Q28 x Q32 -> Q34, below 0.125 m so it fits */
    C->m_per_rev = (int32_t)((c->lead * INV_TWO_PI_Q32) >> 26);
    /* the strut's torque coefficients, kg x m/rad: Q23 x Q34 -> Q26, each within 2^30 raw so
     * that the step's sum of their three products fits int64 */
    const int32_t m_1k = pm3r_narrow32((int64_t)c->strut_mass - k_mass, &ovf); /* m_s (1-k) */
    C->strut_tau_qdd = pm3r_narrow_half(pm3r_rnd64(pm3r_mul64(m_1k, C->m_per_rev), 31), &ovf);
    C->strut_tau_eu =
        pm3r_narrow_half(pm3r_rnd64(pm3r_mul64(C->strut_e_mass, C->m_per_rev), 31), &ovf);
    C->strut_tau_w2 =
        pm3r_narrow_half(-pm3r_rnd64(pm3r_mul64(C->strut_it_over_l2, C->m_per_rev), 31), &ovf);
    /* 2 pi / lead in Q18: 1/lead_raw = m 2^-e, so 2 pi / lead = 2 pi 2^28 m 2^-e */
    const pm3r_scale_q31 inv_lead = pm3r_recip_u32((uint32_t)c->lead);
    C->rad_per_m = pm3r_narrow32((TWO_PI_Q29 * (int64_t)inv_lead.m) >> (inv_lead.e - 17), &ovf);
    /* kg x m/rad: Q23 x Q34 -> Q26; kg m^2 x rad/m: Q29 x Q18 -> Q26 */
    C->slider_tau_per_acc =
        pm3r_narrow32(pm3r_rnd64(pm3r_mul64(c->slider_mass, C->m_per_rev), 31), &ovf);
    C->screw_tau_per_acc =
        pm3r_narrow32(pm3r_rnd64(pm3r_mul64(c->screw_inertia, C->rad_per_m), 21), &ovf);
    C->rotor_tau_per_acc =
        pm3r_narrow32(pm3r_rnd64(pm3r_mul64(c->rotor_inertia, C->rad_per_m), 21), &ovf);
    C->spin_tau_per_acc =
        pm3r_narrow32((int64_t)C->screw_tau_per_acc + C->rotor_tau_per_acc, &ovf);
    /* gravity: W = m_s g (kg x m/s^2: Q23 x Q22 -> Q14 N) */
    int32_t w[3];
    for (int k = 0; k < 3; ++k) {
        w[k] = pm3r_narrow32(pm3r_mul64(c->strut_mass, P->gravity[k]) >> 31, &ovf);
        C->strut_grav_f[k] = pm3r_mulq(k_g, w[k], 30);
    }
    const int32_t ew = pm3r_narrow32(pm3r_dot3_64(c->e, w) >> 30, &ovf);
    const int32_t cw = pm3r_mulq(((int32_t)1 << PM3R_QF_UNIT) - k_g, ew, 30); /* (1 - k) e.W */
    C->strut_grav_tau = pm3r_narrow32(-pm3r_rnd64(pm3r_mul64(C->m_per_rev, cw), 27), &ovf);
    const int32_t eg = pm3r_narrow32(pm3r_dot3_64(c->e, P->gravity) >> 30, &ovf); /* Q22 */
    C->slider_grav_tau =
        pm3r_narrow32(-pm3r_rnd64(pm3r_mul64(C->slider_tau_per_acc, eg), 27), &ovf);
    return ovf == 0u;
}

pm3r_status pm3r_init_q31(pm3r_instance_q31 *S, const pm3r_params_q31 *params)
{
    if (S == NULL || params == NULL || !within3(params->h, LEN_1M) || !limits_ok(&params->limits)) {
        return PM3R_ERR_PARAM;
    }
    for (int j = 0; j < 3; ++j) {
        if (!within3(params->platform_inertia[j], HALF_SCALE)
            || params->platform_inertia[j][j] <= 0) {
            return PM3R_ERR_PARAM;
        }
    }
    pm3r_instance_q31 tmp;
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        if (!chain_ok(&params->chain[i]) || !chain_const(params, &params->chain[i], &tmp.chain[i])) {
            return PM3R_ERR_PARAM;
        }
    }
    for (int j = 0; j < 3; ++j) {
        for (int k = 0; k < 3; ++k) {
            tmp.platform_inertia[j][k] = params->platform_inertia[j][k];
        }
    }
    tmp.limits = params->limits;
    *S = tmp;
    return PM3R_OK;
}
