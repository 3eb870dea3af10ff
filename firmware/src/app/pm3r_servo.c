/* pm3r_servo.c: the servo parameters both variants share (pm3r_servo.h). */
#include "pm3r/pm3r_servo.h"

#include <stddef.h>

#define PI 3.141592653589793

void pm3r_servo_params_default(pm3r_servo_params *p)
{
    if (p == NULL) {
        return;
    }
    p->inertia = 0.0;
    p->lead = 0.0;
    p->stroke_max_abs = 0.0;
    p->period = 100e-6;
    p->encoder_cpr = 1048576u;
    p->kp = 50.0;
    p->fv = 100.0;
    p->fi = 20.0;
    p->torque_peak = 0.0;
    p->friction_coulomb = 0.0;
    p->friction_viscous = 0.0;
    p->friction_omega_s = 1.0;
    p->following_error_max = 1.0;
    p->ff_ramp = 0.01;
}

/* Written so that NaN fails every test. */
int pm3r_servo_params_ok(const pm3r_servo_params *p)
{
    if (p == NULL) {
        return 0;
    }
    return p->inertia > 0.0 && p->inertia <= 1.0 && p->lead > 0.0 && p->lead <= 1.0 &&
           p->stroke_max_abs >= 0.0 && p->stroke_max_abs <= 10.0 && p->period >= 0.999e-5 &&
           p->period <= 1e-2 && p->encoder_cpr >= PM3R_SERVO_CPR_MIN &&
           p->encoder_cpr <= PM3R_SERVO_CPR_MAX && p->fv > 0.0 && p->fv * p->period <= 0.25 &&
           p->kp > 0.0 && p->kp <= PI * p->fv && p->fi >= 0.0 && p->fi <= 0.5 * p->fv &&
           p->torque_peak > 0.0 && p->torque_peak <= 512.0 && p->friction_coulomb >= 0.0 &&
           p->friction_coulomb <= 512.0 && p->friction_viscous >= 0.0 &&
           p->friction_viscous <= 8.0 &&
           ((p->friction_omega_s >= 1e-3 && p->friction_omega_s <= 1e3) ||
            (p->friction_coulomb == 0.0 && p->friction_omega_s == 0.0)) && p->following_error_max > 0.0 &&
           p->following_error_max <= 256.0 && p->ff_ramp >= p->period && p->ff_ramp <= 1.0;
}

const char *pm3r_servo_err_str(int err)
{
    switch (err) {
    case PM3R_SERVO_OK: return "ok";
    case PM3R_SERVO_ERR_ARG: return "a NULL argument";
    case PM3R_SERVO_ERR_PARAM: return "a servo parameter out of its range";
    case PM3R_SERVO_ERR_RANGE: return "a gain or the stroke beyond the fixed-point format";
    default: return "unknown error";
    }
}
