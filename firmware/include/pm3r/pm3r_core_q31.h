/* pm3r_core_q31.h: per-cycle inverse kinematics, singularity guard and feedforward torque of
 * the pm3r rotary table in fixed point (Cortex-M0+/M3 with no FPU; builds on any host).
 *
 * The twin of pm3r_core_f32.h, as CMSIS-DSP pairs its _q31 and _f32 functions: the same
 * structs with the same fields, the same model (docs/model.md), frames, branch,
 * singularity indices, status codes and guard order. Every value is an int32_t in the Q format
 * of its quantity kind (table below); the core uses no float, no double and no libm.
 *
 * Q formats. Qm.n: value = raw * 2^-n, range [-2^m, 2^m), LSB 2^-n. One typedef per kind:
 *
 *   type              unit        Q      range        LSB        holds
 *   pm3r_q_unit       1           Q1.30  +-2          9.3e-10    e_i, thresholds, indices
 *   pm3r_q_angle      rad         Q2.29  +-4          1.9e-9     phi
 *   pm3r_q_rate       rad/s       Q6.25  +-64         3.0e-8     dphi
 *   pm3r_q_angacc     rad/s^2     Q11.20 +-2048       9.5e-7     ddphi
 *   pm3r_q_angjerk    rad/s^3     Q16.15 +-65536      3.1e-5     dddphi
 *   pm3r_q_len        m           Q3.28  +-8          3.7e-9     geometry, q, strokes, lead
 *   pm3r_q_vel        m/s         Q6.25  +-64         3.0e-8     qd
 *   pm3r_q_acc        m/s^2       Q9.22  +-512        2.4e-7     qdd, gravity
 *   pm3r_q_jerk       m/s^3       Q13.18 +-8192       3.8e-6     qddd
 *   pm3r_q_mass       kg          Q8.23  +-256        1.2e-7     masses
 *   pm3r_q_inertia    kg*m^2      Q2.29  +-4          1.9e-9     inertias
 *   pm3r_q_force      N           Q17.14 +-131072     6.1e-5     external force
 *   pm3r_q_moment     N*m         Q14.17 +-16384      7.6e-6     external moment
 *   pm3r_q_torque     N*m         Q10.21 +-1024       4.8e-7     motor torques
 *   pm3r_q_power      W           Q17.14 +-131072     6.1e-5     motor powers
 *
 * Why these. The default machine (docs/model.md, default.json) is 0.3 m tall. The limits
 * envelope the formats are sized for is default.json's: |phi| <= 0.5 rad, |dphi| <= 10 rad/s,
 * |ddphi| <= 200 rad/s^2, |dddphi| <= 1e4 rad/s^3 (a 200 rad/s^2 step reached in 20 ms), which
 * keeps the inertial torques within 5.1 N*m, 1.3 times the motors' 3.8 N*m peak; and a wrench
 * of up to 5 kN at 0.5 m plus 500 N*m. Over that envelope (sampled at the corners of the rate
 * box, guard passing) the largest values are |omega| 15 rad/s, |alpha| 424 rad/s^2, |jerk|
 * 2.4e4 rad/s^3 (bound 5.4e4), |qd| 2.3 m/s, |qdd| 73 m/s^2, |qddd| 4.6e3 m/s^3, strut and
 * slider forces 3.1 kN, |tau| 5.1 N*m without external wrench and 370 N*m with the largest.
 * Each format holds its worst case with a margin of 1.8x (qddd) to 7x (qdd); the fraction bits
 * left over keep the error well below the tolerances on slow trajectories too (qddd to 1e-4 of
 * a 0.5 m/s^3 peak is 13 LSB of Q13.18). Angular and linear rates share Q6.25 so that
 * omega x r needs no realignment; the rate products of alpha use Q11.20.
 *
 * Envelope that pm3r_init_q31 accepts (PM3R_ERR_PARAM otherwise), so that no intermediate can
 * wrap and the reciprocals have fixed formats: every component of h, a_i, b_i, d_i within
 * +-1 m, |a_i| in [1 cm, 1 m], l_i in [2 cm, 1 m], lead in [0.8 mm, 0.78 m] per rev;
 * l_i * inverse_index_min >= 1/64 m (so 1/(u.e) <= 64 /m) and direct_index_min >= 1/64; the
 * strut's torque coefficients (lead / 2 pi) m_s (1 - k) and (lead / 2 pi) |m_s k (1 - k) -
 * I_t / l^2| at most 16 kg*m (the default machine's are below 1e-3); each
 * other limit positive and at most half its format's range (phi_max <= 2 rad, dphi_max <= 32
 * rad/s, ddphi_max <= 1024 rad/s^2, dddphi_max <= 32768 rad/s^3, force_max <= 65536 N,
 * moment_max <= 8192 N*m, point_max <= 4 m).
 *
 * Overflow. Intermediates are 64-bit where products are formed; every narrowing to 32 bits
 * whose range the envelope does not guarantee is checked. A step whose kinematics or torque
 * would leave its format returns PM3R_ERR_OVERFLOW and writes nothing: values never wrap.
 * A few intermediates are held to half their format instead, so that the sums of products
 * they enter need no per-product cut (the proofs are at each sum in src/core): the joints'
 * relative speed ud within 32 m/s, (omega x r) x u within 32 m^2/s and its rate within
 * 256 m^2/s^2, a strut force's axial part within 65,536 N; past these, also OVERFLOW (on the
 * default machine, |a| 0.12 m and l 0.25 m, the envelope keeps them below about 4.1 m/s,
 * 0.5 m^2/s, 20 m^2/s^2 and 3.1 kN).
 * Powers, diagnostics of torques that are in range, saturate instead at +-INT32_MAX raw
 * (+-131 kW, 35 times the motors' rating; reached only with the largest wrench at the largest
 * rates). Inside the default envelope, the largest wrench included, no step overflows
 * (tested). PM3R_ERR_NOT_FINITE never occurs: an int32 is finite.
 * Rounding: outputs round to nearest; internal shifts truncate towards -inf (arithmetic shift),
 * far below the tolerances. Square root, sin/cos and reciprocals are integer routines
 * (src/core/pm3r_math_q31.h); the internal scalings are stated at each product. */
#ifndef PM3R_CORE_Q31_H
#define PM3R_CORE_Q31_H

#include <stdint.h>

#include "pm3r_core.h"
#include "pm3r_status.h"

typedef int32_t pm3r_q_unit;    /* 1,       Q1.30 */
typedef int32_t pm3r_q_angle;   /* rad,     Q2.29 */
typedef int32_t pm3r_q_rate;    /* rad/s,   Q6.25 */
typedef int32_t pm3r_q_angacc;  /* rad/s^2, Q11.20 */
typedef int32_t pm3r_q_angjerk; /* rad/s^3, Q16.15 */
typedef int32_t pm3r_q_len;     /* m,       Q3.28 */
typedef int32_t pm3r_q_vel;     /* m/s,     Q6.25 */
typedef int32_t pm3r_q_acc;     /* m/s^2,   Q9.22 */
typedef int32_t pm3r_q_jerk;    /* m/s^3,   Q13.18 */
typedef int32_t pm3r_q_mass;    /* kg,      Q8.23 */
typedef int32_t pm3r_q_inertia; /* kg*m^2,  Q2.29 */
typedef int32_t pm3r_q_force;   /* N,       Q17.14 */
typedef int32_t pm3r_q_moment;  /* N*m,     Q14.17 */
typedef int32_t pm3r_q_torque;  /* N*m,     Q10.21 */
typedef int32_t pm3r_q_power;   /* W,       Q17.14 */

/* Fraction bits of each format (raw = value * 2^PM3R_QF_...). */
#define PM3R_QF_UNIT 30
#define PM3R_QF_ANGLE 29
#define PM3R_QF_RATE 25
#define PM3R_QF_ANGACC 20
#define PM3R_QF_ANGJERK 15
#define PM3R_QF_LEN 28
#define PM3R_QF_VEL 25
#define PM3R_QF_ACC 22
#define PM3R_QF_JERK 18
#define PM3R_QF_MASS 23
#define PM3R_QF_INERTIA 29
#define PM3R_QF_FORCE 14
#define PM3R_QF_MOMENT 17
#define PM3R_QF_TORQUE 21
#define PM3R_QF_POWER 14

/* One outer chain's geometry and bodies (the fields of pm3r_chain_params_f32). */
typedef struct pm3r_chain_params_q31 {
    pm3r_q_len a[3];               /* m, platform frame: joint A_i relative to O' */
    pm3r_q_len b[3];               /* m, base frame: origin of the slider's travel (q = 0) */
    pm3r_q_len d[3];               /* m, base frame: joint C_i relative to the screw axis */
    pm3r_q_unit e[3];              /* unit vector, base frame: slider direction */
    pm3r_q_len strut_length;       /* m, C_i to A_i (l_i > 0) */
    pm3r_q_mass strut_mass;        /* kg */
    pm3r_q_len strut_com;          /* m, strut centre of mass from C_i along w_i (l_g) */
    pm3r_q_inertia strut_inertia_t; /* kg*m^2, about the strut's centre, transverse to w_i */
    pm3r_q_inertia strut_inertia_a; /* kg*m^2, about w_i (checked; with zero spin about the
                                     * strut it drops out of the torques) */
    pm3r_q_mass slider_mass;       /* kg */
    pm3r_q_len lead;               /* m per motor revolution: theta = (2 pi / lead) q */
    pm3r_q_inertia screw_inertia;  /* kg*m^2, lead screw about e_i */
    pm3r_q_inertia rotor_inertia;  /* kg*m^2, motor rotor with coupler about its axis */
    pm3r_q_len stroke_min;         /* m, least q_i the slider may reach */
    pm3r_q_len stroke_max;         /* m, greatest q_i */
} pm3r_chain_params_q31;

/* The guard's thresholds and the input envelope. An input past a limit is refused. */
typedef struct pm3r_limits_q31 {
    pm3r_q_unit inverse_index_min; /* refuse when inverse_index < this */
    pm3r_q_unit direct_index_min;  /* refuse when direct_index < this */
    pm3r_q_angle phi_max;          /* rad, |phi_k| for each k */
    pm3r_q_rate dphi_max;          /* rad/s, |dphi_k| */
    pm3r_q_angacc ddphi_max;       /* rad/s^2, |ddphi_k| */
    pm3r_q_angjerk dddphi_max;     /* rad/s^3, |dddphi_k| */
    pm3r_q_force force_max;        /* N, each component of the external force */
    pm3r_q_moment moment_max;      /* N*m, each component of the external moment */
    pm3r_q_len point_max;          /* m, each component of the external force's point */
} pm3r_limits_q31;

typedef struct pm3r_params_q31 {
    pm3r_q_len h[3];                        /* m, base frame: O' (the fixed point) */
    pm3r_q_inertia platform_inertia[3][3];  /* kg*m^2, platform frame, about O' */
    pm3r_q_acc gravity[3];                  /* m/s^2, base frame */
    pm3r_chain_params_q31 chain[PM3R_NUM_CHAINS];
    pm3r_limits_q31 limits;
} pm3r_params_q31;

/* What pm3r_init_q31 precomputes; read-only for the step functions. */
typedef struct pm3r_chain_const_q31 {
    pm3r_q_len a[3];
    pm3r_q_unit e[3];
    pm3r_q_len hbd[3];            /* m, h - b_i - d_i */
    pm3r_q_len stroke_min, stroke_max;
    pm3r_q_len strut_length;      /* m, l_i */
    int32_t inv_l;                /* 1/m, Q11.20: 1 / l_i (<= 50) */
    int32_t inv_l2;               /* 1/m^2, Q13.18: 1 / l_i^2 (<= 2500) */
    int32_t inv_al;               /* 1/m^2, Q13.18: 1 / (|a_i| l_i) (<= 5000) */
    pm3r_q_mass strut_it_over_l2; /* kg, I_t / l^2 */
    pm3r_q_mass strut_e_mass;     /* kg, m_s k - m_s k^2 - I_t / l^2 (k = l_g / l) */
    pm3r_q_mass strut_f_mass;     /* kg, m_s k^2 + I_t / l^2 */
    int32_t slider_tau_per_acc;   /* kg*m, Q5.26: m_slider lead / 2 pi */
    int32_t screw_tau_per_acc;    /* kg*m, Q5.26: I_screw 2 pi / lead */
    int32_t rotor_tau_per_acc;    /* kg*m, Q5.26: I_rotor 2 pi / lead */
    int32_t spin_tau_per_acc;     /* kg*m, Q5.26: the sum of the two above */
    /* the strut's torque through c per unit of qdd, of e.udd and of ws2 u.e (docs/model.md's
     * c times -lead / 2 pi, see pm3r_ff_q31.c), each within +-16 kg*m (2^30 raw, init's
     * envelope) */
    int32_t strut_tau_qdd;        /* kg*m, Q5.26: (lead / 2 pi) m_s (1 - k) */
    int32_t strut_tau_eu;         /* kg*m, Q5.26: (lead / 2 pi)(m_s k (1 - k) - I_t / l^2) */
    int32_t strut_tau_w2;         /* kg*m, Q5.26: -(lead / 2 pi) I_t / l^2 */
    int32_t m_per_rev;            /* m/rad, Q-3.34: lead / 2 pi */
    int32_t rad_per_m;            /* rad/m, Q13.18: 2 pi / lead */
    /* gravity's constant parts (the strut's weight W = m_s g does not depend on the pose):
     * the torque through c, -(lead/2 pi)(1 - k) e.W, the slider's -(lead/2 pi) m_sl e.g, and the
     * force k W whose moment r x k W enters V */
    pm3r_q_torque strut_grav_tau;
    pm3r_q_torque slider_grav_tau;
    pm3r_q_force strut_grav_f[3];
} pm3r_chain_const_q31;

typedef struct pm3r_instance_q31 {
    pm3r_chain_const_q31 chain[PM3R_NUM_CHAINS];
    pm3r_q_inertia platform_inertia[3][3];
    pm3r_limits_q31 limits;
} pm3r_instance_q31;

/* One setpoint: the platform's orientation and its first three time derivatives. */
typedef struct pm3r_setpoint_q31 {
    pm3r_q_angle phi[3];        /* rad */
    pm3r_q_rate dphi[3];        /* rad/s */
    pm3r_q_angacc ddphi[3];     /* rad/s^2 */
    pm3r_q_angjerk dddphi[3];   /* rad/s^3 */
} pm3r_setpoint_q31;

/* An external wrench on the platform: a force at a point fixed in the platform, plus a moment. */
typedef struct pm3r_wrench_q31 {
    pm3r_q_force force[3];   /* N, base frame */
    pm3r_q_len point[3];     /* m, platform frame, relative to O' */
    pm3r_q_moment moment[3]; /* N*m, base frame */
} pm3r_wrench_q31;

typedef struct pm3r_kin_q31 {
    pm3r_q_len q[3];      /* m, slider travel */
    pm3r_q_vel qd[3];     /* m/s */
    pm3r_q_acc qdd[3];    /* m/s^2 */
    pm3r_q_jerk qddd[3];  /* m/s^3 */
    pm3r_q_unit inverse_index; /* min_i (w_i . e_i) */
    pm3r_q_unit direct_index;  /* |det M| / prod_i(|r_ai| l_i) */
} pm3r_kin_q31;

/* Fast path: the kinematics and the total feedforward torque. */
typedef struct pm3r_ff_q31 {
    pm3r_kin_q31 kin;
    pm3r_q_torque tau[3];  /* N*m, at motor i's shaft, positive driving theta_i up */
    pm3r_q_power power[3]; /* W, tau_i * dtheta_i */
} pm3r_ff_q31;

/* Full path: the torque split by cause and by body, and the powers the same ways.
 * tau_cause[c][i] sums over c exactly to tau[i]; tau_body[b][i] sums over b exactly to tau[i];
 * tau_cause[PM3R_CAUSE_EXT] equals tau_body[PM3R_BODY_EXT]. Each power is its own torque times
 * dtheta_i, rounded, so the power parts sum to power[i] within 2 LSB (causes) and 3 LSB
 * (bodies) where none saturates (see Overflow above). */
typedef struct pm3r_ff_full_q31 {
    pm3r_kin_q31 kin;
    pm3r_q_torque tau[3];
    pm3r_q_torque tau_cause[PM3R_NUM_CAUSES][3];
    pm3r_q_torque tau_body[PM3R_NUM_BODIES][3];
    pm3r_q_power power[3];
    pm3r_q_power power_cause[PM3R_NUM_CAUSES][3];
    pm3r_q_power power_body[PM3R_NUM_BODIES][3];
} pm3r_ff_full_q31;

/* Checks every parameter (positive lengths, masses, inertias and lead; unit e_i; stroke_min <
 * stroke_max; thresholds in (0, 1); positive limits; the envelope above) and fills S.
 * Returns PM3R_OK, or PM3R_ERR_PARAM with S unchanged. */
pm3r_status pm3r_init_q31(pm3r_instance_q31 *S, const pm3r_params_q31 *params);

/* Inverse kinematics and the guard. Returns PM3R_OK, or the first refusal found in this order:
 * INPUT_LIMIT, UNREACHABLE, STROKE, INVERSE_SINGULAR, DIRECT_SINGULAR; then OVERFLOW if a
 * derivative leaves its format. Writes *out only on PM3R_OK. */
pm3r_status pm3r_ik_step_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             pm3r_kin_q31 *out);

/* Kinematics, guard and total torque. ext may be NULL (no external wrench); its components
 * are checked against the limits with the setpoint's (INPUT_LIMIT). */
pm3r_status pm3r_ff_step_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                             const pm3r_wrench_q31 *ext, pm3r_ff_q31 *out);

/* Kinematics, guard, torque and its decomposition. ext may be NULL. */
pm3r_status pm3r_ff_step_full_q31(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                                  const pm3r_wrench_q31 *ext, pm3r_ff_full_q31 *out);

#endif
