/* pm3r_ff_f32.c: feedforward torque of the float core by virtual work (docs/model.md,
 * "Rigid-body dynamics by virtual work"), in the cheap form that forms no 3x3 link Jacobian:
 *
 * Every body's velocity is linear in omega through Jq_i (slider travel) and Ju_i = -[r_i]x - e_i Jq_i
 * (strut end), and Ju_i^T X = r_i x X - Jq_i^T (e_i.X). So the generalised force of any set of
 * bodies on the platform's rotation has the form
 *     G = sum_i Jq_i^T c_i + v      (c_i in N along e_i, v in N*m, base frame),
 * and Jtheta^T tau + G = 0 with Jtheta = diag(2 pi/lead) Jq gives
 *     tau_i = -(lead_i/2 pi)(c_i + x_i),  Jq^T x = v,
 * which pm3r_kin_run_f32 has reduced to tau_i = -(lead_i/2 pi) c_i + tau_per_v_i . v.
 * G is linear in the bodies' wrenches, so every part of the decomposition is solved the same way.
 *
 * Both step functions run the same kinematics and the same body routines below, chain by chain
 * (each chain's motion goes straight into its bodies' forces); the fast path calls the body
 * routines once for the whole motion and solves once, the full path calls them per cause and
 * solves per (cause, body) cell. */
#include "pm3r_kin_f32.h"

#include <stddef.h>

/* d'Alembert forces of chain i's strut, slider, screw and rotor for one part of the motion
 * (the alpha part, the omega part or the whole; gravity apart): the slider acceleration qdd,
 * the acceleration sdd of A_i and u.udd. With k = l_g/l, udd = sdd - qdd e, B = I_t/l^2:
 *  - strut: centre of mass at C + k u, accelerating qdd e + k udd, so F_s = -m_s (qdd e + k udd)
 *    at velocity (e Jq + k Ju) omega. It turns at omega_s = u x ud / l^2 (normal to u) with
 *    alpha_s = u x udd / l^2 (also normal to u), so omega_s x I_s omega_s = 0 and
 *    I_s alpha_s = I_t alpha_s: N_s = -I_t alpha_s, at angular velocity ([u]x Ju / l^2) omega,
 *    and J_omega^T N_s = Ju^T (N_s x u)/l^2 with (N_s x u)/l^2 = -B (udd - u (u.udd)/l^2).
 *    With P = k F_s + (N_s x u)/l^2 the strut gives c = e.F_s - e.P, v = r x P; expanded,
 *      P = -m_s k qdd e - (m_s k^2 + B) udd + B uu u,            uu = (u.udd)/l^2,
 *      c = -m_s (1-k) qdd + (B - m_s k (1-k)) (e.udd) - B uu (u.e)
 *    (the coefficients are precomputed by pm3r_init_f32).
 *  - slider: F = -m_sl qdd e at velocity e Jq omega: c = -m_sl qdd.
 *  - screw and rotor: spin theta_d = (2 pi/lead) qd about e, moment -I thetadd about e at
 *    angular velocity (2 pi/lead) e Jq omega: c = -(2 pi/lead)^2 I qdd.
 * Adds the strut's v to v_strut. With split, writes the four bodies' c (N) to *c; without, only
 * their sum to *c_all, from the coefficients pm3r_init_f32 summed (one multiply for the four
 * qdd terms). With gravity (the fast path), the share k m_s g of the strut's weight that acts
 * at A_i joins P, so its moment r x (k m_s g) comes with r x P (the full path, which keeps
 * gravity apart, sums those moments in closed form instead: strut_gravity_moment). */
typedef struct chain_c {
    float strut, slider, screw, rotor; /* N, along e_i */
} chain_c;

PM3R_INLINE void chain_inertial(const pm3r_chain_const_f32 *C, const pm3r_chain_state_f32 *ch,
                                float qdd, const float sdd[3], int uu, float u_udd,
                                int split, int gravity, chain_c *c, float *c_all,
                                float v_strut[3])
{
    const float *e = C->e, *u = ch->u;
    float udd[3], P[3];
    pm3r_madd3_f32(udd, sdd, -qdd, e);                            /* m/s^2 */
    const float p_qdd = C->strut_p_qdd * qdd;                     /* N */
    float c_base;                                                 /* N */
    /* without uu (the alpha part, where u.udd = 0) its terms are left out: the compiler may
     * not drop a product with 0.0f (it would not be 0 for an infinite factor) */
    if (uu || gravity) {
        float P0[3];
        const float b_uu = C->strut_rot_mass_l2 * u_udd;        /* kg/s^2 */
        if (gravity) {
            pm3r_madd3_f32(P0, C->strut_grav_f, b_uu, u);
        } else {
            pm3r_scale3_f32(P0, b_uu, u);
        }
        P[0] = PM3R_FMA_F32(C->strut_p_udd, udd[0], PM3R_FMA_F32(p_qdd, e[0], P0[0]));
        P[1] = PM3R_FMA_F32(C->strut_p_udd, udd[1], PM3R_FMA_F32(p_qdd, e[1], P0[1]));
        P[2] = PM3R_FMA_F32(C->strut_p_udd, udd[2], PM3R_FMA_F32(p_qdd, e[2], P0[2]));
        c_base = PM3R_FMA_F32(-b_uu, ch->ue, gravity ? C->grav_c_all : 0.0f);
    } else {
        P[0] = PM3R_FMA_F32(C->strut_p_udd, udd[0], p_qdd * e[0]);
        P[1] = PM3R_FMA_F32(C->strut_p_udd, udd[1], p_qdd * e[1]);
        P[2] = PM3R_FMA_F32(C->strut_p_udd, udd[2], p_qdd * e[2]);
        c_base = 0.0f;
    }
    pm3r_cross_add3_f32(v_strut, ch->r, P);
    /* the strut's c but its qdd term (N); with gravity, the weight of the four bodies */
    const float c_rest = PM3R_FMA_F32(C->strut_c_eudd, pm3r_dot3_f32(e, udd), c_base);
    if (split) {
        c->strut = PM3R_FMA_F32(C->strut_c_qdd, qdd, c_rest);
        c->slider = -C->slider_mass * qdd;
        c->screw = -C->spin_screw * qdd;
        c->rotor = -C->spin_rotor * qdd;
    } else {
        *c_all = PM3R_FMA_F32(C->c_qdd_all, qdd, c_rest);
    }
}

/* Gravity on the struts and sliders (the platform's centre is fixed: its weight does no work).
 * Strut: F = m_s g at velocity e Jq + k Ju: c = (1-k) m_s (e.g) (precomputed, strut_grav_c), and
 * v = sum_i r_i x (k m_s g) = (R sum_i k m_s a_i) x g. Slider: c = m_sl (e.g) (slider_grav_c). */
PM3R_INLINE void strut_gravity_moment(const pm3r_instance_f32 *S, const pm3r_kin_state_f32 *st,
                                      float v[3])
{
    float moment_arm[3]; /* kg*m, base frame */
    pm3r_mat3_mul_f32(moment_arm, st->R, S->strut_first_moment);
    pm3r_cross3_f32(v, moment_arm, S->gravity);
}

/* The platform's d'Alembert moment -(I alpha + omega x I omega), I = R I_body R^T, in platform
 * axes (N*m): -I_body alpha_b + (I_body omega_b) x omega_b. With split, its alpha part into
 * n_acc and its omega part into n_vel; without, their sum into n_acc. The caller turns them to
 * base axes with R. */
PM3R_INLINE void platform_moments(const pm3r_instance_f32 *S, const pm3r_kin_state_f32 *st,
                                  int split, float n_acc[3], float n_vel[3])
{
    const float (*I)[3] = S->platform_inertia;
    const float *ab = st->alpha_b;
    float Iw[3];
    pm3r_mat3_mul_f32(Iw, I, st->omega_b);
    n_acc[0] = PM3R_FMA_F32(-I[0][2], ab[2], PM3R_FMA_F32(-I[0][1], ab[1], -(I[0][0] * ab[0])));
    n_acc[1] = PM3R_FMA_F32(-I[1][2], ab[2], PM3R_FMA_F32(-I[1][1], ab[1], -(I[1][0] * ab[0])));
    n_acc[2] = PM3R_FMA_F32(-I[2][2], ab[2], PM3R_FMA_F32(-I[2][1], ab[1], -(I[2][0] * ab[0])));
    if (split) {
        pm3r_cross3_f32(n_vel, Iw, st->omega_b); /* -(omega x I omega) = (I omega) x omega */
    } else {
        pm3r_cross_add3_f32(n_acc, Iw, st->omega_b);
    }
}

/* The external wrench's moment about O' but for its free moment M, in platform axes (N*m):
 * R^T ((R point) x F) = point x (R^T F), added to n_b. The callers turn it to base axes with R
 * (together with the platform's own moment on the fast path) and add M. */
PM3R_INLINE void external_moment(const pm3r_kin_state_f32 *st,
                                 const pm3r_wrench_f32 *ext, float n_b[3])
{
    float fb[3]; /* N, platform axes */
    pm3r_mat3t_mul_f32(fb, st->R, ext->force);
    pm3r_cross_add3_f32(n_b, ext->point, fb);
}

/* Fast path, chain i: its motion, then its bodies' whole c (N) and the strut's v (into v),
 * gravity included. */
PM3R_INLINE float chain_fast(const pm3r_chain_const_f32 *C, const pm3r_kin_state_f32 *st, int i,
                             float v[3], pm3r_kin_f32 *kin)
{
    pm3r_motion_f32 mo;
    pm3r_chain_rates_f32(C, st, i, 0, &mo, kin);
    float c;
    chain_inertial(C, &st->chain[i], mo.qdd, mo.sdd, 1, -mo.ud2, 0, 1, NULL, &c, v);
    return c;
}

/* Fast path, motor i: tau_i = -(lead_i/2 pi) c_i + tau_per_v_i . v, and its power. */
PM3R_INLINE void chain_solve(const pm3r_chain_const_f32 *C, const pm3r_chain_state_f32 *ch, int i,
                             float c, const float v[3], pm3r_ff_f32 *out)
{
    const float tau = PM3R_FMA_F32(-C->m_per_rev, c, pm3r_dot3_f32(ch->tau_per_v, v));
    out->tau[i] = tau;
    out->power[i] = tau * (C->rad_per_m * out->kin.qd[i]);
}

pm3r_status pm3r_ff_step_f32(const pm3r_instance_f32 *restrict S,
                             const pm3r_setpoint_f32 *restrict in,
                             const pm3r_wrench_f32 *restrict ext, pm3r_ff_f32 *restrict out)
{
    pm3r_kin_state_f32 st;
    const pm3r_status status = pm3r_kin_run_f32(S, in, ext, &st, &out->kin);
    if (status != PM3R_OK) {
        return status;
    }
    /* v (N*m, base frame): the platform's moment and the wrench's, in platform axes, turned to
     * base axes at once, plus the wrench's free moment; then each strut's */
    float n_b[3], v[3];
    platform_moments(S, &st, 0, n_b, NULL);
    if (ext != NULL) {
        external_moment(&st, ext, n_b);
        pm3r_mat3_mul_f32(v, st.R, n_b);
        pm3r_add3_f32(v, ext->moment);
    } else {
        pm3r_mat3_mul_f32(v, st.R, n_b);
    }
    const float c0 = chain_fast(&S->chain[0], &st, 0, v, &out->kin);
    const float c1 = chain_fast(&S->chain[1], &st, 1, v, &out->kin);
    const float c2 = chain_fast(&S->chain[2], &st, 2, v, &out->kin);
    chain_solve(&S->chain[0], &st.chain[0], 0, c0, v, out);
    chain_solve(&S->chain[1], &st.chain[1], 1, c1, v, out);
    chain_solve(&S->chain[2], &st.chain[2], 2, c2, v, out);
    return PM3R_OK;
}

/* The full path's generalised forces, per (cause, body) cell: the c of the chain bodies, the
 * v of the struts (per cause), of the platform (alpha and omega parts) and of the wrench. */
typedef struct full_gen {
    chain_c acc[PM3R_NUM_CHAINS], vel[PM3R_NUM_CHAINS]; /* N */
    float strut_acc[3], strut_vel[3], strut_grav[3];         /* N*m */
    float plat_acc[3], plat_vel[3], ext[3];                  /* N*m */
} full_gen;

/* Full path, chain i: its motion, then its bodies' forces for the alpha part and for the omega
 * part. */
PM3R_INLINE void chain_full(const pm3r_chain_const_f32 *C, const pm3r_kin_state_f32 *st, int i,
                            full_gen *g, pm3r_kin_f32 *kin)
{
    pm3r_motion_f32 mo;
    pm3r_chain_rates_f32(C, st, i, 1, &mo, kin);
    chain_inertial(C, &st->chain[i], mo.qdd_acc, mo.sdd_acc, 0, 0.0f, 1, 0, &g->acc[i], NULL,
                   g->strut_acc);
    chain_inertial(C, &st->chain[i], mo.qdd_vel, mo.sdd_vel, 1, -mo.ud2, 1, 0, &g->vel[i], NULL,
                   g->strut_vel);
}

/* Full path, motor i: one solve per (cause, body) cell, then the sums and the powers. */
PM3R_INLINE void chain_torque_full(const pm3r_chain_const_f32 *C, const pm3r_chain_state_f32 *ch,
                                   int i, const full_gen *g, pm3r_ff_full_f32 *out)
{
    const float *tv = ch->tau_per_v;
    const float kc = -C->m_per_rev; /* N*m of torque per N of c */
    const chain_c *acc = &g->acc[i], *vel = &g->vel[i];
    /* N*m at motor i */
    const float pl_acc = pm3r_dot3_f32(tv, g->plat_acc);
    const float pl_vel = pm3r_dot3_f32(tv, g->plat_vel);
    const float st_acc = PM3R_FMA_F32(kc, acc->strut, pm3r_dot3_f32(tv, g->strut_acc));
    const float st_vel = PM3R_FMA_F32(kc, vel->strut, pm3r_dot3_f32(tv, g->strut_vel));
    const float st_grav = PM3R_FMA_F32(kc, C->strut_grav_c, pm3r_dot3_f32(tv, g->strut_grav));
    const float sl_acc = kc * acc->slider, sl_vel = kc * vel->slider;
    const float sl_grav = kc * C->slider_grav_c;
    const float sc_acc = kc * acc->screw, sc_vel = kc * vel->screw;
    const float ro_acc = kc * acc->rotor, ro_vel = kc * vel->rotor;
    const float ex = pm3r_dot3_f32(tv, g->ext);

    const float t_acc = ((pl_acc + st_acc) + sl_acc) + (sc_acc + ro_acc);
    const float t_vel = ((pl_vel + st_vel) + sl_vel) + (sc_vel + ro_vel);
    const float t_grav = st_grav + sl_grav;
    const float b_plat = pl_acc + pl_vel, b_strut = (st_acc + st_vel) + st_grav;
    const float b_slider = (sl_acc + sl_vel) + sl_grav;
    const float b_screw = sc_acc + sc_vel, b_rotor = ro_acc + ro_vel;
    const float tau = (t_acc + t_vel) + (t_grav + ex);
    const float dtheta = C->rad_per_m * out->kin.qd[i]; /* rad/s */

    out->tau[i] = tau;
    out->tau_cause[PM3R_CAUSE_ACC][i] = t_acc;
    out->tau_cause[PM3R_CAUSE_VEL][i] = t_vel;
    out->tau_cause[PM3R_CAUSE_GRAV][i] = t_grav;
    out->tau_cause[PM3R_CAUSE_EXT][i] = ex;
    out->tau_body[PM3R_BODY_PLATFORM][i] = b_plat;
    out->tau_body[PM3R_BODY_STRUT][i] = b_strut;
    out->tau_body[PM3R_BODY_SLIDER][i] = b_slider;
    out->tau_body[PM3R_BODY_SCREW][i] = b_screw;
    out->tau_body[PM3R_BODY_ROTOR][i] = b_rotor;
    out->tau_body[PM3R_BODY_EXT][i] = ex;
    out->power[i] = tau * dtheta;
    out->power_cause[PM3R_CAUSE_ACC][i] = t_acc * dtheta;
    out->power_cause[PM3R_CAUSE_VEL][i] = t_vel * dtheta;
    out->power_cause[PM3R_CAUSE_GRAV][i] = t_grav * dtheta;
    out->power_cause[PM3R_CAUSE_EXT][i] = ex * dtheta;
    out->power_body[PM3R_BODY_PLATFORM][i] = b_plat * dtheta;
    out->power_body[PM3R_BODY_STRUT][i] = b_strut * dtheta;
    out->power_body[PM3R_BODY_SLIDER][i] = b_slider * dtheta;
    out->power_body[PM3R_BODY_SCREW][i] = b_screw * dtheta;
    out->power_body[PM3R_BODY_ROTOR][i] = b_rotor * dtheta;
    out->power_body[PM3R_BODY_EXT][i] = ex * dtheta;
}

pm3r_status pm3r_ff_step_full_f32(const pm3r_instance_f32 *restrict S,
                                  const pm3r_setpoint_f32 *restrict in,
                                  const pm3r_wrench_f32 *restrict ext,
                                  pm3r_ff_full_f32 *restrict out)
{
    pm3r_kin_state_f32 st;
    const pm3r_status status = pm3r_kin_run_f32(S, in, ext, &st, &out->kin);
    if (status != PM3R_OK) {
        return status;
    }
    full_gen g;
    g.strut_acc[0] = g.strut_acc[1] = g.strut_acc[2] = 0.0f;
    g.strut_vel[0] = g.strut_vel[1] = g.strut_vel[2] = 0.0f;
    g.ext[0] = g.ext[1] = g.ext[2] = 0.0f;
    chain_full(&S->chain[0], &st, 0, &g, &out->kin);
    chain_full(&S->chain[1], &st, 1, &g, &out->kin);
    chain_full(&S->chain[2], &st, 2, &g, &out->kin);
    strut_gravity_moment(S, &st, g.strut_grav);
    float n_acc_b[3], n_vel_b[3];
    platform_moments(S, &st, 1, n_acc_b, n_vel_b);
    pm3r_mat3_mul_f32(g.plat_acc, st.R, n_acc_b);
    pm3r_mat3_mul_f32(g.plat_vel, st.R, n_vel_b);
    if (ext != NULL) {
        float n_ext_b[3] = { 0.0f, 0.0f, 0.0f };
        external_moment(&st, ext, n_ext_b);
        pm3r_mat3_mul_f32(g.ext, st.R, n_ext_b);
        pm3r_add3_f32(g.ext, ext->moment);
    }
    chain_torque_full(&S->chain[0], &st.chain[0], 0, &g, out);
    chain_torque_full(&S->chain[1], &st.chain[1], 1, &g, out);
    chain_torque_full(&S->chain[2], &st.chain[2], 2, &g, out);
    return PM3R_OK;
}
