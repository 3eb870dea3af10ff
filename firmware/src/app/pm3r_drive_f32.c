/* pm3r_drive_f32.c: the float variant of the drive's steps (pm3r_drive_internal.h's twins;
 * pm3r_drive_q31.c is the fixed-point one, with the same names and shapes): the servo loops,
 * the interpolation, the core step with its servo setpoints, the wrench and the machine's
 * parts. Built unless PM3R_DRIVE_HAVE_F32 is 0 (the q31 images: no float in their cycle). */
#include <math.h>

#include "pm3r_drive_internal.h"
#include "pm3r_wire.h"

#if PM3R_DRIVE_HAVE_F32
void pm3r_drive_loop_arm_f32(pm3r_drive *d, int32_t count)
{
    pm3r_servo_arm_f32(&d->loop.f32, count);
}

int pm3r_drive_loop_holding_f32(const pm3r_drive *d)
{
    return d->loop.f32.hold != 0u;
}

void pm3r_drive_loop_hold_f32(pm3r_drive *d)
{
    pm3r_servo_hold_f32(&d->loop.f32);
}

void pm3r_drive_loop_set_ff_f32(pm3r_drive *d)
{
    pm3r_servo_set_ff_f32(&d->loop.f32, d->ff_torque, d->ff_friction);
}

int pm3r_drive_loop_step_f32(pm3r_drive *d, const pm3r_drive_step *mid, int32_t *tau_wire)
{
    uint8_t sat = 0u;
    pm3r_servo_instance_f32 *l = &d->loop.f32;
    pm3r_servo_ref_f32 ref;
    if (mid != NULL) {
        pm3r_servo_ref_core_f32(l, mid->q, mid->qd, mid->qdd, mid->tau, &ref);
    }
    pm3r_servo_out_f32 out;
    pm3r_servo_step_f32(l, mid != NULL ? &ref : NULL, d->count, &out);
    d->theta_meas = pm3r_wire_from_float(out.theta, PM3R_WIRE_FB_THETA, &sat);
    d->following_error = pm3r_wire_from_float(out.following_error, 28, &sat);
    d->omega_meas = pm3r_wire_from_float(out.omega, PM3R_WIRE_FB_OMEGA, &sat);
    d->tau_ff = pm3r_wire_from_float(out.tau_ff, PM3R_WIRE_FB_TAU, &sat);
    *tau_wire = pm3r_wire_from_float(out.tau, PM3R_WIRE_FB_TAU, &sat);
    d->loop_limited = out.limited;
    return out.over;
}

void pm3r_drive_seg_setup_f32(pm3r_drive *d, unsigned slot, const pm3r_drive_knot *k0,
                              const pm3r_drive_knot *k1)
{
    pm3r_drive_segment_setup_f32(&d->seg[slot].f32, k0, k1);
}

void pm3r_drive_seg_eval_f32(const pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_segment_eval_f32(&d->seg[d->seg_cur].f32, t, &pt->f32);
}

void pm3r_drive_point_at_knot_f32(const pm3r_drive_knot *k, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_point_from_knot_f32(k, &pt->f32);
}

void pm3r_drive_extrapolate_f32(const pm3r_drive_knot *k, uint32_t dt_us, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_knot_extrapolate_f32(k, (float)dt_us * 1e-6f, &pt->f32);
}

/* The core on one point. The fast path's output is read where it lies, not copied into a
 * full one. */
static int core_step(pm3r_drive *d, const pm3r_drive_point *pt, int full, uint32_t *ns,
                     pm3r_drive_step *out)
{
    const unsigned a = d->axis;
    pm3r_setpoint_f32 sp;
    pm3r_drive_point_to_f32(pt, &sp);
    const pm3r_wrench_f32 *ext = d->wrench_active ? &d->wrench.f32 : NULL;
    union {
        pm3r_ff_f32 fast;
        pm3r_ff_full_f32 full;
    } ff;
    const uint32_t t0 = ns != NULL ? pm3r_drive_clock_ns(d) : 0u;
    const pm3r_status rc = full ? pm3r_ff_step_full_f32(&d->core.f32, &sp, ext, &ff.full)
                                : pm3r_ff_step_f32(&d->core.f32, &sp, ext, &ff.fast);
    const uint32_t t1 = ns != NULL ? pm3r_drive_clock_ns(d) : 0u;
    if (rc != PM3R_OK) {
        return (int)rc;
    }
    if (ns != NULL) {
        *ns = t1 - t0;
    }
    const pm3r_kin_f32 *kin = full ? &ff.full.kin : &ff.fast.kin;
    const float *tau = full ? ff.full.tau : ff.fast.tau;
    const float *power = full ? ff.full.power : ff.fast.power;
    pm3r_drive_axis *v = &out->v;
    out->q = kin->q[a];
    out->qd = kin->qd[a];
    out->qdd = kin->qdd[a];
    out->tau = tau[a];
    v->q = pm3r_wire_from_float(kin->q[a], PM3R_WIRE_FB_Q, &v->saturated);
    v->qd = pm3r_wire_from_float(kin->qd[a], PM3R_WIRE_FB_QD, &v->saturated);
    v->qdd = pm3r_wire_from_float(kin->qdd[a], PM3R_WIRE_FB_QDD, &v->saturated);
    v->tau = pm3r_wire_from_float(tau[a], PM3R_WIRE_FB_TAU, &v->saturated);
    v->power = pm3r_wire_from_float(power[a], PM3R_WIRE_FB_POWER, &v->saturated);
    if (full) {
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            v->tau_cause[c] =
                pm3r_wire_from_float(ff.full.tau_cause[c][a], PM3R_WIRE_FB_TAU, &v->decomp_saturated);
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            v->tau_body[b] =
                pm3r_wire_from_float(ff.full.tau_body[b][a], PM3R_WIRE_FB_TAU, &v->decomp_saturated);
        }
    }
    return (int)PM3R_OK;
}
int pm3r_drive_core_run_f32(pm3r_drive *d, const pm3r_drive_cycle_point *pt, int full, uint32_t *ns,
                            pm3r_drive_step *s)
{
    const int rc = core_step(d, &pt->f32, full, ns, s);
    if (rc != (int)PM3R_OK) {
        return rc;
    }
    d->servo.theta = d->rad_per_m * s->q;
    d->servo.omega = d->rad_per_m * s->qd;
    d->servo.tau = d->output_mode == PM3R_DRIVE_MODE_FEEDFORWARD ? s->tau : 0.0f;
    uint8_t sat[3] = {0u, 0u, 0u};
    d->servo.theta_raw = pm3r_wire_from_float(d->servo.theta, PM3R_WIRE_FB_THETA, &sat[0]);
    d->servo.omega_raw = pm3r_wire_from_float(d->servo.omega, PM3R_WIRE_FB_OMEGA, &sat[1]);
    d->servo.tau_raw = pm3r_wire_from_float(d->servo.tau, PM3R_WIRE_FB_TAU, &sat[2]);
    d->servo.saturated = (uint8_t)(sat[0] | sat[1] << 1 | sat[2] << 2);
    return (int)PM3R_OK;
}

void pm3r_drive_wrench_set_f32(pm3r_drive *d, const int32_t raw[3][3])
{
    for (int i = 0; i < 3; ++i) {
        d->wrench.f32.force[i] = pm3r_wire_to_float(raw[0][i], PM3R_WIRE_FB_FORCE);
        d->wrench.f32.point[i] = pm3r_wire_to_float(raw[1][i], PM3R_WIRE_FB_POINT);
        d->wrench.f32.moment[i] = pm3r_wire_to_float(raw[2][i], PM3R_WIRE_FB_MOMENT);
    }
}

int pm3r_drive_parts_make_f32(const pm3r_machine *machine, double lead, const pm3r_servo_params *sp,
                              pm3r_drive_machine_parts *p)
{
    if (sp != NULL && pm3r_servo_init_f32(&p->loop.f32, sp) != PM3R_SERVO_OK) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    pm3r_params_f32 params;
    if (pm3r_machine_to_f32(machine, &params) != PM3R_DRIVE_OK ||
        pm3r_init_f32(&p->core.f32, &params) != PM3R_OK) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    p->rad_per_m = (float)(6.283185307179586 / lead);
    return PM3R_DRIVE_OK;
}
#endif
