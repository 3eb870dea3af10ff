/* pm3r_servo.h: the servo loops of one pm3r axis, run by the drive (pm3r_drive.h) in
 * closed-loop mode at every control cycle on the encoder count the port reads. Float
 * (pm3r_servo_*_f32, src/app/pm3r_servo_f32.c) and fixed point (pm3r_servo_*_q31,
 * src/app/pm3r_servo_q31.c, no float in its step), the same structs, fields and functions, as
 * CMSIS-DSP pairs its _f32 and _q31 functions; the parameters they share in
 * src/app/pm3r_servo.c. docs/servo.md derives the gains and timing.
 *
 * Per cycle k, at the encoder sample time t_k (motor angle theta, rad, at the motor shaft):
 *   theta_k    = count_k * 2 pi / cpr                          (absolute; counts wrap mod 2^32)
 *   omega_k    = (count_k - count_{k-1}) * 2 pi / (cpr T)      the plain one-cycle difference:
 *                the mean speed over [t_k - T, t_k], i.e. the speed at t_k - T/2 to second
 *                order; its quantum is 2 pi / (cpr T) (0.060 rad/s at 2^20 counts, 10 kHz)
 *   e_k        = theta_cmd(t_k) - theta_k                      following error
 *   omega_r    = omega_cmd(t_k - T/2) + Kp e_k                 position loop (P)
 *   e_v        = omega_r - omega_k                             speed error, both at t_k - T/2
 *   tau_ff     = s_t tau_core(t_k + T/2)                       torque FF at the mid-point of
 *              + s_f (C tanh(w/w_s) + B w), w = omega_cmd(t_k + T/2)    the held interval
 *   tau        = clamp(tau_ff + Kv e_v + I_k, +-torque_peak)   velocity loop (PI)
 *   I_k        = I_{k-1} + Ki T e_v, not taken when tau is clamped and e_v pushes further into
 *                the clamp (conditional integration), and I_k itself kept within +-torque_peak
 * held over [t_k, t_k + T]. s_t, s_f in [0, 1] are the feedforward switches (SET_FF): each
 * moves towards its target by T / ff_ramp per cycle, so switching never steps the torque by
 * more than |term| T / ff_ramp in one cycle (bumpless). In the hold (the safe state after a
 * fault) the command is the angle measured at the fault, at rest, both FF terms off at once.
 *
 * Gains from the axis' reflected inertia J (kg*m^2 at the motor shaft) and the bandwidths:
 *   Kv = J 2 pi fv (N*m*s/rad), Ki = Kv 2 pi fi (N*m/rad), Kp (1/s) as given.
 *
 * Fixed point (the q31 servo). Qm.n: value = raw * 2^-n, range [-2^m, 2^m), LSB 2^-n. Every
 * narrowing saturates at the format's ends; no value wraps:
 *
 *   type               unit        Q        range      LSB       holds
 *   pm3r_q_sangle      rad         Q9.22    +-512      2.4e-7    motor angles, following error
 *   pm3r_q_sspeed      rad/s       Q12.19   +-4096     1.9e-6    motor speeds, alpha*T
 *   pm3r_q_torque      N*m         Q10.21   +-1024     4.8e-7    torques (the core's format)
 *   pm3r_q_sinteg      N*m         Q18.45   int64      2.8e-14   the velocity loop's integral
 *   pm3r_q_sgain_p     1/s         Q11.20   +-2048     9.5e-7    Kp
 *   pm3r_q_sgain_v     N*m*s/rad   Q4.27    +-16       7.5e-9    Kv, viscous friction
 *   pm3r_q_sgain_i     N*m/rad     Q4.27    +-16       7.5e-9    Ki T (integral gain per cycle)
 *   pm3r_q_sinvspeed   s/rad       Q11.20   +-2048     9.5e-7    1 / omega_s
 *   pm3r_q_unit        1           Q1.30    +-2        9.3e-10   FF switches s_t, s_f, tanh
 *   pm3r_q_sscale      (per unit)  Q31.32   int64      2.3e-10   conversions of the counts and
 *                      the core's q, qd, qdd into these formats (count -> rad, m -> rad, ...)
 * The angle format holds 81 revolutions either way (a 5 mm lead: +-0.4 m of travel); init
 * refuses a machine whose stroke needs more than half of it. tanh is a 129-point table on
 * [0, 8] (step 1/16) interpolated linearly: within 1.9e-4 of tanh (the f32 servo uses tanhf).
 *
 * Storage: the caller provides the instances; no heap, no globals, bounded time. */
#ifndef PM3R_SERVO_H
#define PM3R_SERVO_H

#include <stdint.h>

/* The same typedefs as pm3r_core_q31.h's (C11 allows the repetition). */
typedef int32_t pm3r_q_unit;      /* 1,         Q1.30 */
typedef int32_t pm3r_q_torque;    /* N*m,       Q10.21 */
typedef int32_t pm3r_q_sangle;    /* rad,       Q9.22 */
typedef int32_t pm3r_q_sspeed;    /* rad/s,     Q12.19 */
typedef int32_t pm3r_q_sgain_p;   /* 1/s,       Q11.20 */
typedef int32_t pm3r_q_sgain_v;   /* N*m*s/rad, Q4.27 */
typedef int32_t pm3r_q_sgain_i;   /* N*m/rad,   Q4.27 */
typedef int32_t pm3r_q_sinvspeed; /* s/rad,     Q11.20 */
typedef int64_t pm3r_q_sscale;    /* Q31.32 multiplier */
typedef int64_t pm3r_q_sinteg;    /* N*m,       Q18.45 */

#define PM3R_SQF_ANGLE 22
#define PM3R_SQF_SPEED 19
#define PM3R_SQF_TORQUE 21
#define PM3R_SQF_GAIN_P 20
#define PM3R_SQF_GAIN_V 27
#define PM3R_SQF_GAIN_I 27
#define PM3R_SQF_INVSPEED 20
#define PM3R_SQF_UNIT 30

/* Encoder resolution accepted, counts per revolution. */
#define PM3R_SERVO_CPR_MIN 256u
#define PM3R_SERVO_CPR_MAX 16777216u

/* Numbers apart from every other pm3r enum's (pm3r_drive.h lists the error space). */
typedef enum pm3r_servo_err {
    PM3R_SERVO_OK = 0,
    PM3R_SERVO_ERR_ARG = -48,   /* a NULL pointer */
    PM3R_SERVO_ERR_PARAM = -49, /* a parameter out of its range (pm3r_servo_params) */
    PM3R_SERVO_ERR_RANGE = -50  /* q31: a gain or the machine's stroke beyond its Q format */
} pm3r_servo_err;

/* A short English text for a pm3r_servo_err; never NULL. */
const char *pm3r_servo_err_str(int err);

/* The design values, SI, shared by both variants' init. Ranges checked by init. */
typedef struct pm3r_servo_params {
    double inertia;             /* kg*m^2 at the motor shaft, > 0 (pm3r_machine_axis_inertia) */
    double lead;                /* m per revolution, > 0: converts the core's q to theta */
    double stroke_max_abs;      /* m, the largest |q| of the stroke (q31 range check) */
    double period;              /* s, control cycle T: 1e-5..1e-2 */
    uint32_t encoder_cpr;       /* counts per revolution, PM3R_SERVO_CPR_MIN..MAX */
    double kp;                  /* 1/s, position loop gain: (0, pi fv] */
    double fv;                  /* Hz, velocity loop crossover: (0, 1 / (4 T)] */
    double fi;                  /* Hz, integral corner: [0, fv / 2] */
    double torque_peak;         /* N*m, the motor's peak: (0, 512] */
    double friction_coulomb;    /* N*m, >= 0 */
    double friction_viscous;    /* N*m*s/rad, >= 0 */
    double friction_omega_s;    /* rad/s, 1e-3..1e3 (or 0 with coulomb 0: no Coulomb term) */
    double following_error_max; /* rad, (0, 256] */
    double ff_ramp;             /* s, time of a feedforward switch: [T, 1] */
} pm3r_servo_params;

/* What the loops follow at cycle k, built from the core's values at the cycle's mid-point
 * t_k + T/2 by pm3r_servo_ref_core_f32/_q31 (docs/servo.md, "timing"). */
typedef struct pm3r_servo_ref_f32 {
    float theta;     /* rad, theta_cmd at t_k (the encoder sample) */
    float omega;     /* rad/s, omega_cmd at t_k - T/2 (the speed estimate's time) */
    float omega_mid; /* rad/s, omega_cmd at t_k + T/2 (friction feedforward) */
    float tau;       /* N*m, the core's torque at t_k + T/2 (torque feedforward) */
} pm3r_servo_ref_f32;

typedef struct pm3r_servo_ref_q31 {
    pm3r_q_sangle theta;
    pm3r_q_sspeed omega;
    pm3r_q_sspeed omega_mid;
    pm3r_q_torque tau;
} pm3r_servo_ref_q31;

/* One cycle's results. */
typedef struct pm3r_servo_out_f32 {
    float theta;           /* rad, measured */
    float omega;           /* rad/s, estimated */
    float following_error; /* rad, theta_cmd - theta */
    float tau;             /* N*m, the torque to hold over the cycle, after the limit */
    float tau_ff;          /* N*m, its feedforward part (both terms as switched) */
    uint8_t limited;       /* 1: tau was clamped to +-torque_peak */
    uint8_t over;          /* 1: |following_error| > following_error_max */
} pm3r_servo_out_f32;

typedef struct pm3r_servo_out_q31 {
    pm3r_q_sangle theta;
    pm3r_q_sspeed omega;
    pm3r_q_sangle following_error;
    pm3r_q_torque tau;
    pm3r_q_torque tau_ff;
    uint8_t limited;
    uint8_t over;
} pm3r_servo_out_q31;

typedef struct pm3r_servo_instance_f32 {
    /* Constants (init). */
    float kp, kv, ki_t;        /* 1/s, N*m*s/rad, N*m/rad (Ki T) */
    float rad_per_count;       /* rad */
    float speed_per_count;     /* rad/s: 2 pi / (cpr T) */
    float rad_per_m;           /* rad/m: 2 pi / lead */
    float half_period;         /* s, T / 2 */
    float torque_peak;         /* N*m */
    float coulomb, viscous, inv_omega_s; /* N*m, N*m*s/rad, s/rad */
    float following_error_max; /* rad */
    float ff_step;             /* per cycle: T / ff_ramp */
    /* State. */
    int32_t count_prev;        /* the last count read */
    float integral;            /* N*m */
    float s_torque, s_friction; /* the FF switches' positions, 0..1 */
    uint8_t ff_torque, ff_friction; /* their targets */
    uint8_t hold;              /* 1: holding theta_hold, FF off */
    uint8_t seed;              /* 1: armed, the next following step seeds (pm3r_servo_arm) */
    float theta_hold;          /* rad */
} pm3r_servo_instance_f32;

typedef struct pm3r_servo_instance_q31 {
    pm3r_q_sgain_p kp;
    pm3r_q_sgain_v kv;
    pm3r_q_sgain_i ki_t;
    pm3r_q_sscale angle_per_count; /* count -> Q9.22 */
    pm3r_q_sscale speed_per_count; /* count difference -> Q12.19 */
    pm3r_q_sscale rad_per_m;       /* Q3.28 m -> Q9.22 rad, and Q6.25 m/s -> Q12.19 rad/s */
    pm3r_q_sscale alpha_t;         /* Q9.22 m/s^2 -> Q12.19 rad/s: 2 pi T / lead */
    pm3r_q_sscale half_period;     /* Q12.19 rad/s -> Q9.22 rad: T / 2 */
    pm3r_q_torque torque_peak;
    pm3r_q_torque coulomb;
    pm3r_q_sgain_v viscous;
    pm3r_q_sinvspeed inv_omega_s;
    pm3r_q_sangle following_error_max;
    pm3r_q_unit ff_step;
    int32_t count_prev;
    pm3r_q_sinteg integral;
    pm3r_q_unit s_torque, s_friction;
    uint8_t ff_torque, ff_friction;
    uint8_t hold;
    uint8_t seed;
    pm3r_q_sangle theta_hold;
} pm3r_servo_instance_q31;

/* Defaults: Kp 50 1/s, fv 100 Hz, fi 20 Hz, 2^20 counts, T 100 us, following error 1 rad,
 * ff_ramp 10 ms; the machine's values (inertia, lead, stroke, torque, friction) zero. */
void pm3r_servo_params_default(pm3r_servo_params *p);

/* 1 if every field of p is within the range listed beside it, else 0 (both inits check it). */
int pm3r_servo_params_ok(const pm3r_servo_params *p);

/* Checks p, computes the gains and converts them; the instance starts reset at count 0 with
 * both FF targets on. Returns PM3R_SERVO_OK, or _ERR_ARG, _ERR_PARAM, _ERR_RANGE (q31) with
 * *s unchanged. */
pm3r_servo_err pm3r_servo_init_f32(pm3r_servo_instance_f32 *s, const pm3r_servo_params *p);
pm3r_servo_err pm3r_servo_init_q31(pm3r_servo_instance_q31 *s, const pm3r_servo_params *p);

/* Starts following from the current count: integral 0, the speed estimate from count on, no
 * hold, each FF switch at its target. */
void pm3r_servo_reset_f32(pm3r_servo_instance_f32 *s, int32_t count);
void pm3r_servo_reset_q31(pm3r_servo_instance_q31 *s, int32_t count);

/* Bumpless transfer: reset, and the next step, if it follows a reference (not a hold), takes
 * the reference's speed omega (at t_k - T/2) for its speed estimate, where one count has no
 * difference yet and an estimate of 0 on an axis already turning would kick the torque
 * towards the limit; and it starts the integral at the model torque that the feedforward as
 * switched does not carry, (1 - s_t) tau + (1 - s_f) friction (0 with both on), within the
 * peak, so that the first torque is the model's whatever the switches. A step in the hold
 * drops the seed. The drive arms with it (docs/servo.md). */
void pm3r_servo_arm_f32(pm3r_servo_instance_f32 *s, int32_t count);
void pm3r_servo_arm_q31(pm3r_servo_instance_q31 *s, int32_t count);

/* The safe state: from now on the loops hold the angle of the last count read, at rest, with
 * both FF terms off at once (the integral is kept: it holds the load). */
void pm3r_servo_hold_f32(pm3r_servo_instance_f32 *s);
void pm3r_servo_hold_q31(pm3r_servo_instance_q31 *s);

/* SET_FF: the targets of the torque and friction switches (each ramps over ff_ramp). */
void pm3r_servo_set_ff_f32(pm3r_servo_instance_f32 *s, uint8_t torque, uint8_t friction);
void pm3r_servo_set_ff_q31(pm3r_servo_instance_q31 *s, uint8_t torque, uint8_t friction);

/* The references of a cycle from the core's values of this axis at the cycle's mid-point
 * t_k + T/2: slider position q, speed qd, acceleration qdd and torque tau (the f32 core's
 * floats; the q31 core's Q3.28 m, Q6.25 m/s, Q9.22 m/s^2, Q10.21 N*m). With
 * theta = 2 pi q / lead etc.: theta(t_k) = theta - (omega - alpha T / 4) T / 2 (exact for a
 * quadratic), omega(t_k - T/2) = omega - alpha T, omega_mid = omega, tau as it is. */
void pm3r_servo_ref_core_f32(const pm3r_servo_instance_f32 *s, float q, float qd, float qdd,
                             float tau, pm3r_servo_ref_f32 *ref);
void pm3r_servo_ref_core_q31(const pm3r_servo_instance_q31 *s, int32_t q, int32_t qd, int32_t qdd,
                             pm3r_q_torque tau, pm3r_servo_ref_q31 *ref);

/* One cycle on the count just read. ref is ignored in the hold (and may be NULL there: the
 * hold's command without entering the hold). A following error over following_error_max
 * while following puts the loops into the hold in that same cycle, on the angle just read
 * (out->over 1, out->following_error the error that was over). */
void pm3r_servo_step_f32(pm3r_servo_instance_f32 *s, const pm3r_servo_ref_f32 *ref, int32_t count,
                         pm3r_servo_out_f32 *out);
void pm3r_servo_step_q31(pm3r_servo_instance_q31 *s, const pm3r_servo_ref_q31 *ref, int32_t count,
                         pm3r_servo_out_q31 *out);

#endif
