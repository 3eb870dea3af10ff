/* pm3r_core_f32.h: per-cycle inverse kinematics, singularity guard and feedforward torque of
 * the pm3r rotary table, single precision (Cortex-M4F/M7 with an FPU; builds on any host).
 *
 * The model is docs/model.md. Frames: the base frame O-xyz is fixed; the platform
 * frame O'-uvw moves with the platform, its origin O' at the platform's centre of mass, which the
 * central chain holds at h. All units SI: m, rad, s, kg, N, N*m.
 *
 * Orientation: R = Rz(phi[2]) Ry(phi[1]) Rx(phi[0]) (roll about fixed x, pitch about fixed y, yaw
 * about fixed z). Angular velocity by the exact map omega = dphi_z z + dphi_y Rz y + dphi_x Rz Ry x
 * (not the paper's Eq. 2, which holds only near phi = 0).
 *
 * Chain i: slider travel q_i along e_i from b_i; joint C_i = b_i + d_i + q_i e_i; strut of length l_i
 * from C_i to A_i = h + R a_i. The branch taken is the one with the strut pointing away from the
 * slider along e_i (w_i . e_i > 0):  q_i = e.s - sqrt((e.s)^2 - s.s + l^2), s = h + R a - b - d.
 *
 * Singularity indices, both scale-free:
 *   inverse_index = min_i (w_i . e_i), in [0, 1]; 0 at a serial (inverse) singularity;
 *   direct_index  = |det M| / prod_i(|r_ai| l_i), rows M_i = (r_ai x u_i)^T, in [0, 1]; 0 at a
 *                   parallel (direct) singularity.
 *
 * Instance and outputs follow CMSIS-DSP: pm3r_init_f32 checks the parameters and precomputes
 * constants into the caller's instance; the step functions read the instance and their inputs
 * only (no heap, no globals, no recursion, bounded loops). On any error a step writes nothing
 * to its output. pm3r_core_q31.h has the same shape in fixed point. */
#ifndef PM3R_CORE_F32_H
#define PM3R_CORE_F32_H

#include "pm3r_status.h"
#include "pm3r_core.h"

/* One outer chain's geometry and bodies. */
typedef struct pm3r_chain_params_f32 {
    float a[3];            /* m, platform frame: joint A_i relative to O' */
    float b[3];            /* m, base frame: origin of the slider's travel (q = 0) */
    float d[3];            /* m, base frame: joint C_i relative to the screw axis */
    float e[3];            /* unit vector, base frame: slider direction */
    float strut_length;    /* m, C_i to A_i (l_i > 0) */
    float strut_mass;      /* kg */
    float strut_com;       /* m, strut centre of mass from C_i along w_i (l_g) */
    float strut_inertia_t; /* kg*m^2, about the strut's centre, transverse to w_i */
    float strut_inertia_a; /* kg*m^2, about w_i */
    float slider_mass;     /* kg */
    float lead;            /* m per motor revolution: theta = (2 pi / lead) q */
    float screw_inertia;   /* kg*m^2, lead screw about e_i */
    float rotor_inertia;   /* kg*m^2, motor rotor with coupler about its axis */
    float stroke_min;      /* m, least q_i the slider may reach */
    float stroke_max;      /* m, greatest q_i */
} pm3r_chain_params_f32;

/* The guard's thresholds and the input envelope. An input past a limit is refused. */
typedef struct pm3r_limits_f32 {
    float inverse_index_min; /* refuse when inverse_index < this (dimensionless) */
    float direct_index_min;  /* refuse when direct_index < this (dimensionless) */
    float phi_max;           /* rad, |phi_k| for each k */
    float dphi_max;          /* rad/s, |dphi_k| */
    float ddphi_max;         /* rad/s^2, |ddphi_k| */
    float dddphi_max;        /* rad/s^3, |dddphi_k| */
    float force_max;         /* N, each component of the external force */
    float moment_max;        /* N*m, each component of the external moment */
    float point_max;         /* m, each component of the external force's point */
} pm3r_limits_f32;

typedef struct pm3r_params_f32 {
    float h[3];                    /* m, base frame: O' (the fixed point) */
    float platform_inertia[3][3];  /* kg*m^2, platform frame, about O' */
    float gravity[3];              /* m/s^2, base frame */
    pm3r_chain_params_f32 chain[PM3R_NUM_CHAINS];
    pm3r_limits_f32 limits;
} pm3r_params_f32;

/* What pm3r_init_f32 precomputes; read-only for the step functions. */
typedef struct pm3r_chain_const_f32 {
    float a[3], e[3];
    float l2;              /* m^2, l_i^2 */
    float slider_mass;     /* kg */
    float rad_per_m;       /* 2 pi / lead, rad per m */
    float m_per_rev;       /* lead / 2 pi, m per rad */
    float stroke_min, stroke_max;
    /* For a well-conditioned position solve: with s_perp the part of
     * s = h - b - d + r_a normal to e, u.e = sqrt(l^2 - |s_perp|^2) and
     * q = e.s - u.e = q_offset + e.r_a + |s_perp|^2 / (l + u.e), which never subtracts two
     * numbers near l (0.3 - 0.245 on the default machine loses 3 bits). */
    float hbd_perp[3];     /* m, h - b_i - d_i minus its component along e_i */
    float q_offset;        /* m, e_i.(h - b_i - d_i) - l_i */
    float strut_length;    /* m, l_i */
    float inv_l;           /* 1/m */
    float strut_grav_c;      /* N, (1 - l_g/l) m_strut (e_i.g): gravity on the strut, along e_i */
    float slider_grav_c;     /* N, m_slider (e_i.g) */
    float strut_rot_mass_l2; /* kg/m^2, B / l^2 (B = I_t / l^2: the strut's rotary inertia seen
                              * at its ends) */
    /* The strut's d'Alembert force and moment reduce, per chain, to a scalar c along e_i and a
     * force P at A_i (pm3r_ff_f32.c): with k = l_g/l and uu = (u.udd)/l^2,
     *   P = strut_p_qdd qdd e + strut_p_udd udd + B uu u,
     *   c = strut_c_qdd qdd + strut_c_eudd (e.udd) - B uu (u.e). */
    float strut_p_qdd;     /* kg, -m_strut k */
    float strut_p_udd;     /* kg, -(m_strut k^2 + B) */
    float strut_c_qdd;     /* kg, -m_strut (1 - k) */
    float strut_c_eudd;    /* kg, B - m_strut k (1 - k) */
    float spin_screw;      /* kg, (2 pi/lead)^2 I_screw: the screw's inertia seen by the slider */
    float spin_rotor;      /* kg, (2 pi/lead)^2 I_rotor */
    float c_qdd_all;       /* kg, the qdd coefficient of the four chain bodies' c together:
                            * strut_c_qdd - m_slider - spin_screw - spin_rotor */
    float grav_c_all;        /* N, strut_grav_c + slider_grav_c */
    float strut_grav_f[3]; /* N, base frame: k m_strut g, the strut's weight carried at A_i */
} pm3r_chain_const_f32;

typedef struct pm3r_instance_f32 {
    pm3r_chain_const_f32 chain[PM3R_NUM_CHAINS];
    float platform_inertia[3][3];
    float gravity[3];
    pm3r_limits_f32 limits;
    /* The struts' weight carried by the platform joints, sum_i (l_g/l) m_strut a_i
     * (kg*m, platform frame); its moment about O' is (R strut_first_moment) x g. */
    float strut_first_moment[3];
    float inv_direct_scale; /* 1/m^6, 1 / prod_i (|a_i| l_i): direct_index = |det M| * this */
} pm3r_instance_f32;

/* One setpoint: the platform's orientation and its first three time derivatives. */
typedef struct pm3r_setpoint_f32 {
    float phi[3];     /* rad */
    float dphi[3];    /* rad/s */
    float ddphi[3];   /* rad/s^2 */
    float dddphi[3];  /* rad/s^3 */
} pm3r_setpoint_f32;

/* An external wrench on the platform: a force at a point fixed in the platform, plus a moment. */
typedef struct pm3r_wrench_f32 {
    float force[3];   /* N, base frame */
    float point[3];   /* m, platform frame, relative to O' */
    float moment[3];  /* N*m, base frame */
} pm3r_wrench_f32;

typedef struct pm3r_kin_f32 {
    float q[3];       /* m, slider travel */
    float qd[3];      /* m/s */
    float qdd[3];     /* m/s^2 */
    float qddd[3];    /* m/s^3 */
    float inverse_index; /* see above */
    float direct_index;
} pm3r_kin_f32;

/* Fast path: the kinematics and the total feedforward torque. */
typedef struct pm3r_ff_f32 {
    pm3r_kin_f32 kin;
    float tau[3];     /* N*m, at motor i's shaft, positive driving theta_i up */
    float power[3];   /* W, tau_i * dtheta_i */
} pm3r_ff_f32;

/* Full path: the torque split by cause and by body, and the powers the same ways.
 * tau_cause[c][i] sums over c to tau[i]; tau_body[b][i] sums over b to tau[i];
 * tau_cause[PM3R_CAUSE_EXT] equals tau_body[PM3R_BODY_EXT]. */
typedef struct pm3r_ff_full_f32 {
    pm3r_kin_f32 kin;
    float tau[3];                          /* N*m */
    float tau_cause[PM3R_NUM_CAUSES][3];   /* N*m */
    float tau_body[PM3R_NUM_BODIES][3];    /* N*m */
    float power[3];                        /* W */
    float power_cause[PM3R_NUM_CAUSES][3]; /* W */
    float power_body[PM3R_NUM_BODIES][3];  /* W */
} pm3r_ff_full_f32;

/* Checks every parameter and fills S: every value finite; positive lengths, masses, inertias
 * and lead; unit e_i (|e.e - 1| <= 1e-6); a_i != 0; 0 < strut_com < strut_length;
 * stroke_min < stroke_max; a platform inertia that is symmetric, positive definite and obeys
 * the triangle inequality; thresholds in (0, 1); positive limits, with phi_max <= 64 rad (the
 * range of the core's sine and cosine).
 * Returns PM3R_OK, or PM3R_ERR_PARAM (also for a NULL argument) with S unchanged. */
pm3r_status pm3r_init_f32(pm3r_instance_f32 *S, const pm3r_params_f32 *params);

/* The step functions take an instance filled by pm3r_init_f32 and non-NULL in and out (out not
 * overlapping the inputs). Each is pure, and runs in constant time but for the guard's early
 * exit.
 *
 * Inverse kinematics and the guard. Returns PM3R_OK, or the first refusal found in this order:
 * NOT_FINITE, INPUT_LIMIT, UNREACHABLE, STROKE, INVERSE_SINGULAR, DIRECT_SINGULAR
 * (an input is beyond its limit when |x| > limit; q_i is out of stroke when below stroke_min or
 * above stroke_max; an index trips when below its threshold). */
pm3r_status pm3r_ik_step_f32(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *in,
                             pm3r_kin_f32 *out);

/* Kinematics, guard and total torque. ext may be NULL (no external wrench). */
pm3r_status pm3r_ff_step_f32(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *in,
                             const pm3r_wrench_f32 *ext, pm3r_ff_f32 *out);

/* Kinematics, guard, torque and its decomposition. ext may be NULL. */
pm3r_status pm3r_ff_step_full_f32(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *in,
                                  const pm3r_wrench_f32 *ext, pm3r_ff_full_f32 *out);

/* Forward kinematics: the orientation whose slider travels are q, by Newton's method on
 * pm3r_ik_step_f32 (the same geometry, guard and limits as every step), from phi_start.
 * Each iteration evaluates q(phi) and the Jacobian dq/dphi (three inverse-kinematics calls
 * with unit rates: qd = Jq E dphi), solves J dphi = q - q(phi) by Cramer's rule and steps,
 * each step cut to PM3R_FK_STEP_MAX_F32 rad (largest component). It stops as soon as
 * max_i |q_i(phi) - q_i| <= tol (m); at most PM3R_FK_MAX_ITER iterations, so the time is
 * bounded (4 inverse-kinematics calls per iteration at most; no heap, no recursion).
 * One q may have several orientations (across a direct singularity): the one Newton reaches
 * from phi_start, which a caller tracking a moving platform gives as the previous answer.
 * Returns PM3R_FK_OK with phi (rad) and *iterations (the steps taken; 0: phi_start was the
 * answer; iterations may be NULL), or, with phi untouched:
 *   PM3R_FK_BAD_INPUT       q, phi_start or tol not finite, or tol <= 0;
 *   PM3R_FK_REFUSED         an iterate the inverse kinematics refuses (*core_status says why:
 *                           beyond phi_max, unreachable, out of stroke, near a singularity);
 *   PM3R_FK_SINGULAR        the Jacobian's determinant is not a normal float;
 *   PM3R_FK_NO_CONVERGENCE  not within tol after PM3R_FK_MAX_ITER iterations.
 * core_status (may be NULL) is PM3R_OK except after PM3R_FK_REFUSED. */
#define PM3R_FK_MAX_ITER 12
#define PM3R_FK_STEP_MAX_F32 0.2f
typedef enum pm3r_fk_status {
    PM3R_FK_OK = 0,
    PM3R_FK_BAD_INPUT = -1,
    PM3R_FK_REFUSED = -2,
    PM3R_FK_SINGULAR = -3,
    PM3R_FK_NO_CONVERGENCE = -4
} pm3r_fk_status;

pm3r_fk_status pm3r_fk_f32(const pm3r_instance_f32 *S, const float q[3], const float phi_start[3],
                           float tol, float phi[3], int *iterations, pm3r_status *core_status);

/* A short English text for a pm3r_fk_status, for logs; never NULL. */
const char *pm3r_fk_status_str(pm3r_fk_status status);

#endif
