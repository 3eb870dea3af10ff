/* pm3r_kin_f32.h: internal to the float core. Its one kinematics routine, in two stages that
 * pm3r_ik_step_f32, pm3r_ff_step_f32 and pm3r_ff_step_full_f32 all run:
 *  - pm3r_kin_run_f32 (pm3r_kin_f32.c): input checks, the exact angular-velocity map, positions,
 *    the singularity guard, the slider speeds, and the rows of Jq^-T scaled to motor torque;
 *  - pm3r_chain_rates_f32 (inline, below): one chain's acceleration and jerk.
 * The second stage is inline so that the dynamics can consume a chain's motion while it is
 * still in registers, instead of storing and reloading some fifty floats. */
#ifndef PM3R_KIN_F32_H
#define PM3R_KIN_F32_H

#include "pm3r/pm3r_core_f32.h"
#include "pm3r_math_f32.h"

/* Chain i at the pose, base frame. */
typedef struct pm3r_chain_state_f32 {
    float r[3];         /* m, R a_i: joint A_i relative to O' */
    float u[3];         /* m, A_i - C_i = l_i w_i */
    float ue;           /* m, u.e_i > 0 on the branch taken */
    float inv_ue;       /* 1/m */
    float jm;           /* m^2/s^3, jerk.m = u.(jerk x r) */
    /* tau_i = -(lead_i/2 pi) c_i + tau_per_v . v turns a generalised force
     * G = sum_i Jq_i^T c_i + v (c_i in N along e_i, v in N*m) into motor torques:
     * tau_i = -(lead_i/2 pi)(c_i + x_i), Jq^T x = v, x_i = u_i.e_i (m_j x m_k).v / det M,
     * (i, j, k) cyclic. */
    float tau_per_v[3]; /* dimensionless (N*m of torque per N*m of moment) */
} pm3r_chain_state_f32;

typedef struct pm3r_kin_state_f32 {
    float R[3][3];     /* platform frame to base frame */
    float omega[3];    /* rad/s, base frame */
    float alpha[3];    /* rad/s^2 */
    float omega_b[3];  /* rad/s, R^T omega: the angular velocity in platform axes */
    float alpha_b[3];  /* rad/s^2, R^T alpha */
    pm3r_chain_state_f32 chain[PM3R_NUM_CHAINS];
} pm3r_kin_state_f32;

/* Runs the checks and the guard in pm3r_ik_step_f32's order over in and ext (ext may be NULL).
 * If they pass, fills *st and kin->q, qd, inverse_index and direct_index, and returns PM3R_OK;
 * otherwise returns the refusal with *kin untouched (*st is scratch, partly written). */
pm3r_status pm3r_kin_run_f32(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *in,
                             const pm3r_wrench_f32 *ext, pm3r_kin_state_f32 *st, pm3r_kin_f32 *kin);

/* Chain i's motion, split by cause. The model is linear in alpha and quadratic in omega with no
 * cross term; with sd = omega x r,
 *   sdd = sdd_acc + sdd_vel,  sdd_acc = alpha x r,  sdd_vel = omega x sd,
 *   qdd = qdd_acc + qdd_vel,  qdd_acc = u.sdd_acc / ue,
 *                             qdd_vel = (ud.ud + u.sdd_vel) / ue (computed as qdd - qdd_acc),
 * udd = sdd - qdd e part by part, and u.udd_acc = 0, u.udd_vel = -ud.ud (d2/dt2 (u.u) = 0). */
typedef struct pm3r_motion_f32 {
    float qdd_acc, qdd_vel; /* m/s^2 */
    float qdd;              /* m/s^2, their sum */
    float sdd_acc[3];       /* m/s^2, acceleration of A_i, alpha part */
    float sdd_vel[3];       /* m/s^2, omega part */
    float sdd[3];           /* m/s^2, their sum */
    float ud2;              /* m^2/s^2, ud.ud */
} pm3r_motion_f32;

/* Acceleration and jerk of chain i (pm3r_kin_run_f32 has found qd): fills *mo (the parts by
 * cause only with split) and kin->qdd[i], qddd[i].
 *   qd = u.sd / ue = omega.m / ue,   ud = sd - qd e,
 *   qdd = (ud.ud + u.sdd) / ue,
 *   qddd = (3 ud.udd + u.sddd) / ue,  sddd = jerk x r + 2 alpha x sd + omega x sdd,
 * with u.(jerk x r) = jerk.m. */
PM3R_INLINE void pm3r_chain_rates_f32(const pm3r_chain_const_f32 *C, const pm3r_kin_state_f32 *st,
                                      int i, int split, pm3r_motion_f32 *mo, pm3r_kin_f32 *kin)
{
    const pm3r_chain_state_f32 *ch = &st->chain[i];
    const float *r = ch->r, *u = ch->u, *e = C->e;
    const float *omega = st->omega, *alpha = st->alpha;
    float sd[3], ud[3], udd[3], t1[3], t2[3];
    float *sdd = mo->sdd;
    pm3r_cross3_f32(sd, omega, r);                                /* m/s */
    const float qd = kin->qd[i];
    pm3r_madd3_f32(ud, sd, -qd, e);
    mo->ud2 = pm3r_dot3_f32(ud, ud);
    /* sdd = alpha x r + omega x sd, fused; the same in both paths, so that their kinematics
     * agree to the bit */
    sdd[0] = PM3R_FMA_F32(-omega[2], sd[1], PM3R_FMA_F32(omega[1], sd[2],
                          PM3R_FMA_F32(-alpha[2], r[1], alpha[1] * r[2])));
    sdd[1] = PM3R_FMA_F32(-omega[0], sd[2], PM3R_FMA_F32(omega[2], sd[0],
                          PM3R_FMA_F32(-alpha[0], r[2], alpha[2] * r[0])));
    sdd[2] = PM3R_FMA_F32(-omega[1], sd[0], PM3R_FMA_F32(omega[0], sd[1],
                          PM3R_FMA_F32(-alpha[1], r[0], alpha[0] * r[1])));
    const float qdd = pm3r_dot3_add_f32(u, sdd, mo->ud2) * ch->inv_ue;
    mo->qdd = qdd;
    if (split) {
        /* the parts by cause, for the full path's decomposition */
        pm3r_cross3_f32(mo->sdd_acc, alpha, r);                   /* m/s^2 */
        pm3r_cross3_f32(mo->sdd_vel, omega, sd);
        mo->qdd_acc = pm3r_dot3_f32(u, mo->sdd_acc) * ch->inv_ue;
        mo->qdd_vel = qdd - mo->qdd_acc;
    }
    pm3r_madd3_f32(udd, sdd, -qdd, e);
    pm3r_cross3_f32(t1, alpha, sd);
    pm3r_cross3_f32(t2, omega, sdd);
    const float u_sddd = PM3R_FMA_F32(2.0f, pm3r_dot3_f32(u, t1),
                                      ch->jm + pm3r_dot3_f32(u, t2));
    kin->qdd[i] = qdd;
    kin->qddd[i] = PM3R_FMA_F32(3.0f, pm3r_dot3_f32(ud, udd), u_sddd) * ch->inv_ue;
}

#endif
