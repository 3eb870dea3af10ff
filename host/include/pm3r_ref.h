/* pm3r_ref.h: the C ABI of the pm3r reference model (host/, C++17 on Eigen, double precision).
 *
 * The C tests and the Python bridge call this very model, never a copy of it. Plain structs and
 * arrays in SI units; the frames and conventions are those of docs/model.md and of
 * firmware/include/pm3r/pm3r_core_f32.h (the same field names where the two meet).
 * Functions return 0 on success and a negative code on failure; where they take err/err_len they
 * write a NUL-terminated message there (may be NULL). Nothing is allocated except by the
 * trajectory constructor, whose result pm3r_ref_trajectory_free releases. */
#ifndef PM3R_REF_H
#define PM3R_REF_H

#include <stddef.h>

/* The parameter structs, the return codes and the parameter library (generated from
 * tools/machine_schema.py). */
#include "pm3r_params.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PM3R_REF_CAUSES 4 /* acceleration, velocity, gravity, external: as pm3r_cause */
#define PM3R_REF_BODIES 6 /* platform, strut, slider, screw, rotor, external: as pm3r_body */

/* Angular-velocity map: exact (default) or the paper's Eq. 2, omega = dphi (valid near 0). */
enum { PM3R_REF_MAP_EXACT = 0, PM3R_REF_MAP_PAPER = 1 };

/* One evaluation's input: orientation, its derivatives, and the external wrench. */
typedef struct pm3r_ref_input {
    double phi[3], dphi[3], ddphi[3], dddphi[3]; /* rad, rad/s, rad/s^2, rad/s^3 */
    double force[3];  /* N, base frame */
    double point[3];  /* m, platform frame, relative to O' */
    double moment[3]; /* N*m, base frame */
} pm3r_ref_input;

typedef struct pm3r_ref_output {
    double omega[3], alpha[3], jerk[3];     /* rad/s.., base frame */
    double q[3], qd[3], qdd[3], qddd[3];    /* m, m/s, m/s^2, m/s^3 */
    double theta[3], dtheta[3], ddtheta[3]; /* rad, rad/s, rad/s^2 at the motors */
    double w[3][3];                         /* strut unit vectors, base frame */
    double strut_euler[3][2];               /* rad, Eq. 5: [i][0] about z, [i][1] about y' */
    double strut_omega[3][3];               /* rad/s, zero spin about the strut */
    double strut_alpha[3][3];               /* rad/s^2 */
    double jq[3][3];                        /* qd = jq omega, m/rad */
    double inverse_index;                   /* min_i w_i.e_i */
    double direct_index;                    /* |det M| / prod |r_ai| l_i */
    double jq_condition;                    /* 2-norm condition number of jq */
    int guard;                              /* 0, or the PM3R_REF_ERR_* the firmware guard gives */
    double tau[3];                          /* N*m at motor shafts */
    double tau_cause[PM3R_REF_CAUSES][3];
    double tau_body[PM3R_REF_BODIES][3];
    double power[3];                        /* W */
    double power_cause[PM3R_REF_CAUSES][3];
    double power_body[PM3R_REF_BODIES][3];
    double kinetic_energy;                  /* J, all moving bodies */
    double potential_energy;                /* J, gravity, zero at z = 0 of the base */
    double external_power;                  /* W, power of the external wrench on the platform */
} pm3r_ref_output;

/* sizeof checks for bindings (ctypes) that mirror these structs. */
size_t pm3r_ref_sizeof_params(void);
size_t pm3r_ref_sizeof_input(void);
size_t pm3r_ref_sizeof_output(void);

/* Parameters from a JSON file or text: pm3r_params_load/_parse/_check (pm3r_params.h, the same
 * rules and messages), and the home pose must assemble, inside the strokes, and pass the guard
 * (refused naming "home"). */
int pm3r_ref_params_load(const char *path, pm3r_ref_params *out, char *err, size_t err_len);
int pm3r_ref_params_parse(const char *json, pm3r_ref_params *out, char *err, size_t err_len);
/* Re-checks a params struct filled in by hand. */
int pm3r_ref_params_check(const pm3r_ref_params *params, char *err, size_t err_len);

/* The full model at one instant. Returns 0 with out filled (out->guard holds the verdict the
 * firmware guard would give), or PM3R_REF_ERR_NOT_FINITE / _UNREACHABLE (no chain assembly) /
 * _INVERSE_SINGULAR (w.e <= 0) / _DIRECT_SINGULAR (det = 0) when the model has no value there. */
int pm3r_ref_evaluate(const pm3r_ref_params *params, int map, const pm3r_ref_input *in,
                      pm3r_ref_output *out, char *err, size_t err_len);

/* Friction torque acting on each motor shaft at motor speeds dtheta (rad/s), N*m (see
 * pm3r_ref_chain). Returns 0, or PM3R_REF_ERR_ARG / _NOT_FINITE. */
int pm3r_ref_friction(const pm3r_ref_params *params, const double dtheta[3], double tau_friction[3]);

/* Forward dynamics: the state (phi, dphi), the torques applied at the motor shafts, gravity
 * (params->gravity), the external wrench and, if asked, the machine's friction, to the
 * accelerations. The inverse dynamics is affine in alpha at a state: tau_model = A alpha + b;
 * the shafts' balance tau_model = tau + tau_friction gives alpha = A^-1 (tau + tau_friction - b),
 * then ddphi from alpha through the angular-velocity map. */
typedef struct pm3r_ref_fd_input {
    double phi[3], dphi[3]; /* rad, rad/s */
    double tau[3];          /* N*m, applied at the motor shafts */
    double force[3];        /* N, base frame (the external wrench, as in pm3r_ref_input) */
    double point[3];        /* m, platform frame, relative to O' */
    double moment[3];       /* N*m, base frame */
    int friction;           /* 1: the machine's friction acts; 0: frictionless */
} pm3r_ref_fd_input;

typedef struct pm3r_ref_fd_output {
    double ddphi[3];          /* rad/s^2 */
    double omega[3], alpha[3];/* rad/s, rad/s^2, base frame */
    double q[3], qd[3];       /* m, m/s: slider positions and speeds */
    double theta[3], dtheta[3]; /* rad, rad/s at the motors */
    double tau_friction[3];   /* N*m acting on each shaft (0 without friction) */
    double kinetic_energy;    /* J */
    double potential_energy;  /* J */
    double inverse_index, direct_index; /* as pm3r_ref_output */
    double a_condition;       /* 2-norm condition number of A */
} pm3r_ref_fd_output;

size_t pm3r_ref_sizeof_fd_input(void);
size_t pm3r_ref_sizeof_fd_output(void);

/* Computed as M alpha = Jtheta^T (tau + tau_friction) + f (A = Jtheta^-T M, b = -Jtheta^-T f, M the
 * mechanism's inertia in omega-space, positive definite everywhere), so nothing is inverted that
 * can be singular except Jtheta and E. Singular cases: the model's own (no assembly, w.e = 0, a
 * direct singularity det = 0 where Jtheta and so A have no value: approaching it, A's condition
 * grows without bound as the motors lose authority over one direction of motion); and, with the
 * exact map, phi_y = +-pi/2, where E (omega = E dphi, det E = cos phi_y) is singular.
 * Returns 0 with out filled, or PM3R_REF_ERR_ARG (bad map, friction not 0/1, phi_y at +-pi/2),
 * _NOT_FINITE, _UNREACHABLE, _INVERSE_SINGULAR, _DIRECT_SINGULAR with a message; out is then
 * untouched. The guard's limits are not applied: a plant may go where a drive must not. */
int pm3r_ref_forward_dynamics(const pm3r_ref_params *params, int map, const pm3r_ref_fd_input *in,
                              pm3r_ref_fd_output *out, char *err, size_t err_len);

/* Forward kinematics: slider positions q (m) to the orientation phi (rad) by Newton-Raphson
 * from phi_start, until max |q(phi) - q| <= tol (m) within max_iter iterations. Returns 0 with
 * phi and *iterations, or PM3R_REF_ERR_ARG, _NOT_FINITE, _UNREACHABLE (an iterate leaves the
 * workspace or q is outside a stroke), _DIRECT_SINGULAR (the Jacobian is singular on the way or
 * at the answer, by the machine's direct index threshold) or _NO_CONVERGENCE, with a message;
 * phi is then untouched. Jacobian dq/dphi = Jq E; each step cut to 0.2 rad (largest component);
 * *iterations counts the steps taken (0: phi_start is the answer). One q may have several
 * orientations (on both sides of a direct singularity): the one near phi_start is found. */
int pm3r_ref_forward_kinematics(const pm3r_ref_params *params, const double q[3],
                                const double phi_start[3], double tol, int max_iter, double phi[3],
                                int *iterations, char *err, size_t err_len);

/* Trajectories: built-ins by name (see pm3r_ref_trajectory_name) or a CSV file with
 * t,phi_x,phi_y,phi_z,dphi_x,...,dddphi_z. */
typedef struct pm3r_ref_trajectory pm3r_ref_trajectory;
int pm3r_ref_trajectory_count(void);
const char *pm3r_ref_trajectory_name(int index);        /* NULL past the end */
const char *pm3r_ref_trajectory_description(int index);
int pm3r_ref_trajectory_new(const char *name_or_path, pm3r_ref_trajectory **out, char *err,
                            size_t err_len);
void pm3r_ref_trajectory_free(pm3r_ref_trajectory *traj);
double pm3r_ref_trajectory_duration(const pm3r_ref_trajectory *traj); /* s, natural length */
/* Orientation and derivatives at t (s). */
int pm3r_ref_trajectory_sample(const pm3r_ref_trajectory *traj, double t, double phi[3],
                               double dphi[3], double ddphi[3], double dddphi[3]);

/* Energy of each motor over n samples of power (row-major n x 3, W) and torque (n x 3, N*m) at
 * times t (s): trapezoid rule for the net work and for the work with no regeneration
 * (integral of max(P, 0)). */
typedef struct pm3r_ref_energy {
    double work[3];          /* J, net */
    double work_no_regen[3]; /* J */
    double tau_peak[3];      /* N*m, max |tau| */
    double tau_rms[3];       /* N*m, time-weighted RMS (trapezoid) */
    double power_peak[3];    /* W, max |P| */
} pm3r_ref_energy;
int pm3r_ref_energy_compute(const double *t, const double *power, const double *tau, size_t n,
                            pm3r_ref_energy *out);

/* ---- Identification: the inverse dynamics in regressor form (docs/identification.md) ----
 *
 * tau = Y(phi, dphi, ddphi) p: the motor torques (N*m, what the motors supply, friction
 * included) are linear in the PM3R_REF_ID_PARAMS dynamic parameters p, in this order:
 *   0..5   platform inertia about O', platform frame: Ixx, Ixy, Ixz, Iyy, Iyz, Izz (kg*m^2)
 *   6 + 6 i + PM3R_REF_ID_*: chain i (0..2): strut mass m_s (kg), first moment m_s l_g (kg*m,
 *          l_g = strut_com, from C_i along the strut), transverse inertia about C_i
 *          I_t + m_s l_g^2 (kg*m^2), slider mass (kg), screw inertia, rotor inertia (kg*m^2)
 *   24 + 2 i: chain i's friction: coulomb (N*m, column tanh(dtheta_i / friction_omega_s)),
 *          viscous (N*m*s/rad, column dtheta_i); friction_omega_s is taken from the machine.
 * The platform mass and the struts' axial inertia never enter (the platform's centre is fixed,
 * a strut has no spin about its axis). Exact angular-velocity map. */
#define PM3R_REF_ID_PARAMS 30
#define PM3R_REF_ID_CONDITION_MAX 1000.0 /* default refusal bound, see docs/identification.md */
#define PM3R_REF_ID_HELD_RATIO 0.1 /* std dev / (|nominal| + |estimate|) above which a base
                                      parameter is held at nominal, see pm3r_ref_id_fit */
enum { PM3R_REF_ID_PLATFORM = 0, PM3R_REF_ID_CHAIN = 6, PM3R_REF_ID_FRICTION = 24 };
enum {
    PM3R_REF_ID_STRUT_MASS = 0,
    PM3R_REF_ID_STRUT_MOMENT = 1,
    PM3R_REF_ID_STRUT_INERTIA_C = 2,
    PM3R_REF_ID_SLIDER_MASS = 3,
    PM3R_REF_ID_SCREW_INERTIA = 4,
    PM3R_REF_ID_ROTOR_INERTIA = 5
};

/* "platform.Ixx", "chain1.strut_mass", ..., "chain3.friction_viscous"; NULL out of range. */
const char *pm3r_ref_id_name(int index);
/* p of a machine. Returns 0 or PM3R_REF_ERR_ARG. */
int pm3r_ref_id_vector(const pm3r_ref_params *params, double p[PM3R_REF_ID_PARAMS]);
/* Y at one state (row-major, y[motor][parameter]). Returns 0, or the codes of pm3r_ref_evaluate
 * where the model has no value, or PM3R_REF_ERR_PARAM (friction_omega_s <= 0). */
int pm3r_ref_id_regressor(const pm3r_ref_params *params, const double phi[3], const double dphi[3],
                          const double ddphi[3], double y[3][PM3R_REF_ID_PARAMS], char *err,
                          size_t err_len);

/* The base parameters of a machine, found by QR with column pivoting of Y stacked over `states`
 * random states within the limits (splitmix64 from seed): base_k = sum_j combination[k][j] p_j
 * for k < rank, and Y p = sum_k Y[:, column[k]] base_k at every state. */
typedef struct pm3r_ref_id_base {
    int rank;
    int column[PM3R_REF_ID_PARAMS];                             /* first rank entries used */
    double combination[PM3R_REF_ID_PARAMS][PM3R_REF_ID_PARAMS]; /* first rank rows used */
} pm3r_ref_id_base;
int pm3r_ref_id_base_find(const pm3r_ref_params *params, unsigned long long seed, int states,
                     pm3r_ref_id_base *out, char *err, size_t err_len);
/* The base set in words, one base parameter a line (NUL-terminated, truncated to text_len).
 * Returns the length of the whole text (as snprintf), or PM3R_REF_ERR_ARG. */
int pm3r_ref_id_base_describe(const pm3r_ref_id_base *base, char *text, size_t text_len);

/* One measured sample: state and the torques the motors supplied. */
typedef struct pm3r_ref_id_sample {
    double phi[3], dphi[3], ddphi[3]; /* rad, rad/s, rad/s^2 */
    double tau[3];                    /* N*m at the motor shafts */
} pm3r_ref_id_sample;

typedef struct pm3r_ref_id_fit {
    pm3r_ref_id_base base;                  /* of the nominal machine */
    double estimate[PM3R_REF_ID_PARAMS];    /* first base.rank entries: the base parameters */
    double std_dev[PM3R_REF_ID_PARAMS];     /* their standard deviations (WLS covariance) */
    double nominal[PM3R_REF_ID_PARAMS];     /* their nominal values */
    int held[PM3R_REF_ID_PARAMS];           /* 1: not determined by these data (std dev above
                                               PM3R_REF_ID_HELD_RATIO of its size): held at
                                               nominal, the others fitted without it */
    double condition;                       /* weighted, column-normalised stacked regressor */
    double residual_rms[3];                 /* N*m, per motor, after the fit */
    double sigma[3];                        /* N*m, per motor: the ordinary pass's residual */
    size_t samples;
} pm3r_ref_id_fit;

/* Two-step weighted least squares of the base parameters of the nominal machine from n
 * samples. condition_max <= 0 takes PM3R_REF_ID_CONDITION_MAX. Refused (PM3R_REF_ERR_ARG with
 * the reason) when n < 4 * rank or the condition number is above the bound; a sample where the
 * model has no value gives that code. out is filled only on success. */
int pm3r_ref_id_fit_run(const pm3r_ref_params *nominal, const pm3r_ref_id_sample *samples, size_t n,
                    double condition_max, pm3r_ref_id_fit *out, char *err, size_t err_len);
/* The physical machine of a fit: the nominal machine with each base parameter's excess assigned
 * to its own column's parameter (identified[j] = 1), the merged partners kept nominal (0).
 * Refused (PM3R_REF_ERR_PARAM, the reason named) when not physical: a mass or inertia <= 0, the
 * platform inertia not positive definite, the strut's centre off the strut, friction < 0. */
int pm3r_ref_id_physical(const pm3r_ref_params *nominal, const pm3r_ref_id_fit *fit,
                         pm3r_ref_params *out, int identified[PM3R_REF_ID_PARAMS], char *err,
                         size_t err_len);
/* Writes the machine file at nominal_path with the dynamic parameters of machine (the rest of
 * the file as it was) to out_path, after checking that it loads. */
int pm3r_ref_id_write_machine(const char *nominal_path, const pm3r_ref_params *machine,
                              const char *out_path, char *err, size_t err_len);

/* An excitation trajectory for identification (excitation.cpp): a finite Fourier series per axis,
 * at rest at home at t = 0 and t = period, within the limits, strokes and guard thresholds, its
 * coefficients minimising the condition number of the stacked base regressor (Nelder-Mead). */
typedef struct pm3r_ref_excitation_options {
    double period;            /* s, 1 / base frequency (default 5 when <= 0) */
    int harmonics;            /* default 5 when <= 0 */
    unsigned long long seed;  /* start of the search */
    int evaluations;          /* bound on objective evaluations (default 3000 when <= 0) */
} pm3r_ref_excitation_options;
/* *out as from pm3r_ref_trajectory_new (free with pm3r_ref_trajectory_free); *condition that of
 * the base regressor along it (may be NULL). */
int pm3r_ref_excitation_new(const pm3r_ref_params *params, const pm3r_ref_excitation_options *opt,
                            pm3r_ref_trajectory **out, double *condition, char *err, size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
