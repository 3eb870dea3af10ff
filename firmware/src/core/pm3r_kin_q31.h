/* pm3r_kin_q31.h: internal to the fixed-point core. The one kinematics routine that
 * pm3r_ik_step_q31, pm3r_ff_step_q31 and pm3r_ff_step_full_q31 all run: input checks, the exact
 * angular-velocity map, inverse kinematics to third order and the singularity guard, plus what
 * the dynamics needs (each chain's acceleration split by cause, and the normalised rows of M).
 *
 * Split by cause (the model is linear in alpha, quadratic in omega, no cross term), with
 * sd = omega x r:  sdd_acc = alpha x r,  sdd_vel = omega x sd,
 *   qdd_acc = u.sdd_acc / ue,  qdd_vel = (ud.ud + u.sdd_vel) / ue  (held as qdd - qdd_acc, so
 *   the parts sum exactly to qdd); the dynamics forms udd_part = sdd_part - qdd_part e where it
 *   needs it. */
#ifndef PM3R_KIN_Q31_H
#define PM3R_KIN_Q31_H

#include "pm3r/pm3r_core_q31.h"

typedef struct pm3r_chain_state_q31 {
    pm3r_q_len r[3];           /* m, R a_i: joint A_i relative to O' */
    pm3r_q_len u[3];           /* m, A_i - C_i = l_i w_i */
    pm3r_q_len ue;             /* m, u.e_i = sqrt(discriminant) > 0 */
    int32_t m[3];              /* m^2, Q1.30: r x u */
    pm3r_q_acc qdd_acc;        /* m/s^2, alpha part of qdd */
    pm3r_q_acc qdd_vel;        /* m/s^2, omega part of qdd */
    pm3r_q_acc sdd_acc[3];     /* m/s^2, alpha x r */
    pm3r_q_acc sdd_vel[3];     /* m/s^2, omega x (omega x r) */
    int32_t ws2;               /* 1/s^2, Q11.20: ud.ud / l^2 = |omega_strut|^2 */
} pm3r_chain_state_q31;

typedef struct pm3r_kin_state_q31 {
    pm3r_kin_q31 kin;
    pm3r_q_unit R[3][3];       /* platform rotation, base <- platform */
    pm3r_q_rate omega[3];      /* rad/s, base frame */
    pm3r_q_angacc alpha[3];    /* rad/s^2, base frame */
    /* with n_i = (r_i x u_i) / (|a_i| l_i), row i of M normalised: */
    pm3r_q_unit ncross[3][3];  /* n_j x n_k for (i, j, k) cyclic: M^-T's columns, scaled */
    pm3r_q_unit det;           /* det of the normalised rows n_i (signed) */
    pm3r_chain_state_q31 chain[PM3R_NUM_CHAINS];
} pm3r_kin_state_q31;

/* Runs the checks and the kinematics into *st. ext may be NULL; when given, its components are
 * checked against the limits with the setpoint's. qdd_acc and qdd_vel are formed (and
 * checked) only with split, for the full path. Returns PM3R_OK, or the first refusal in the
 * order of pm3r_ik_step_q31 (INPUT_LIMIT, UNREACHABLE, STROKE, INVERSE_SINGULAR,
 * DIRECT_SINGULAR, then OVERFLOW); *st is then partly written and must not be used. */
pm3r_status pm3r_kin_run_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             const pm3r_wrench_q31 *ext, int split, pm3r_kin_state_q31 *st);

#endif
