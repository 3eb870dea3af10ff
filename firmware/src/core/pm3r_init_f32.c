/* pm3r_init_f32.c: checks the machine parameters and precomputes the float core's constants. */
#include "pm3r/pm3r_core_f32.h"
#include "pm3r_math_f32.h"

#include <stddef.h>

/* |e.e - 1| allowed for a unit vector: a few float ulps of a vector normalised in double and
 * rounded to float (each component off by <= 2^-25 relative) lands within 1.2e-7. */
#define UNIT_TOLERANCE 1.0e-6f

static int finite_vec(const float *v, int n)
{
    for (int k = 0; k < n; ++k) {
        if (!__builtin_isfinite(v[k])) {
            return 0;
        }
    }
    return 1;
}

/* x > 0 and finite (NaN fails the first test, +inf the second). */
static int positive(float x)
{
    return x > 0.0f && __builtin_isfinite(x);
}

static int chain_ok(const pm3r_chain_params_f32 *c)
{
    if (!finite_vec(c->a, 3) || !finite_vec(c->b, 3) || !finite_vec(c->d, 3)
        || !finite_vec(c->e, 3)) {
        return 0;
    }
    if (__builtin_fabsf(pm3r_dot3_f32(c->e, c->e) - 1.0f) > UNIT_TOLERANCE) {
        return 0;
    }
    /* a_i = 0 would leave the chain no lever on the platform: det M = 0 at every pose. */
    if (!(pm3r_dot3_f32(c->a, c->a) > 0.0f)) {
        return 0;
    }
    if (!positive(c->strut_length) || !positive(c->strut_mass) || !positive(c->strut_inertia_t)
        || !positive(c->strut_inertia_a) || !positive(c->slider_mass) || !positive(c->lead)
        || !positive(c->screw_inertia) || !positive(c->rotor_inertia)) {
        return 0;
    }
    /* the strut's centre of mass lies between its ends C_i (0) and A_i (l), as the reference
     * requires */
    if (!(c->strut_com > 0.0f && c->strut_com < c->strut_length)) {
        return 0;
    }
    if (!__builtin_isfinite(c->stroke_min) || !__builtin_isfinite(c->stroke_max)
        || !(c->stroke_min < c->stroke_max)) {
        return 0;
    }
    return 1;
}

static int limits_ok(const pm3r_limits_f32 *L)
{
    if (!(L->inverse_index_min > 0.0f && L->inverse_index_min < 1.0f)
        || !(L->direct_index_min > 0.0f && L->direct_index_min < 1.0f)) {
        return 0;
    }
    /* the fast sine/cosine is accurate up to PM3R_PHI_RANGE_F32 */
    if (!positive(L->phi_max) || L->phi_max > PM3R_PHI_RANGE_F32) {
        return 0;
    }
    return positive(L->dphi_max) && positive(L->ddphi_max) && positive(L->dddphi_max)
        && positive(L->force_max) && positive(L->moment_max) && positive(L->point_max);
}

/* A rigid body's inertia about a point: symmetric, positive definite (Sylvester: the leading
 * principal minors are positive), and with principal moments that obey the triangle inequality
 * I_1 + I_2 >= I_3. The last holds exactly when J = (tr I / 2) E - I, the body's second moment
 * of mass sum m r r^T, is positive semidefinite: all its principal minors >= 0, here with a
 * slack of a few float roundings so that a flat body (J singular) is not refused by rounding. */
static int inertia_ok(const float I[3][3])
{
    for (int r = 0; r < 3; ++r) {
        if (!finite_vec(I[r], 3)) {
            return 0;
        }
    }
    if (I[0][1] != I[1][0] || I[0][2] != I[2][0] || I[1][2] != I[2][1]) {
        return 0;
    }
    const float minor2 = I[0][0] * I[1][1] - I[0][1] * I[1][0];
    float cof[3];
    pm3r_cross3_f32(cof, I[1], I[2]);
    const float det = pm3r_dot3_f32(I[0], cof);
    if (!(I[0][0] > 0.0f && minor2 > 0.0f && det > 0.0f)) {
        return 0;
    }
    const float half_tr = 0.5f * (I[0][0] + I[1][1] + I[2][2]);
    float J[3][3];
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            J[r][c] = (r == c ? half_tr : 0.0f) - I[r][c];
        }
    }
    const float slack = 1.0e-6f * half_tr; /* kg*m^2 */
    const float slack2 = slack * half_tr, slack3 = slack2 * half_tr;
    pm3r_cross3_f32(cof, J[1], J[2]);
    const float det_j = pm3r_dot3_f32(J[0], cof);
    return J[0][0] >= -slack && J[1][1] >= -slack && J[2][2] >= -slack
        && J[0][0] * J[1][1] - J[0][1] * J[1][0] >= -slack2
        && J[0][0] * J[2][2] - J[0][2] * J[2][0] >= -slack2
        && J[1][1] * J[2][2] - J[1][2] * J[2][1] >= -slack2 && det_j >= -slack3;
}

pm3r_status pm3r_init_f32(pm3r_instance_f32 *S, const pm3r_params_f32 *params)
{
    if (S == NULL || params == NULL) {
        return PM3R_ERR_PARAM;
    }
    const pm3r_params_f32 *P = params;
    if (!finite_vec(P->h, 3) || !finite_vec(P->gravity, 3) || !inertia_ok(P->platform_inertia)
        || !limits_ok(&P->limits)) {
        return PM3R_ERR_PARAM;
    }
    float direct_scale = 1.0f; /* m^6, prod_i |a_i| l_i */
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        if (!chain_ok(&P->chain[i])) {
            return PM3R_ERR_PARAM;
        }
        direct_scale *= __builtin_sqrtf(pm3r_dot3_f32(P->chain[i].a, P->chain[i].a))
                      * P->chain[i].strut_length;
    }
    /* a machine so small (or so large) that float cannot scale its determinant */
    if (!positive(direct_scale) || !positive(1.0f / direct_scale)) {
        return PM3R_ERR_PARAM;
    }

    /* Every check passed: fill S. */
    for (int k = 0; k < 3; ++k) {
        S->strut_first_moment[k] = 0.0f;
        S->gravity[k] = P->gravity[k];
        for (int j = 0; j < 3; ++j) {
            S->platform_inertia[k][j] = P->platform_inertia[k][j];
        }
    }
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_chain_params_f32 *c = &P->chain[i];
        pm3r_chain_const_f32 *C = &S->chain[i];
        const float l = c->strut_length;
        const float k_g = c->strut_com / l; /* l_g / l */
        float hbd[3];                       /* m, h - b_i - d_i */
        for (int k = 0; k < 3; ++k) {
            C->a[k] = c->a[k];
            C->e[k] = c->e[k];
            hbd[k] = P->h[k] - (c->b[k] + c->d[k]);
        }
        const float e_hbd = pm3r_dot3_f32(C->e, hbd);
        for (int k = 0; k < 3; ++k) {
            C->hbd_perp[k] = hbd[k] - e_hbd * C->e[k];
        }
        C->q_offset = e_hbd - l;
        C->strut_length = l;
        C->inv_l = 1.0f / l;
        C->l2 = l * l;
        const float inv_l2 = 1.0f / C->l2;  /* 1/m^2 */
        C->slider_mass = c->slider_mass;
        C->rad_per_m = PM3R_TWO_PI_F32 / c->lead;
        C->m_per_rev = c->lead / PM3R_TWO_PI_F32;
        C->stroke_min = c->stroke_min;
        C->stroke_max = c->stroke_max;
        const float e_g = pm3r_dot3_f32(C->e, P->gravity); /* m/s^2 */
        C->strut_grav_c = (1.0f - k_g) * c->strut_mass * e_g;
        C->slider_grav_c = c->slider_mass * e_g;
        const float rot_mass = c->strut_inertia_t * inv_l2; /* kg, B = I_t / l^2 */
        C->strut_rot_mass_l2 = rot_mass * inv_l2;
        C->strut_p_qdd = -c->strut_mass * k_g;
        C->strut_p_udd = -(c->strut_mass * k_g * k_g + rot_mass);
        C->strut_c_qdd = -c->strut_mass * (1.0f - k_g);
        C->strut_c_eudd = rot_mass - c->strut_mass * k_g * (1.0f - k_g);
        C->spin_screw = C->rad_per_m * C->rad_per_m * c->screw_inertia;
        C->spin_rotor = C->rad_per_m * C->rad_per_m * c->rotor_inertia;
        C->c_qdd_all = C->strut_c_qdd - (c->slider_mass + (C->spin_screw + C->spin_rotor));
        C->grav_c_all = C->strut_grav_c + C->slider_grav_c;
        pm3r_axpy3_f32(S->strut_first_moment, k_g * c->strut_mass, c->a);
        for (int k = 0; k < 3; ++k) {
            C->strut_grav_f[k] = k_g * c->strut_mass * P->gravity[k];
        }
    }
    S->inv_direct_scale = 1.0f / direct_scale;
    S->limits = P->limits;
    return PM3R_OK;
}
