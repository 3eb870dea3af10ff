/* pm3r_drive_loop.c: the closed loop's glue in the drive (pm3r_drive.h, "Closed loop";
 * docs/servo.md): the encoder's counts (and the bounded prediction over a late one), the
 * servo loops' arm, hold and step on the running variant's twin (pm3r_drive_f32.c,
 * pm3r_drive_q31.c), and the torque written to the port. */
#include "pm3r_drive_internal.h"
#include "pm3r_wire.h"

_Static_assert(PM3R_TORQUE_FB == PM3R_WIRE_FB_TAU, "the port's torque unit is the wire's");

/* A count encoder_read gave. The step per cycle for a later prediction: the motion since the
 * last count read over the cycles between (1, or 1 plus the predicted ones), rounded toward
 * zero; 0 for the first. Differences in uint32: counts wrap modulo 2^32. */
static void take_count(pm3r_drive *d, int32_t fresh)
{
    if (d->have_count) {
        const int32_t moved = (int32_t)((uint32_t)fresh - (uint32_t)d->count_read);
        d->count_step = moved / ((int32_t)d->held_run + 1);
    }
    d->count_read = fresh;
    d->count = fresh;
    d->have_count = 1u;
    d->held_run = 0u;
}

/* ENABLED and no new count this cycle: within encoder_hold_cycles in a row the loops run on
 * the count predicted from the last speed (the last count plus one step per cycle since), each
 * such cycle counted; 1 if so, 0 when the bound is spent (the caller faults ENCODER). */
static int hold_count(pm3r_drive *d)
{
    if (d->state != PM3R_DRIVE_ENABLED || !d->have_count || d->held_run >= d->config.encoder_hold_cycles) {
        return 0;
    }
    ++d->held_run;
    if (d->held_run > d->held_longest) {
        d->held_longest = d->held_run;
    }
    pm3r_drive_count(&d->encoder_held);
    d->count = (int32_t)((uint32_t)d->count + (uint32_t)d->count_step);
    return 1;
}

int pm3r_drive_loop_read(pm3r_drive *d)
{
    int32_t fresh = d->count;
    const int rc = d->port.axis.encoder_read(d->port.axis.context, &fresh);
    if (rc == 1) {
        take_count(d, fresh);
        return 1;
    }
    return rc == 0 && hold_count(d) ? 1 : rc;
}

/* Writes one cycle's torque (2^-27 N*m, the wire's and the port's unit: PM3R_TORQUE_FB) and
 * keeps it for the Servo frame's mean. */
static void torque_out(pm3r_drive *d, int32_t tau_wire, uint8_t flags)
{
    d->tau_motor = tau_wire;
    d->tau_sum += tau_wire;
    ++d->tau_cycles;
    d->port.axis.torque_write(d->port.axis.context, tau_wire, flags);
}

/* One step of the loops on the last count: following the core's values at the cycle's
 * mid-point (mid), or holding (mid NULL); the torque written. Returns 1 if the following
 * error went over its maximum (the loops then hold already in this cycle: pm3r_servo_step). */
static int loop_step(pm3r_drive *d, const pm3r_drive_step *mid)
{
    int32_t tau_wire = 0;
    const int over = PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_step, d, mid, &tau_wire);
    const int holding = PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_holding, d);
    torque_out(d, tau_wire, (uint8_t)(PM3R_TORQUE_ACTIVE | (holding ? PM3R_TORQUE_HOLD : 0u)));
    return over;
}

void pm3r_drive_loop_off(pm3r_drive *d)
{
    d->loop_limited = 0u;
    d->tau_ff = 0;
    d->following_error = 0;
    torque_out(d, 0, 0u);
}

/* Once holding, the angle held stays the one of the first fault. */
void pm3r_drive_loop_hold(pm3r_drive *d)
{
    if (!pm3r_drive_closed_loop(d) || !d->have_count) {
        return;
    }
    if (!d->loop_armed) {
        PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_arm, d, d->count);
        d->loop_armed = 1u;
    }
    d->loop_tracking = 0u;
    if (!PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_holding, d)) {
        PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_hold, d);
    }
}

void pm3r_drive_loop_set_ff(pm3r_drive *d)
{
    PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_set_ff, d);
}

void pm3r_drive_loop_step_holding(pm3r_drive *d)
{
    (void)loop_step(d, NULL);
}

int pm3r_drive_loop_follow(pm3r_drive *d, const pm3r_drive_step *mid)
{
    if (!d->loop_armed || !d->loop_tracking) {
        /* The first cycle that follows: from the angle just read, armed bumplessly (its speed
         * estimate and integral seeded from the reference: pm3r_servo_arm). */
        PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_arm, d, d->count);
        d->loop_armed = 1u;
        d->loop_tracking = 1u;
    }
    return loop_step(d, mid);
}
