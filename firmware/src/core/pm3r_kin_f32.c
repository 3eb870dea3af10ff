/* pm3r_kin_f32.c: the pose stage of the float core's kinematics (input checks, angular-velocity
 * map, positions, singularity guard; docs/model.md "Orientation and angular velocity" and
 * "Inverse kinematics"), and
 * pm3r_ik_step_f32.
 *
 * The per-chain stages are forced-inline functions called once per chain, so the compiled code
 * is straight-line with constant offsets whatever the loop-unrolling options of the build. */
#include "pm3r_kin_f32.h"

#include <stddef.h>

/* The bits of the largest finite float, shifted left by one: the bound of within3 that a NaN
 * or an infinity exceeds. */
#define FINITE_MAX_2 (0x7f7fffffu << 1)

/* |v[k]| <= the limit whose bits shifted left by one are lim2, for every k: shifting the bits
 * left by one drops the sign, and IEEE 754 orders non-negative floats like their bit patterns,
 * with an infinity and every NaN above each finite limit. The && chain is one load, compare and
 * branch a value on ARMv7-M (a compare of a shifted register). */
PM3R_INLINE int within3(const float v[3], uint32_t lim2)
{
    return (pm3r_bits_f32(v[0]) << 1) <= lim2 && (pm3r_bits_f32(v[1]) << 1) <= lim2
        && (pm3r_bits_f32(v[2]) << 1) <= lim2;
}

/* Which refusal a failed input check is: NOT_FINITE if any input is a NaN or an infinity,
 * else INPUT_LIMIT. Kept out of line, so that the check on the way through keeps nothing alive
 * for it. */
PM3R_NOINLINE static pm3r_status classify_refusal(const pm3r_setpoint_f32 *in,
                                                  const pm3r_wrench_f32 *ext)
{
    int finite = within3(in->phi, FINITE_MAX_2) && within3(in->dphi, FINITE_MAX_2)
              && within3(in->ddphi, FINITE_MAX_2) && within3(in->dddphi, FINITE_MAX_2);
    if (ext != NULL) {
        finite = finite && within3(ext->force, FINITE_MAX_2)
              && within3(ext->point, FINITE_MAX_2) && within3(ext->moment, FINITE_MAX_2);
    }
    return finite ? PM3R_ERR_INPUT_LIMIT : PM3R_ERR_NOT_FINITE;
}

/* The input checks: integer compares of the bit patterns, stopping at the first value past
 * its limit (NOT_FINITE and INPUT_LIMIT are told apart only on refusal). The limits were
 * checked positive and finite by pm3r_init_f32, so their bits need no masking. */
PM3R_INLINE pm3r_status check_inputs(const pm3r_limits_f32 *lim, const pm3r_setpoint_f32 *in,
                                     const pm3r_wrench_f32 *ext)
{
    int ok = within3(in->phi, pm3r_bits_f32(lim->phi_max) << 1)
          && within3(in->dphi, pm3r_bits_f32(lim->dphi_max) << 1)
          && within3(in->ddphi, pm3r_bits_f32(lim->ddphi_max) << 1)
          && within3(in->dddphi, pm3r_bits_f32(lim->dddphi_max) << 1);
    if (ext != NULL) {
        ok = ok && within3(ext->force, pm3r_bits_f32(lim->force_max) << 1)
          && within3(ext->point, pm3r_bits_f32(lim->point_max) << 1)
          && within3(ext->moment, pm3r_bits_f32(lim->moment_max) << 1);
    }
    if (ok) {
        return PM3R_OK;
    }
    return classify_refusal(in, ext);
}

/* Orientation R = Rz(phi_z) Ry(phi_y) Rx(phi_x) and the exact map from the Euler-angle rates to
 * the spatial angular velocity, acceleration and jerk (base frame):
 *   omega = dphi_z z + dphi_y Rz y + dphi_x Rz Ry x.
 * Written in the frame turned by Rz (which commutes with rotations about z):
 *   omega = Rz w + dz z,      w = [dx cy, dy, -dx sy],
 *   alpha = Rz a + ddz z,     a = dw/dt + dz (z x w),
 *   jerk  = Rz j + dddz z,    j = d2w/dt2 + ddz (z x w) + dz (z x dw/dt) + dz (z x a),
 * with z x v = [-v_y, v_x, 0], dx = dphi_x etc.; d/dt(Rz v) = Rz (dv/dt + dz z x v).
 * In platform axes, omega_b = R^T omega = Rx^T Ry^T (w + dz z) = [dx - sy dz,
 * cx dy + sx cy dz, -sx dy + cx cy dz] and alpha_b = R^T alpha = Rx^T Ry^T (a + ddz z). */
PM3R_INLINE void attitude(const pm3r_setpoint_f32 *in, pm3r_kin_state_f32 *st, float jerk[3])
{
    float *omega = st->omega, *alpha = st->alpha;
    float sn[3], cs[3];
    pm3r_sincos3_f32(in->phi, sn, cs);
    const float sx = sn[0], cx = cs[0], sy = sn[1], cy = cs[1], sz = sn[2], cz = cs[2];
    float (*R)[3] = st->R;
    const float sysx = sy * sx, sycx = sy * cx;
    R[0][0] = cz * cy;
    R[0][1] = PM3R_FMA_F32(cz, sysx, -(sz * cx));
    R[0][2] = PM3R_FMA_F32(cz, sycx, sz * sx);
    R[1][0] = sz * cy;
    R[1][1] = PM3R_FMA_F32(sz, sysx, cz * cx);
    R[1][2] = PM3R_FMA_F32(sz, sycx, -(cz * sx));
    R[2][0] = -sy;
    R[2][1] = cy * sx;
    R[2][2] = cy * cx;

    const float dx = in->dphi[0], dy = in->dphi[1], dz = in->dphi[2];
    const float ddx = in->ddphi[0], ddy = in->ddphi[1], ddz = in->ddphi[2];
    const float dddx = in->dddphi[0], dddy = in->dddphi[1], dddz = in->dddphi[2];

    /* rad/s, rad/s^2, rad/s^3 in the frame turned by Rz */
    const float w[3] = { dx * cy, dy, -dx * sy };
    const float dxdy = dx * dy;
    const float wd[3] = { PM3R_FMA_F32(ddx, cy, -(dxdy * sy)), ddy,
                          PM3R_FMA_F32(-ddx, sy, -(dxdy * cy)) };
    const float a[3] = { PM3R_FMA_F32(-dz, w[1], wd[0]), PM3R_FMA_F32(dz, w[0], wd[1]), wd[2] };
    const float mix = PM3R_FMA_F32(2.0f * ddx, dy, dx * ddy); /* d/dt (dx dy) + ddx dy */
    const float dxdy2 = dxdy * dy;
    const float wdd[3] = { PM3R_FMA_F32(dddx, cy, -PM3R_FMA_F32(mix, sy, dxdy2 * cy)), dddy,
                           PM3R_FMA_F32(dxdy2, sy, -PM3R_FMA_F32(dddx, sy, mix * cy)) };
    const float j[3] = { PM3R_FMA_F32(-ddz, w[1], PM3R_FMA_F32(-dz, wd[1] + a[1], wdd[0])),
                         PM3R_FMA_F32(ddz, w[0], PM3R_FMA_F32(dz, wd[0] + a[0], wdd[1])), wdd[2] };

    omega[0] = PM3R_FMA_F32(cz, w[0], -(sz * w[1]));
    omega[1] = PM3R_FMA_F32(sz, w[0], cz * w[1]);
    omega[2] = w[2] + dz;
    alpha[0] = PM3R_FMA_F32(cz, a[0], -(sz * a[1]));
    alpha[1] = PM3R_FMA_F32(sz, a[0], cz * a[1]);
    alpha[2] = a[2] + ddz;
    jerk[0] = PM3R_FMA_F32(cz, j[0], -(sz * j[1]));
    jerk[1] = PM3R_FMA_F32(sz, j[0], cz * j[1]);
    jerk[2] = j[2] + dddz;

    st->omega_b[0] = PM3R_FMA_F32(R[2][0], dz, dx);
    st->omega_b[1] = PM3R_FMA_F32(R[2][1], dz, cx * dy);
    st->omega_b[2] = PM3R_FMA_F32(R[2][2], dz, -(sx * dy));
    const float a2 = a[2] + ddz;
    const float t0 = PM3R_FMA_F32(cy, a[0], -(sy * a2)); /* Ry^T (a + ddz z) */
    const float t2 = PM3R_FMA_F32(sy, a[0], cy * a2);
    st->alpha_b[0] = t0;
    st->alpha_b[1] = PM3R_FMA_F32(cx, a[1], sx * t2);
    st->alpha_b[2] = PM3R_FMA_F32(-sx, a[1], cx * t2);
}

/* Position, first stage. With s = h - b - d + r (r = R a), s_perp = s - (e.s) e and
 * |u|^2 = |s_perp|^2 + (u.e)^2 = l^2, the branch with u.e > 0 is
 *   u.e = sqrt(l^2 - |s_perp|^2),  u = s_perp + (u.e) e,
 *   q = e.s - u.e = (e.(h-b-d) - l) + e.r + |s_perp|^2 / (l + u.e).
 * docs/model.md's q = e.s - sqrt((e.s)^2 - s.s + l^2) is the same root; this form never subtracts
 * two numbers near l, so q keeps the relative accuracy of its inputs. The discriminant
 * l^2 - |s_perp|^2 is negative when the chain cannot be assembled. */
typedef struct chain_pos {
    float er;      /* m, e.r */
    float sp[3];   /* m, s_perp */
    float p2;      /* m^2, |s_perp|^2 */
    float disc;    /* m^2, l^2 - |s_perp|^2 */
} chain_pos;

PM3R_INLINE void chain_position(const pm3r_chain_const_f32 *C, const float R[3][3],
                                pm3r_chain_state_f32 *ch, chain_pos *p)
{
    pm3r_mat3_mul_f32(ch->r, R, C->a);
    p->er = pm3r_dot3_f32(C->e, ch->r);
    p->sp[0] = PM3R_FMA_F32(-p->er, C->e[0], C->hbd_perp[0] + ch->r[0]);
    p->sp[1] = PM3R_FMA_F32(-p->er, C->e[1], C->hbd_perp[1] + ch->r[1]);
    p->sp[2] = PM3R_FMA_F32(-p->er, C->e[2], C->hbd_perp[2] + ch->r[2]);
    p->p2 = pm3r_dot3_f32(p->sp, p->sp);
    p->disc = C->l2 - p->p2;
}

PM3R_OPT_O2
pm3r_status pm3r_kin_run_f32(const pm3r_instance_f32 *restrict S,
                             const pm3r_setpoint_f32 *restrict in,
                             const pm3r_wrench_f32 *restrict ext, pm3r_kin_state_f32 *restrict st,
                             pm3r_kin_f32 *restrict kin)
{
    const pm3r_status status = check_inputs(&S->limits, in, ext);
    if (status != PM3R_OK) {
        return status;
    }
    float jerk[3]; /* rad/s^3 */
    attitude(in, st, jerk);

    pm3r_chain_state_f32 *ch0 = &st->chain[0], *ch1 = &st->chain[1], *ch2 = &st->chain[2];
    const pm3r_chain_const_f32 *C0 = &S->chain[0], *C1 = &S->chain[1], *C2 = &S->chain[2];
    chain_pos p0, p1, p2;
    chain_position(C0, st->R, ch0, &p0);
    chain_position(C1, st->R, ch1, &p1);
    chain_position(C2, st->R, ch2, &p2);
    if ((p0.disc < 0.0f) | (p1.disc < 0.0f) | (p2.disc < 0.0f)) {
        return PM3R_ERR_UNREACHABLE;
    }
    const float ue0 = __builtin_sqrtf(p0.disc), ue1 = __builtin_sqrtf(p1.disc),
                ue2 = __builtin_sqrtf(p2.disc);
    /* 1/(l_i + ue_i) from one reciprocal; each factor is at least l_i > 0 */
    const float den0 = C0->strut_length + ue0, den1 = C1->strut_length + ue1,
                den2 = C2->strut_length + ue2;
    const float den12 = den1 * den2;
    const float inv_den = 1.0f / (den0 * den12);
    const float q0 = PM3R_FMA_F32(p0.p2, den12 * inv_den, C0->q_offset + p0.er);
    const float q1 = PM3R_FMA_F32(p1.p2, den0 * den2 * inv_den, C1->q_offset + p1.er);
    const float q2 = PM3R_FMA_F32(p2.p2, den0 * den1 * inv_den, C2->q_offset + p2.er);
    /* q outside [min, max] exactly when (q - min)(max - q) < 0: the sign of a product is exact,
     * so one sign test per chain replaces two compares. */
    const uint32_t stroke_sign = pm3r_sign_bit_f32((q0 - C0->stroke_min) * (C0->stroke_max - q0))
                               | pm3r_sign_bit_f32((q1 - C1->stroke_min) * (C1->stroke_max - q1))
                               | pm3r_sign_bit_f32((q2 - C2->stroke_min) * (C2->stroke_max - q2));
    if (stroke_sign != 0u) {
        return PM3R_ERR_STROKE;
    }
    /* w.e per chain; the index is their least */
    const float we0 = ue0 * C0->inv_l, we1 = ue1 * C1->inv_l, we2 = ue2 * C2->inv_l;
    const float we01 = we0 < we1 ? we0 : we1;
    const float inverse_index = we01 < we2 ? we01 : we2;
    if (inverse_index < S->limits.inverse_index_min) {
        return PM3R_ERR_INVERSE_SINGULAR;
    }
    pm3r_madd3_f32(ch0->u, p0.sp, ue0, C0->e);
    pm3r_madd3_f32(ch1->u, p1.sp, ue1, C1->e);
    pm3r_madd3_f32(ch2->u, p2.sp, ue2, C2->e);
    ch0->ue = ue0;
    ch1->ue = ue1;
    ch2->ue = ue2;
    /* m_i = r_i x u_i, the rows of M = diag(u.e) Jq (m^2); mc_i = m_j x m_k (m^4);
     * det M = m_0.(m_1 x m_2) (m^6) */
    float mc0[3], mc1[3], mc2[3];
    float m0[3], m1[3], m2[3];
    pm3r_cross3_f32(m0, ch0->r, ch0->u);
    pm3r_cross3_f32(m1, ch1->r, ch1->u);
    pm3r_cross3_f32(m2, ch2->r, ch2->u);
    pm3r_cross3_f32(mc0, m1, m2);
    const float det = pm3r_dot3_f32(m0, mc0);
    const float direct_index = __builtin_fabsf(det) * S->inv_direct_scale;
    if (direct_index < S->limits.direct_index_min) {
        return PM3R_ERR_DIRECT_SINGULAR;
    }
    pm3r_cross3_f32(mc1, m2, m0);
    pm3r_cross3_f32(mc2, m0, m1);

    /* Accepted: from here on nothing can fail, and *kin is written. */
    kin->q[0] = q0;
    kin->q[1] = q1;
    kin->q[2] = q2;
    kin->inverse_index = inverse_index;
    kin->direct_index = direct_index;

    /* 1/ue_i and 1/det from one reciprocal; the guard has bounded all four away from 0 */
    const float ue01 = ue0 * ue1;
    const float inv_all = 1.0f / (ue01 * ue2 * det);
    const float inv_det = ue01 * ue2 * inv_all;   /* 1/m^6 */
    const float ue2det = ue2 * det * inv_all;
    const float inv_ue0 = ue1 * ue2det, inv_ue1 = ue0 * ue2det, inv_ue2 = ue01 * det * inv_all;
    ch0->inv_ue = inv_ue0;
    ch1->inv_ue = inv_ue1;
    ch2->inv_ue = inv_ue2;
    /* tau_per_v_i = -(lead_i/2 pi) ue_i (m_j x m_k) / det */
    const float s0 = -C0->m_per_rev * ue0 * inv_det, s1 = -C1->m_per_rev * ue1 * inv_det,
                s2 = -C2->m_per_rev * ue2 * inv_det;
    pm3r_scale3_f32(ch0->tau_per_v, s0, mc0);
    pm3r_scale3_f32(ch1->tau_per_v, s1, mc1);
    pm3r_scale3_f32(ch2->tau_per_v, s2, mc2);
    /* qd = u.(omega x r) / ue = omega.m / ue; and jerk.m = u.(jerk x r) for qddd */
    const float qd0 = pm3r_dot3_f32(st->omega, m0) * inv_ue0;
    const float qd1 = pm3r_dot3_f32(st->omega, m1) * inv_ue1;
    const float qd2 = pm3r_dot3_f32(st->omega, m2) * inv_ue2;
    kin->qd[0] = qd0;
    kin->qd[1] = qd1;
    kin->qd[2] = qd2;
    ch0->jm = pm3r_dot3_f32(jerk, m0);
    ch1->jm = pm3r_dot3_f32(jerk, m1);
    ch2->jm = pm3r_dot3_f32(jerk, m2);
    return PM3R_OK;
}

pm3r_status pm3r_ik_step_f32(const pm3r_instance_f32 *restrict S,
                             const pm3r_setpoint_f32 *restrict in, pm3r_kin_f32 *restrict out)
{
    pm3r_kin_state_f32 st;
    const pm3r_status status = pm3r_kin_run_f32(S, in, NULL, &st, out);
    if (status != PM3R_OK) {
        return status;
    }
    pm3r_motion_f32 mo;
    pm3r_chain_rates_f32(&S->chain[0], &st, 0, 0, &mo, out);
    pm3r_chain_rates_f32(&S->chain[1], &st, 1, 0, &mo, out);
    pm3r_chain_rates_f32(&S->chain[2], &st, 2, 0, &mo, out);
    return PM3R_OK;
}
