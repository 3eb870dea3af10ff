/* pm3r_servo_f32.c: the float servo loops (pm3r_servo.h). */
#include "pm3r/pm3r_servo.h"

#include <math.h>
#include <stddef.h>

#define TWO_PI 6.283185307179586

static float clampf(float x, float lim)
{
    return x > lim ? lim : x < -lim ? -lim : x;
}

pm3r_servo_err pm3r_servo_init_f32(pm3r_servo_instance_f32 *s, const pm3r_servo_params *p)
{
    if (s == NULL || p == NULL) {
        return PM3R_SERVO_ERR_ARG;
    }
    if (!pm3r_servo_params_ok(p)) {
        return PM3R_SERVO_ERR_PARAM;
    }
    const double kv = p->inertia * TWO_PI * p->fv;
    s->kp = (float)p->kp;
    s->kv = (float)kv;
    s->ki_t = (float)(kv * TWO_PI * p->fi * p->period);
    s->rad_per_count = (float)(TWO_PI / (double)p->encoder_cpr);
    s->speed_per_count = (float)(TWO_PI / ((double)p->encoder_cpr * p->period));
    s->rad_per_m = (float)(TWO_PI / p->lead);
    s->half_period = (float)(0.5 * p->period);
    s->torque_peak = (float)p->torque_peak;
    s->coulomb = (float)p->friction_coulomb;
    s->viscous = (float)p->friction_viscous;
    s->inv_omega_s = p->friction_omega_s > 0.0 ? (float)(1.0 / p->friction_omega_s) : 0.0f;
    s->following_error_max = (float)p->following_error_max;
    s->ff_step = (float)(p->period / p->ff_ramp);
    s->ff_torque = 1u;
    s->ff_friction = 1u;
    pm3r_servo_reset_f32(s, 0);
    return PM3R_SERVO_OK;
}

void pm3r_servo_reset_f32(pm3r_servo_instance_f32 *s, int32_t count)
{
    s->count_prev = count;
    s->integral = 0.0f;
    s->s_torque = s->ff_torque ? 1.0f : 0.0f;
    s->s_friction = s->ff_friction ? 1.0f : 0.0f;
    s->hold = 0u;
    s->seed = 0u;
    s->theta_hold = 0.0f;
}

void pm3r_servo_arm_f32(pm3r_servo_instance_f32 *s, int32_t count)
{
    pm3r_servo_reset_f32(s, count);
    s->seed = 1u;
}

void pm3r_servo_hold_f32(pm3r_servo_instance_f32 *s)
{
    s->hold = 1u;
    s->theta_hold = (float)s->count_prev * s->rad_per_count;
    s->s_torque = 0.0f;
    s->s_friction = 0.0f;
}

void pm3r_servo_set_ff_f32(pm3r_servo_instance_f32 *s, uint8_t torque, uint8_t friction)
{
    s->ff_torque = torque ? 1u : 0u;
    s->ff_friction = friction ? 1u : 0u;
}

void pm3r_servo_ref_core_f32(const pm3r_servo_instance_f32 *s, float q, float qd, float qdd,
                             float tau, pm3r_servo_ref_f32 *ref)
{
    const float theta = s->rad_per_m * q;
    const float omega = s->rad_per_m * qd;
    const float alpha_t = s->rad_per_m * qdd * (2.0f * s->half_period); /* rad/s */
    ref->theta = theta - (omega - 0.25f * alpha_t) * s->half_period;
    ref->omega = omega - alpha_t;
    ref->omega_mid = omega;
    ref->tau = tau;
}

/* A switch's position one cycle nearer its target. */
static float ramp(float pos, uint8_t target, float step)
{
    if (target) {
        return pos + step >= 1.0f ? 1.0f : pos + step;
    }
    return pos - step <= 0.0f ? 0.0f : pos - step;
}

void pm3r_servo_step_f32(pm3r_servo_instance_f32 *s, const pm3r_servo_ref_f32 *ref, int32_t count,
                         pm3r_servo_out_f32 *out)
{
    /* The difference in uint32, so that a count wrapping past INT32_MAX stays one step. */
    const int32_t dcount = (int32_t)((uint32_t)count - (uint32_t)s->count_prev);
    s->count_prev = count;
    const float theta = (float)count * s->rad_per_count;
    float omega = (float)dcount * s->speed_per_count;
    const uint8_t seed = s->seed;
    s->seed = 0u;

    float theta_cmd, omega_cmd, tau_ff = 0.0f;
    if (s->hold || ref == NULL) {
        theta_cmd = s->theta_hold;
        omega_cmd = 0.0f;
    } else {
        theta_cmd = ref->theta;
        omega_cmd = ref->omega;
        s->s_torque = ramp(s->s_torque, s->ff_torque, s->ff_step);
        s->s_friction = ramp(s->s_friction, s->ff_friction, s->ff_step);
        const float w = ref->omega_mid;
        const float friction = s->coulomb * tanhf(w * s->inv_omega_s) + s->viscous * w;
        tau_ff = s->s_torque * ref->tau + s->s_friction * friction;
        if (seed) {
            omega = ref->omega;
            s->integral = clampf(ref->tau + friction - tau_ff, s->torque_peak);
        }
    }
    const float e_cmd = theta_cmd - theta;
    const uint8_t over = (uint8_t)(!s->hold && ref != NULL && fabsf(e_cmd) > s->following_error_max);
    if (over) {
        /* The hold at once, from this cycle's torque on, on the angle just read. */
        s->hold = 1u;
        s->theta_hold = theta;
        s->s_torque = 0.0f;
        s->s_friction = 0.0f;
        theta_cmd = theta;
        omega_cmd = 0.0f;
        tau_ff = 0.0f;
    }
    const float e = theta_cmd - theta;
    const float e_v = omega_cmd + s->kp * e - omega;
    const float i_new = s->integral + s->ki_t * e_v;
    const float u = tau_ff + s->kv * e_v + i_new;
    float tau = u;
    uint8_t limited = 0u;
    float i_next = i_new;
    if (u > s->torque_peak || u < -s->torque_peak) {
        limited = 1u;
        tau = clampf(u, s->torque_peak);
        /* Conditional integration: no integration that pushes further into the clamp. */
        if ((u > 0.0f) == (e_v > 0.0f)) {
            i_next = s->integral;
        }
    }
    s->integral = clampf(i_next, s->torque_peak);
    out->theta = theta;
    out->omega = omega;
    out->following_error = e_cmd;
    out->tau = tau;
    out->tau_ff = tau_ff;
    out->limited = limited;
    out->over = over;
}
