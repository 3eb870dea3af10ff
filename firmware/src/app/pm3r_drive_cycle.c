/* pm3r_drive_cycle.c: the drive's control cycle (pm3r_drive.h, "Interpolation", "Time" and
 * "Watchdog"): the point of each cycle from the setpoint stream, the core step on it, the
 * watchdog and underrun, the closed loop's cycle, the lockstep advance and the real-time tick.
 * The variant steps are pm3r_drive_f32.c's and pm3r_drive_q31.c's twins. */
#include "pm3r_drive_internal.h"

/* Real time, streaming, the clock still in the lead before the first setpoint's time (after
 * it, the oldest knot kept is always at or before the clock). */
static int before_stream(const pm3r_drive *d, uint32_t t)
{
    return d->streaming && d->knot_count > 0u && pm3r_drive_time_diff(t, pm3r_drive_knot_at(d, 0u)->t_us) < 0;
}

/* Drops the knots the clock has passed: knot[first] becomes the newest one at or before t. */
static void drop_passed(pm3r_drive *d, uint32_t t)
{
    while (d->knot_count >= 2u && pm3r_drive_time_diff(pm3r_drive_knot_at(d, 1u)->t_us, t) <= 0) {
        d->knot_first = (uint8_t)((d->knot_first + 1u) % PM3R_DRIVE_KNOTS);
        --d->knot_count;
        /* The next pair's slot becomes the current one; the passed one's is free. */
        d->seg_valid = (uint8_t)(d->seg_valid & ~(1u << d->seg_cur));
        d->seg_cur = (uint8_t)(d->seg_cur ^ 1u);
    }
}


void pm3r_drive_segment_ready(pm3r_drive *d, unsigned j)
{
    const unsigned slot = d->seg_cur ^ j;
    if (d->knot_count < j + 2u || ((unsigned)d->seg_valid >> slot & 1u) != 0u) {
        return;
    }
    PM3R_DRIVE_RUNNING(d, pm3r_drive_seg_setup, d, slot, pm3r_drive_knot_at(d, j), pm3r_drive_knot_at(d, j + 1u));
    d->seg_valid = (uint8_t)(d->seg_valid | 1u << slot);
}

/* The point at t of the segment from knot[first] to the next (set up here only if its
 * setpoint's reception did not). */
static void segment_point(pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt)
{
    pm3r_drive_segment_ready(d, 0u);
    PM3R_DRIVE_RUNNING(d, pm3r_drive_seg_eval, d, t, pt);
}

/* Runs the core on one point and, if it accepts, keeps this axis' values and sets the servo
 * output (and *keep, if not NULL: the step's values for the closed loop's servo). Returns the
 * core's status (on a refusal nothing is kept). */
static int core_step(pm3r_drive *d, const pm3r_drive_cycle_point *pt, int full, int timed,
                     pm3r_drive_step *keep)
{
    /* What the running variant's step does not write, zeroed here field by field: a memset of
     * the whole was a hundred instructions a cycle. */
    pm3r_drive_step s;
    s.v.saturated = 0u;
    s.v.decomp_saturated = 0u;
    if (!full) {
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            s.v.tau_cause[c] = 0;
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            s.v.tau_body[b] = 0;
        }
    }
    s.q = s.qd = s.qdd = s.tau = 0.0f;
    s.q_q31 = s.qd_q31 = s.qdd_q31 = s.tau_q31 = 0;
    /* pm3r_drive_init refuses a variant that is not built. */
    const int rc = PM3R_DRIVE_RUNNING(d, pm3r_drive_core_run, d, pt, full, timed ? &d->compute_ns : NULL, &s);
    if (rc != (int)PM3R_OK) {
        return rc;
    }
    d->last = s.v;
    d->servo.active = 1u;
    d->servo.hold = 0u;
    pm3r_drive_servo_write(d);
    if (keep != NULL) {
        *keep = s;
    }
    return (int)PM3R_OK;
}

/* Closed loop: the setpoint at the middle of the cycle starting at t (t_mid = t + T/2), from
 * the segment around it, or past the newest knot (lockstep, or a knot less than T/2 ahead)
 * by that knot's Taylor series over at most T/2; in an underrun, the newest knot itself. */
static void point_mid(pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt)
{
    const uint32_t half = d->config.cycle_period_us / 2u;
    const uint32_t t_mid = t + half;
    if (d->knot_count >= 2u && pm3r_drive_time_diff(pm3r_drive_knot_at(d, 1u)->t_us, t_mid) >= 0) {
        segment_point(d, t_mid, pt);
        return;
    }
    const pm3r_drive_knot *kn = d->knot_count >= 2u ? pm3r_drive_knot_at(d, 1u) : pm3r_drive_knot_at(d, 0u);
    const int32_t ahead = pm3r_drive_time_diff(t_mid, kn->t_us);
    if (ahead >= 0 && ahead <= (int32_t)half) {
        PM3R_DRIVE_RUNNING(d, pm3r_drive_extrapolate, kn, (uint32_t)ahead, pt);
    } else {
        PM3R_DRIVE_RUNNING(d, pm3r_drive_point_at_knot, kn, pt);
    }
}

/* Open loop: the setpoint at t, from the segment around it, or the newest knot itself (at
 * its time, or held in an underrun). */
static void point_at(pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt)
{
    if (d->knot_count >= 2u) {
        segment_point(d, t, pt);
    } else {
        PM3R_DRIVE_RUNNING(d, pm3r_drive_point_at_knot, pm3r_drive_knot_at(d, 0u), pt);
    }
}

/* What stands behind an ENABLED cycle at t (the watchdog and the underrun, for both loops). */
typedef enum {
    STREAM_WAIT,    /* before the first setpoint, or in the lead before its time: the safe output */
    STREAM_FAULTED, /* the watchdog ran out: FAULT raised */
    STREAM_POINT    /* a point to step on (the newest knot held in an underrun, counted) */
} stream_verdict;

static stream_verdict stream_at(pm3r_drive *d, uint32_t t)
{
    if (!d->streaming) {
        /* ENABLED, waiting for the first setpoint: the safe output, under the watchdog. */
        const int32_t waited = pm3r_drive_time_diff(t, d->enabled_at_us);
        if (waited > (int32_t)d->config.watchdog_us) {
            pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, waited);
            return STREAM_FAULTED;
        }
        return STREAM_WAIT;
    }
    if (before_stream(d, t)) {
        return STREAM_WAIT;
    }
    drop_passed(d, t);
    const int32_t behind = pm3r_drive_time_diff(t, pm3r_drive_knot_newest(d)->t_us);
    if (behind > 0) {
        /* Underrun: no setpoint at or after t. Hold the newest one, under the watchdog. */
        pm3r_drive_count(&d->cnt.underrun);
        d->flag_underrun = 1u;
        if (behind > (int32_t)d->config.watchdog_us) {
            pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, behind);
            return STREAM_FAULTED;
        }
    }
    return STREAM_POINT;
}

/* One closed-loop cycle at t: read the encoder, run the loops (following the core at the
 * cycle's mid-point when ENABLED and streaming, else holding, or off in IDLE), write the
 * torque. Returns 1 if a valid core step stands behind the outputs. */
static int closed_step(pm3r_drive *d, uint32_t t, int status)
{
    const int rc = pm3r_drive_loop_read(d);
    if (d->state != PM3R_DRIVE_ENABLED && d->state != PM3R_DRIVE_FAULT) {
        pm3r_drive_servo_write(d);
        pm3r_drive_loop_off(d);
        return 0;
    }
    if (d->state == PM3R_DRIVE_FAULT && d->fault == PM3R_DRIVE_FAULT_POWER_STAGE) {
        /* No power to hold the angle with: the motor off, torque 0. */
        pm3r_drive_loop_off(d);
        return 0;
    }
    if (rc != 1 && d->state == PM3R_DRIVE_ENABLED) {
        pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_ENCODER, 0, rc);
    }
    if (!d->have_count) {
        pm3r_drive_loop_off(d);
        return 0;
    }
    if (d->state == PM3R_DRIVE_FAULT) {
        pm3r_drive_loop_step_holding(d);
        return 0;
    }
    switch (stream_at(d, t)) {
    case STREAM_WAIT:
        pm3r_drive_loop_hold(d);
        pm3r_drive_servo_write(d);
        pm3r_drive_loop_step_holding(d);
        return 0;
    case STREAM_FAULTED:
        pm3r_drive_loop_step_holding(d);
        return 0;
    case STREAM_POINT:
        break;
    }
    pm3r_drive_cycle_point pt;
    point_mid(d, t, &pt);
    pm3r_drive_step mid;
    const int full = status && (d->decomp_stream || d->decomp_once);
    const int crc = core_step(d, &pt, full, status, &mid);
    if (crc != (int)PM3R_OK) {
        pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_CORE, crc, 0);
        pm3r_drive_loop_step_holding(d);
        return 0;
    }
    if (pm3r_drive_loop_follow(d, &mid)) {
        const int64_t e = (int64_t)d->following_error >> 8; /* 2^-28 -> 2^-20 rad */
        pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_FOLLOWING_ERROR, 0,
                               e > INT32_MAX ? INT32_MAX : e < INT32_MIN ? INT32_MIN : (int32_t)e);
        return 0;
    }
    return 1;
}

/* One control step at time t (the cycle grid, or a setpoint's time in lockstep). status: this
 * step's values will be reported (timed, and the full path if a Decomp is wanted). Returns 1 if
 * a valid step stands behind the drive's outputs afterwards. */
static int run_step(pm3r_drive *d, uint32_t t, int status)
{
    d->now_us = t;
    (void)pm3r_drive_power_fault(d);
    if (pm3r_drive_closed_loop(d)) {
        return closed_step(d, t, status);
    }
    if (d->state != PM3R_DRIVE_ENABLED) {
        pm3r_drive_servo_write(d);
        return 0;
    }
    switch (stream_at(d, t)) {
    case STREAM_WAIT:
        pm3r_drive_servo_write(d);
        return 0;
    case STREAM_FAULTED:
        return 0;
    case STREAM_POINT:
        break;
    }
    pm3r_drive_cycle_point pt;
    point_at(d, t, &pt);
    const int full = status && (d->decomp_stream || d->decomp_once);
    const int rc = core_step(d, &pt, full, status, NULL);
    if (rc != (int)PM3R_OK) {
        pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_CORE, rc, 0);
        return 0;
    }
    return 1;
}

/* Closed-loop lockstep: runs the grid cycles up to t (in FAULT too: the hold runs on the
 * plant), the last of them the reported one, and answers with Status and Servo. */
static void lockstep_closed(pm3r_drive *d, uint32_t t, uint16_t seq)
{
    const uint32_t period = d->config.cycle_period_us;
    while (pm3r_drive_time_diff(t, d->next_cycle_us) >= 0) {
        const uint32_t tc = d->next_cycle_us;
        d->next_cycle_us += period;
        (void)run_step(d, tc, pm3r_drive_time_diff(t, d->next_cycle_us) < 0);
    }
    if (pm3r_drive_send_status(d, seq)) {
        pm3r_drive_send_servo(d, seq);
    }
    pm3r_drive_decomp_if_wanted(d, seq);
    pm3r_drive_heartbeat_if_due(d);
}

/* Lockstep, open loop: the cycles due before t, then the step at exactly t. */
void pm3r_drive_lockstep_advance(pm3r_drive *d, uint32_t t, uint16_t seq)
{
    if (pm3r_drive_closed_loop(d)) {
        lockstep_closed(d, t, seq);
        return;
    }
    const uint32_t period = d->config.cycle_period_us;
    while (d->state == PM3R_DRIVE_ENABLED && pm3r_drive_time_diff(t, d->next_cycle_us) > 0) {
        (void)run_step(d, d->next_cycle_us, 0);
        d->next_cycle_us += period;
    }
    if (d->state == PM3R_DRIVE_ENABLED) {
        (void)run_step(d, t, 1);
        if (d->next_cycle_us == t) {
            d->next_cycle_us += period;
        }
    }
    (void)pm3r_drive_send_status(d, seq);
    pm3r_drive_decomp_if_wanted(d, seq);
    pm3r_drive_heartbeat_if_due(d);
}

pm3r_drive_err pm3r_drive_tick(pm3r_drive *d)
{
    if (d == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    if (d->config.timing != PM3R_DRIVE_REALTIME) {
        return PM3R_DRIVE_ERR_STATE;
    }
    const uint32_t t = d->next_cycle_us;
    /* Group stop on the drive clock: heartbeats; statuses up to the newest setpoint at most. */
    d->now_us = t;
    if (!pm3r_drive_peer_fault(d, pm3r_peer_check_clock(&d->peers, t)) && d->state == PM3R_DRIVE_ENABLED &&
        d->streaming) {
        const uint32_t newest = pm3r_drive_knot_newest(d)->t_us;
        (void)pm3r_drive_peer_fault(d, pm3r_peer_check_stream(&d->peers, pm3r_drive_time_diff(t, newest) < 0 ? t : newest, 1));
    }
    /* This cycle reports the newest setpoint at or before t, unless that one was reported. */
    int report = 0;
    uint16_t seq = 0u;
    if (d->state == PM3R_DRIVE_ENABLED && d->streaming) {
        drop_passed(d, t);
        const pm3r_drive_knot *k0 = pm3r_drive_knot_at(d, 0u);
        if (pm3r_drive_time_diff(t, k0->t_us) >= 0 && (!d->reported_any || k0->t_us != d->reported_t_us)) {
            report = 1;
            seq = k0->seq;
            d->reported_any = 1u;
            d->reported_t_us = k0->t_us;
        }
    }
    int reported = 0;
    if (run_step(d, t, report) && report) {
        if (pm3r_drive_send_status(d, seq) && pm3r_drive_closed_loop(d)) {
            pm3r_drive_send_servo(d, seq);
        }
        pm3r_drive_decomp_if_wanted(d, seq);
        reported = 1;
    }
    d->next_cycle_us = t + d->config.cycle_period_us;
    /* A heartbeat that falls due in a cycle that reported waits for the next cycle, so that no
     * cycle packs both frames; one cycle at most (it goes out then, report or not). */
    if (!reported || pm3r_drive_time_diff(t, d->next_heartbeat_us) >= (int32_t)d->config.cycle_period_us) {
        pm3r_drive_heartbeat_if_due(d);
    }
    return PM3R_DRIVE_OK;
}

