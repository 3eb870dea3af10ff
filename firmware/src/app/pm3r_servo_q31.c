/* pm3r_servo_q31.c: the fixed-point servo loops (pm3r_servo.h, which lists the Q formats).
 * The step uses integers only: products in int64, every narrowing to int32 saturated, shifts
 * rounded to nearest (ties up). Only init converts the double parameters. */
#include "pm3r/pm3r_servo.h"

#include <math.h>
#include <stddef.h>

#define TWO_PI 6.283185307179586

/* tanh(i / 16), i = 0..128, in Q1.30 (rounded to nearest). */
static const int32_t kTanh[129] = {0, 67021619, 133523019, 199000008, 262979411, 325032097, 384783327, 441919982, 496194519, 547425766, 595496917, 640351229, 681985995, 720445410, 755812887, 788203292, 817755498, 844625518, 868980407, 890993016, 910837623, 928686409, 944706725, 959059047, 971895537, 983359117, 993582944, 1002690226, 1010794288, 1017998824, 1024398298, 1030078428, 1035116732, 1039583108, 1043540415, 1047045057, 1050147544, 1052893030, 1055321814, 1057469822, 1059369036, 1061047900, 1062531689, 1063842843, 1065001270, 1066024621, 1066928539, 1067726879, 1068431906, 1069054476, 1069604193, 1070089550, 1070518060, 1070896360, 1071230320, 1071525125, 1071785356, 1072015063, 1072217818, 1072396782, 1072554741, 1072694159, 1072817210, 1072925813, 1073021665, 1073106261, 1073180922, 1073246815, 1073304968, 1073356291, 1073401585, 1073441558, 1073476836, 1073507970, 1073535446, 1073559694, 1073581093, 1073599978, 1073616644, 1073631353, 1073644333, 1073655788, 1073665897, 1073674818, 1073682692, 1073689640, 1073695771, 1073701183, 1073705958, 1073710172, 1073713891, 1073717174, 1073720070, 1073722626, 1073724882, 1073726873, 1073728629, 1073730180, 1073731548, 1073732756, 1073733821, 1073734761, 1073735591, 1073736324, 1073736970, 1073737540, 1073738044, 1073738488, 1073738880, 1073739226, 1073739531, 1073739801, 1073740038, 1073740248, 1073740433, 1073740597, 1073740741, 1073740868, 1073740980, 1073741080, 1073741167, 1073741244, 1073741312, 1073741373, 1073741426, 1073741472, 1073741514, 1073741550, 1073741582};

static int32_t sat32(int64_t x)
{
    return x > INT32_MAX ? INT32_MAX : x < INT32_MIN ? INT32_MIN : (int32_t)x;
}

/* (a b) >> shift, rounded, in int64 (shift >= 1). */
static int64_t mul_shift(int32_t a, int32_t b, unsigned shift)
{
    return ((int64_t)a * (int64_t)b + (INT64_C(1) << (shift - 1u))) >> shift;
}

/* x s 2^-32, rounded, for a Q31.32 multiplier s whose integer part is within int32: the
 * product split as x hi + (x lo) 2^-32, each within int64. */
static int64_t mul_scale(int32_t x, pm3r_q_sscale s)
{
    const int64_t hi = s >> 32;
    const int64_t lo = (int64_t)(s & INT64_C(0xFFFFFFFF));
    return (int64_t)x * hi + (((int64_t)x * lo + (INT64_C(1) << 31)) >> 32);
}

/* tanh of x in Q4.27 as Q1.30: the table, interpolated linearly; |x| >= 8 gives tanh(8). */
static pm3r_q_unit tanh_q(int32_t x)
{
    const int neg = x < 0;
    int64_t ax = neg ? -(int64_t)x : (int64_t)x;
    if (ax >= (INT64_C(8) << 27)) {
        return neg ? -kTanh[128] : kTanh[128];
    }
    const int32_t idx = (int32_t)(ax >> 23);
    const int64_t frac = ax & ((INT64_C(1) << 23) - 1);
    const int64_t y = kTanh[idx] + ((((int64_t)kTanh[idx + 1] - kTanh[idx]) * frac) >> 23);
    return (pm3r_q_unit)(neg ? -y : y);
}

/* Round to nearest of x 2^fb, or 0 with *ok cleared when beyond int32 (init only). */
static int32_t to_q(double x, int fb, int *ok)
{
    const double y = nearbyint(ldexp(x, fb));
    if (!(y >= -2147483647.0 && y <= 2147483647.0)) {
        *ok = 0;
        return 0;
    }
    return (int32_t)y;
}

/* A Q31.32 multiplier; its integer part must fit int32 (mul_scale). */
static pm3r_q_sscale to_scale(double x, int *ok)
{
    const double y = nearbyint(ldexp(x, 32));
    if (!(y > -9.2e18 && y < 9.2e18) || !(fabs(x) < 2147483647.0)) {
        *ok = 0;
        return 0;
    }
    return (pm3r_q_sscale)y;
}

pm3r_servo_err pm3r_servo_init_q31(pm3r_servo_instance_q31 *s, const pm3r_servo_params *p)
{
    if (s == NULL || p == NULL) {
        return PM3R_SERVO_ERR_ARG;
    }
    if (!pm3r_servo_params_ok(p)) {
        return PM3R_SERVO_ERR_PARAM;
    }
    const double kv = p->inertia * TWO_PI * p->fv;
    const double rad_per_m = TWO_PI / p->lead;
    int ok = rad_per_m * p->stroke_max_abs <= 256.0;
    pm3r_servo_instance_q31 t;
    t.kp = to_q(p->kp, PM3R_SQF_GAIN_P, &ok);
    t.kv = to_q(kv, PM3R_SQF_GAIN_V, &ok);
    t.ki_t = to_q(kv * TWO_PI * p->fi * p->period, PM3R_SQF_GAIN_I, &ok);
    t.angle_per_count = to_scale(ldexp(TWO_PI / (double)p->encoder_cpr, PM3R_SQF_ANGLE), &ok);
    t.speed_per_count =
        to_scale(ldexp(TWO_PI / ((double)p->encoder_cpr * p->period), PM3R_SQF_SPEED), &ok);
    /* Q3.28 m -> Q9.22 rad and Q6.25 m/s -> Q12.19 rad/s: both 2 pi / lead 2^-6. */
    t.rad_per_m = to_scale(ldexp(rad_per_m, -6), &ok);
    /* Q9.22 m/s^2 -> Q12.19 rad/s: 2 pi T / lead 2^-3. */
    t.alpha_t = to_scale(ldexp(rad_per_m * p->period, -3), &ok);
    /* Q12.19 rad/s -> Q9.22 rad: T / 2 2^3. */
    t.half_period = to_scale(ldexp(0.5 * p->period, 3), &ok);
    t.torque_peak = to_q(p->torque_peak, PM3R_SQF_TORQUE, &ok);
    t.coulomb = to_q(p->friction_coulomb, PM3R_SQF_TORQUE, &ok);
    t.viscous = to_q(p->friction_viscous, PM3R_SQF_GAIN_V, &ok);
    t.inv_omega_s = p->friction_omega_s > 0.0
                        ? to_q(1.0 / p->friction_omega_s, PM3R_SQF_INVSPEED, &ok)
                        : 0;
    t.following_error_max = to_q(p->following_error_max, PM3R_SQF_ANGLE, &ok);
    t.ff_step = to_q(p->period / p->ff_ramp, PM3R_SQF_UNIT, &ok);
    if (!ok) {
        return PM3R_SERVO_ERR_RANGE;
    }
    t.ff_torque = 1u;
    t.ff_friction = 1u;
    pm3r_servo_reset_q31(&t, 0);
    *s = t;
    return PM3R_SERVO_OK;
}

void pm3r_servo_reset_q31(pm3r_servo_instance_q31 *s, int32_t count)
{
    s->count_prev = count;
    s->integral = 0;
    s->s_torque = s->ff_torque ? (INT32_C(1) << PM3R_SQF_UNIT) : 0;
    s->s_friction = s->ff_friction ? (INT32_C(1) << PM3R_SQF_UNIT) : 0;
    s->hold = 0u;
    s->seed = 0u;
    s->theta_hold = 0;
}

void pm3r_servo_arm_q31(pm3r_servo_instance_q31 *s, int32_t count)
{
    pm3r_servo_reset_q31(s, count);
    s->seed = 1u;
}

void pm3r_servo_hold_q31(pm3r_servo_instance_q31 *s)
{
    s->hold = 1u;
    s->theta_hold = sat32(mul_scale(s->count_prev, s->angle_per_count));
    s->s_torque = 0;
    s->s_friction = 0;
}

void pm3r_servo_set_ff_q31(pm3r_servo_instance_q31 *s, uint8_t torque, uint8_t friction)
{
    s->ff_torque = torque ? 1u : 0u;
    s->ff_friction = friction ? 1u : 0u;
}

void pm3r_servo_ref_core_q31(const pm3r_servo_instance_q31 *s, int32_t q, int32_t qd, int32_t qdd,
                             pm3r_q_torque tau, pm3r_servo_ref_q31 *ref)
{
    const int64_t theta = mul_scale(q, s->rad_per_m);
    const int64_t omega = mul_scale(qd, s->rad_per_m);
    const int64_t alpha_t = mul_scale(qdd, s->alpha_t);
    const int32_t lead_speed = sat32(omega - ((alpha_t + 2) >> 2));
    ref->theta = sat32(theta - mul_scale(lead_speed, s->half_period));
    ref->omega = sat32(omega - alpha_t);
    ref->omega_mid = sat32(omega);
    ref->tau = tau;
}

static pm3r_q_unit ramp(pm3r_q_unit pos, uint8_t target, pm3r_q_unit step)
{
    const int32_t one = INT32_C(1) << PM3R_SQF_UNIT;
    if (target) {
        return pos >= one - step ? one : pos + step;
    }
    return pos <= step ? 0 : pos - step;
}

void pm3r_servo_step_q31(pm3r_servo_instance_q31 *s, const pm3r_servo_ref_q31 *ref, int32_t count,
                         pm3r_servo_out_q31 *out)
{
    const int32_t dcount = (int32_t)((uint32_t)count - (uint32_t)s->count_prev);
    s->count_prev = count;
    const int32_t theta = sat32(mul_scale(count, s->angle_per_count));
    int32_t omega = sat32(mul_scale(dcount, s->speed_per_count));
    const uint8_t seed = s->seed;
    s->seed = 0u;

    int32_t theta_cmd, omega_cmd;
    int64_t tau_ff = 0;
    if (s->hold || ref == NULL) {
        theta_cmd = s->theta_hold;
        omega_cmd = 0;
    } else {
        theta_cmd = ref->theta;
        omega_cmd = ref->omega;
        s->s_torque = ramp(s->s_torque, s->ff_torque, s->ff_step);
        s->s_friction = ramp(s->s_friction, s->ff_friction, s->ff_step);
        /* w / omega_s: Q12.19 x Q11.20 = 2^-39, to Q4.27. */
        const int32_t x = sat32(mul_shift(ref->omega_mid, s->inv_omega_s, 12));
        /* C tanh: Q10.21 x Q1.30 >> 30; B w: Q4.27 x Q12.19 >> 25; both Q10.21. */
        const int64_t friction = mul_shift(s->coulomb, tanh_q(x), 30) +
                                 mul_shift(s->viscous, ref->omega_mid, 25);
        tau_ff = mul_shift(s->s_torque, ref->tau, 30) +
                 mul_shift(s->s_friction, sat32(friction), 30);
        if (seed) {
            /* The model torque the switches leave out, Q10.21, into the integral's 2^-45. */
            const int64_t rest = (int64_t)ref->tau + sat32(friction) - tau_ff;
            const int64_t peak = s->torque_peak;
            omega = ref->omega;
            s->integral = (rest > peak ? peak : rest < -peak ? -peak : rest) * (INT64_C(1) << 24);
        }
    }
    const int32_t e_cmd = sat32((int64_t)theta_cmd - (int64_t)theta);
    const uint8_t over = (uint8_t)(!s->hold && ref != NULL &&
                                   (e_cmd > s->following_error_max || e_cmd < -s->following_error_max));
    if (over) {
        s->hold = 1u;
        s->theta_hold = theta;
        s->s_torque = 0;
        s->s_friction = 0;
        theta_cmd = theta;
        omega_cmd = 0;
        tau_ff = 0;
    }
    const int32_t e = sat32((int64_t)theta_cmd - (int64_t)theta);
    /* Kp e: Q11.20 x Q9.22 = 2^-42, to Q12.19. */
    const int32_t e_v = sat32((int64_t)omega_cmd + mul_shift(s->kp, e, 23) - (int64_t)omega);
    /* Kv e_v: Q4.27 x Q12.19 = 2^-46, to Q10.21. Ki T e_v into the integral's 2^-45, whose
     * 24 bits below the torque's LSB keep the small increments of a small error (a dead band
     * of the integral otherwise). */
    const int64_t i_new = s->integral + mul_shift(s->ki_t, e_v, 1);
    const int64_t u = tau_ff + mul_shift(s->kv, e_v, 25) + ((i_new + (INT64_C(1) << 23)) >> 24);
    const int64_t peak = s->torque_peak;
    int64_t tau = u;
    int64_t i_next = i_new;
    uint8_t limited = 0u;
    if (u > peak || u < -peak) {
        limited = 1u;
        tau = u > peak ? peak : -peak;
        if ((u > 0) == (e_v > 0)) {
            i_next = s->integral;
        }
    }
    const int64_t i_lim = peak * (INT64_C(1) << 24);
    s->integral = i_next > i_lim ? i_lim : i_next < -i_lim ? -i_lim : i_next;
    out->theta = theta;
    out->omega = omega;
    out->following_error = e_cmd;
    out->tau = (pm3r_q_torque)tau;
    out->tau_ff = sat32(tau_ff);
    out->limited = limited;
    out->over = over;
}
