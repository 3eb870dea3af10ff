/* pm3r_drive_q31.c: the fixed-point variant of the drive's steps (pm3r_drive_internal.h's
 * twins, the same names and shapes as pm3r_drive_f32.c's) and the q31 drive's servo
 * setpoints in integers (pm3r_drive_q31.h). The control cycle's part is integer only; only
 * pm3r_drive_rad_per_m_q31 and pm3r_drive_parts_make_q31, at init, use double. */
#include "pm3r_drive_q31.h"

#include <math.h>

#include "pm3r_drive_internal.h"
#include "pm3r_wire.h"

#if PM3R_DRIVE_HAVE_Q31
int pm3r_drive_rad_per_m_q31(double lead, int32_t *rad_per_m_q, uint8_t *fb)
{
    const double r = 6.283185307179586 / lead;
    if (!(r > 0.0) || !(r < 1073741824.0)) {
        return -1;
    }
    /* r = m 2^e, m in [0.5, 1): r 2^(30 - e) in [2^29, 2^30); fb = 30 - e lies in 0..61 for
     * r in [2^-31, 2^30), and a smaller r is no lead screw. */
    int e = 0;
    (void)frexp(r, &e);
    const int f = 30 - e;
    if (f < 0 || f > 61) {
        return -1;
    }
    const double y = nearbyint(ldexp(r, f));
    *rad_per_m_q = y >= 1073741824.0 ? (int32_t)1073741823 : (int32_t)y;
    *fb = (uint8_t)f;
    return 0;
}

/* round(x 2^-sh), ties up, for 0 <= sh <= 62, saturated to int32 with bit set in *sat. */
static int32_t narrow(int64_t x, int sh, uint8_t bit, uint8_t *sat)
{
    int64_t v = x;
    if (sh > 0) {
        v = (x >> sh) + ((x >> (sh - 1)) & 1);
    } else if (sh < 0) {
        const int64_t lim = INT64_MAX >> -sh;
        v = x > lim ? INT64_MAX : x < -lim ? INT64_MIN : x * (INT64_C(1) << -sh);
    }
    if (v > INT32_MAX) {
        *sat |= bit;
        return INT32_MAX;
    }
    if (v < INT32_MIN) {
        *sat |= bit;
        return INT32_MIN;
    }
    return (int32_t)v;
}

void pm3r_drive_servo_from_q31(int32_t rad_per_m_q, uint8_t fb, pm3r_q_len q, pm3r_q_vel qd,
                               pm3r_q_torque tau, int with_tau, pm3r_servo_cmd *cmd)
{
    uint8_t sat = 0u;
    /* q 2^-28 m times rad_per_m_q 2^-fb rad/m, in 2^-20 rad: |product| < 2^62. */
    cmd->theta_raw = narrow((int64_t)q * rad_per_m_q, PM3R_QF_LEN + (int)fb - PM3R_WIRE_FB_THETA, 1u, &sat);
    /* qd 2^-25 m/s, in 2^-17 rad/s. */
    cmd->omega_raw = narrow((int64_t)qd * rad_per_m_q, PM3R_QF_VEL + (int)fb - PM3R_WIRE_FB_OMEGA, 2u, &sat);
    uint8_t tau_sat = 0u;
    cmd->tau_raw = with_tau ? pm3r_wire_from_q(tau, PM3R_QF_TORQUE, PM3R_WIRE_FB_TAU, &tau_sat) : 0;
    sat |= tau_sat != 0u ? 4u : 0u;
    cmd->saturated = sat;
}

void pm3r_drive_loop_arm_q31(pm3r_drive *d, int32_t count)
{
    pm3r_servo_arm_q31(&d->loop.q31, count);
}

int pm3r_drive_loop_holding_q31(const pm3r_drive *d)
{
    return d->loop.q31.hold != 0u;
}

void pm3r_drive_loop_hold_q31(pm3r_drive *d)
{
    pm3r_servo_hold_q31(&d->loop.q31);
}

void pm3r_drive_loop_set_ff_q31(pm3r_drive *d)
{
    pm3r_servo_set_ff_q31(&d->loop.q31, d->ff_torque, d->ff_friction);
}

/* Integer from the core's Q formats to the torque written; the Servo frame's fields are
 * narrowed from the servo's Q formats (pm3r_servo.h) to the frame's. */
int pm3r_drive_loop_step_q31(pm3r_drive *d, const pm3r_drive_step *mid, int32_t *tau_wire)
{
    uint8_t sat = 0u;
    pm3r_servo_instance_q31 *l = &d->loop.q31;
    pm3r_servo_ref_q31 ref;
    if (mid != NULL) {
        pm3r_servo_ref_core_q31(l, mid->q_q31, mid->qd_q31, mid->qdd_q31, mid->tau_q31, &ref);
    }
    pm3r_servo_out_q31 out;
    pm3r_servo_step_q31(l, mid != NULL ? &ref : NULL, d->count, &out);
    d->theta_meas = pm3r_wire_to_q(out.theta, PM3R_SQF_ANGLE, PM3R_WIRE_FB_THETA);
    d->following_error = pm3r_wire_from_q(out.following_error, PM3R_SQF_ANGLE, 28, &sat);
    d->omega_meas = pm3r_wire_to_q(out.omega, PM3R_SQF_SPEED, PM3R_WIRE_FB_OMEGA);
    d->tau_ff = pm3r_wire_from_q(out.tau_ff, PM3R_SQF_TORQUE, PM3R_WIRE_FB_TAU, &sat);
    *tau_wire = pm3r_wire_from_q(out.tau, PM3R_SQF_TORQUE, PM3R_WIRE_FB_TAU, &sat);
    d->loop_limited = out.limited;
    return out.over;
}

void pm3r_drive_seg_setup_q31(pm3r_drive *d, unsigned slot, const pm3r_drive_knot *k0,
                              const pm3r_drive_knot *k1)
{
    pm3r_drive_segment_setup_q31(&d->seg[slot].q31, k0, k1);
}

void pm3r_drive_seg_eval_q31(const pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_segment_eval_q31(&d->seg[d->seg_cur].q31, t, &pt->q31);
}

void pm3r_drive_point_at_knot_q31(const pm3r_drive_knot *k, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_knot_to_q31(k, &pt->q31);
}

/* In integers (pm3r_drive_knot_extrapolate_q31). */
void pm3r_drive_extrapolate_q31(const pm3r_drive_knot *k, uint32_t dt_us, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_knot_extrapolate_q31(k, dt_us, &pt->q31);
}

/* The core on the setpoint already in its formats. */
static int core_step(pm3r_drive *d, const pm3r_setpoint_q31 *sp, int full, uint32_t *ns,
                     pm3r_drive_step *out)
{
    const unsigned a = d->axis;
    const pm3r_wrench_q31 *ext = d->wrench_active ? &d->wrench.q31 : NULL;
    union {
        pm3r_ff_q31 fast;
        pm3r_ff_full_q31 full;
    } ff;
    const uint32_t t0 = ns != NULL ? pm3r_drive_clock_ns(d) : 0u;
    const pm3r_status rc = full ? pm3r_ff_step_full_q31(&d->core.q31, sp, ext, &ff.full)
                                : pm3r_ff_step_q31(&d->core.q31, sp, ext, &ff.fast);
    const uint32_t t1 = ns != NULL ? pm3r_drive_clock_ns(d) : 0u;
    if (rc != PM3R_OK) {
        return (int)rc;
    }
    if (ns != NULL) {
        *ns = t1 - t0;
    }
    const pm3r_kin_q31 *kin = full ? &ff.full.kin : &ff.fast.kin;
    const int32_t *tau = full ? ff.full.tau : ff.fast.tau;
    const int32_t *power = full ? ff.full.power : ff.fast.power;
    pm3r_drive_axis *v = &out->v;
    out->q_q31 = kin->q[a];
    out->qd_q31 = kin->qd[a];
    out->qdd_q31 = kin->qdd[a];
    out->tau_q31 = tau[a];
    v->q = pm3r_wire_from_q(kin->q[a], PM3R_QF_LEN, PM3R_WIRE_FB_Q, &v->saturated);
    v->qd = pm3r_wire_from_q(kin->qd[a], PM3R_QF_VEL, PM3R_WIRE_FB_QD, &v->saturated);
    v->qdd = pm3r_wire_from_q(kin->qdd[a], PM3R_QF_ACC, PM3R_WIRE_FB_QDD, &v->saturated);
    v->tau = pm3r_wire_from_q(tau[a], PM3R_QF_TORQUE, PM3R_WIRE_FB_TAU, &v->saturated);
    v->power = pm3r_wire_from_q(power[a], PM3R_QF_POWER, PM3R_WIRE_FB_POWER, &v->saturated);
    if (full) {
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            v->tau_cause[c] = pm3r_wire_from_q(ff.full.tau_cause[c][a], PM3R_QF_TORQUE,
                                               PM3R_WIRE_FB_TAU, &v->decomp_saturated);
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            v->tau_body[b] = pm3r_wire_from_q(ff.full.tau_body[b][a], PM3R_QF_TORQUE,
                                              PM3R_WIRE_FB_TAU, &v->decomp_saturated);
        }
    }
    return (int)PM3R_OK;
}
int pm3r_drive_core_run_q31(pm3r_drive *d, const pm3r_drive_cycle_point *pt, int full, uint32_t *ns,
                            pm3r_drive_step *s)
{
    const int rc = core_step(d, &pt->q31, full, ns, s);
    if (rc != (int)PM3R_OK) {
        return rc;
    }
    pm3r_drive_servo_from_q31(d->rad_per_m_q, d->rad_per_m_fb, s->q_q31, s->qd_q31, s->tau_q31,
                              d->output_mode == PM3R_DRIVE_MODE_FEEDFORWARD, &d->servo);
    return (int)PM3R_OK;
}

void pm3r_drive_wrench_set_q31(pm3r_drive *d, const int32_t raw[3][3])
{
    for (int i = 0; i < 3; ++i) {
        d->wrench.q31.force[i] = pm3r_wire_to_q(raw[0][i], PM3R_WIRE_FB_FORCE, PM3R_QF_FORCE);
        d->wrench.q31.point[i] = pm3r_wire_to_q(raw[1][i], PM3R_WIRE_FB_POINT, PM3R_QF_LEN);
        d->wrench.q31.moment[i] = pm3r_wire_to_q(raw[2][i], PM3R_WIRE_FB_MOMENT, PM3R_QF_MOMENT);
    }
}

int pm3r_drive_parts_make_q31(const pm3r_machine *machine, double lead, const pm3r_servo_params *sp,
                              pm3r_drive_machine_parts *p)
{
    if (sp != NULL && pm3r_servo_init_q31(&p->loop.q31, sp) != PM3R_SERVO_OK) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    pm3r_params_q31 params;
    if (pm3r_machine_to_q31(machine, &params) != PM3R_DRIVE_OK ||
        pm3r_init_q31(&p->core.q31, &params) != PM3R_OK ||
        pm3r_drive_rad_per_m_q31(lead, &p->rad_per_m_q, &p->rad_per_m_fb) != 0) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    return PM3R_DRIVE_OK;
}
#endif
