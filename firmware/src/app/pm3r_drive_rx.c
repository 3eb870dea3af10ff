/* pm3r_drive_rx.c: the drive's frames in (pm3r_drive.h, "Frame checks"): each frame's ID,
 * length and ranges checked before it can touch the state, then the setpoint, wrench,
 * command or parameter request handed on; the Setpoint and SetpointCompact frames made knots;
 * pm3r_drive_poll. Frames are unpacked by the code cantools generates from
 * firmware/protocol/pm3r.dbc (pm3r_can.h); a node's frames use the node-1 functions. */
#include <string.h>

#include "pm3r/pm3r_param.h"
#include "pm3r_can.h"
#include "pm3r_drive_internal.h"
#include "pm3r_plausible.h"
#include "pm3r_wire.h"

static int setpoint_in_range(const struct pm3r_can_setpoint_t *s)
{
    return pm3r_can_setpoint_phi_x_is_in_range(s->phi_x) &&
           pm3r_can_setpoint_phi_y_is_in_range(s->phi_y) &&
           pm3r_can_setpoint_phi_z_is_in_range(s->phi_z) &&
           pm3r_can_setpoint_dphi_x_is_in_range(s->dphi_x) &&
           pm3r_can_setpoint_dphi_y_is_in_range(s->dphi_y) &&
           pm3r_can_setpoint_dphi_z_is_in_range(s->dphi_z) &&
           pm3r_can_setpoint_ddphi_x_is_in_range(s->ddphi_x) &&
           pm3r_can_setpoint_ddphi_y_is_in_range(s->ddphi_y) &&
           pm3r_can_setpoint_ddphi_z_is_in_range(s->ddphi_z) &&
           pm3r_can_setpoint_dddphi_x_is_in_range(s->dddphi_x) &&
           pm3r_can_setpoint_dddphi_y_is_in_range(s->dddphi_y) &&
           pm3r_can_setpoint_dddphi_z_is_in_range(s->dddphi_z);
}

static int within(int32_t raw, int32_t limit)
{
    return raw >= -limit && raw <= limit;
}

/* x / h rounded to nearest (halves away from 0), h > 0. */
static int64_t div_round(int64_t x, int64_t h)
{
    return x >= 0 ? (x + h / 2) / h : -((-x + h / 2) / h);
}

/* The knot a Setpoint frame stands for; returns 1 if every value is in its DBC range. */
static int knot_from_setpoint(pm3r_drive_knot *k, const uint8_t *data)
{
    struct pm3r_can_setpoint_t s;
    (void)pm3r_can_setpoint_unpack(&s, data, PM3R_CAN_SETPOINT_LENGTH);
    k->t_us = s.time_us;
    k->seq = s.seq;
    const int32_t values[4][3] = {{s.phi_x, s.phi_y, s.phi_z},
                                  {s.dphi_x, s.dphi_y, s.dphi_z},
                                  {s.ddphi_x, s.ddphi_y, s.ddphi_z},
                                  {s.dddphi_x, s.dddphi_y, s.dddphi_z}};
    memcpy(k->raw, values, sizeof k->raw);
    return setpoint_in_range(&s);
}

/* The knot a SetpointCompact frame (pm3r.dbc) stands for, in the Setpoint's units; returns 1
 * if every value is in its DBC range. The frame carries the low bits of seq and time_us, phi
 * in 2^-23 rad, dphi in 2^-11 rad/s, ddphi in 2^-7 rad/s^2 and no dddphi:
 *  - seq and time are unwrapped against the newest setpoint of the stream (the time's
 *    difference taken in -2^15..2^15 - 1 us, so a step back or a repeat stays one and is
 *    refused), or for the first of a stream the time nearest the drive's clock, seq high 0;
 *  - phi x 2^8, dphi and ddphi x 2^16 are the Setpoint's raw values exactly, and the ranges
 *    the same (+-0.5 rad, +-10 rad/s, +-200 rad/s^2; x, y and z alike), so the Setpoint's
 *    range checks are SetpointCompact's own;
 *  - dddphi is the difference quotient of ddphi from the newest setpoint: 2^-23 rad/s^2 per us
 *    is 10^6 2^-23 rad/s^3 = 15625 x 2^-17, so raw = round(d_raw 15625 / h_us) (|d_raw| < 2^32:
 *    no overflow), clamped to the machine's limit and Setpoint's range; 0 for the first. */
static int knot_from_compact(const pm3r_drive *d, pm3r_drive_knot *k, const uint8_t *data)
{
    struct pm3r_can_setpoint_compact_t c;
    (void)pm3r_can_setpoint_compact_unpack(&c, data, PM3R_CAN_SETPOINT_COMPACT_LENGTH);
    const int have = d->streaming && d->knot_count > 0u;
    const pm3r_drive_knot *newest = have ? pm3r_drive_knot_newest(d) : NULL;
    const uint32_t ref_us = newest != NULL ? newest->t_us : d->now_us;
    const uint16_t low = (uint16_t)(c.time_us - (uint16_t)ref_us);
    const int32_t dt = low < 32768u ? (int32_t)low : (int32_t)low - 65536;
    k->t_us = (uint32_t)((int64_t)ref_us + dt);
    k->seq = newest != NULL ? (uint16_t)(newest->seq + (uint8_t)(c.seq - (uint8_t)newest->seq)) : c.seq;
    const int32_t phi[3] = {c.phi_x, c.phi_y, c.phi_z};
    const int16_t dphi[3] = {c.dphi_x, c.dphi_y, c.dphi_z};
    const int16_t ddphi[3] = {c.ddphi_x, c.ddphi_y, c.ddphi_z};
    /* 1e4 rad/s^3 in 2^-17: Setpoint's dddphi range. */
    const int32_t jerk_max = d->limit_raw[PM3R_DRIVE_DDDPHI] < 1310720000 ? d->limit_raw[PM3R_DRIVE_DDDPHI]
                                                                         : 1310720000;
    int ok = 1;
    int32_t(*r)[3] = k->raw;
    for (int i = 0; i < 3; ++i) {
        r[PM3R_DRIVE_PHI][i] = phi[i] * (1 << (PM3R_WIRE_FB_PHI - PM3R_WIRE_FB_C_PHI));
        r[PM3R_DRIVE_DPHI][i] = (int32_t)dphi[i] * (1 << (PM3R_WIRE_FB_DPHI - PM3R_WIRE_FB_C_DPHI));
        r[PM3R_DRIVE_DDPHI][i] = (int32_t)ddphi[i] * (1 << (PM3R_WIRE_FB_DDPHI - PM3R_WIRE_FB_C_DDPHI));
        ok = ok && pm3r_can_setpoint_phi_x_is_in_range(r[PM3R_DRIVE_PHI][i]) &&
             pm3r_can_setpoint_dphi_x_is_in_range(r[PM3R_DRIVE_DPHI][i]) &&
             pm3r_can_setpoint_ddphi_x_is_in_range(r[PM3R_DRIVE_DDPHI][i]);
        int64_t j = 0;
        if (newest != NULL && dt > 0) {
            const int64_t step = (int64_t)r[PM3R_DRIVE_DDPHI][i] - newest->raw[PM3R_DRIVE_DDPHI][i];
            j = div_round(step * 15625, dt);
            j = j > jerk_max ? jerk_max : j < -jerk_max ? -jerk_max : j;
        }
        r[PM3R_DRIVE_DDDPHI][i] = (int32_t)j;
    }
    return ok;
}

static void on_setpoint(pm3r_drive *d, const uint8_t *data, int compact)
{
    pm3r_drive_knot k;
    int ok = compact ? knot_from_compact(d, &k, data) : knot_from_setpoint(&k, data);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            ok = ok && within(k.raw[q][i], d->limit_raw[q]);
        }
    }
    if (!ok) {
        pm3r_drive_count(&d->cnt.bad_range);
        return;
    }
    if (d->state != PM3R_DRIVE_ENABLED) {
        pm3r_drive_count(&d->cnt.refused);
        /* Closed-loop lockstep in FAULT: the setpoint's time still advances the hold's cycles,
         * by at most the watchdog time (a bounded run). */
        const int32_t step = pm3r_drive_time_diff(k.t_us, d->now_us);
        if (pm3r_drive_closed_loop(d) && d->config.timing == PM3R_DRIVE_LOCKSTEP &&
            d->state == PM3R_DRIVE_FAULT && d->loop_armed && step > 0 &&
            step <= (int32_t)d->config.watchdog_us) {
            pm3r_drive_lockstep_advance(d, k.t_us, k.seq);
        }
        return;
    }
    if (!d->streaming) {
        /* The first setpoint after ENABLE: the trajectory's clock starts here. */
        d->knot[0] = k;
        d->knot_first = 0u;
        d->knot_count = 1u;
        d->seg_cur = 0u;
        d->seg_valid = 0u;
        d->streaming = 1u;
        /* Real time: the clock starts lead_us short of this setpoint's time, so that it has
         * arrived as far ahead of the clock as the host streams every later one. */
        const uint32_t start = d->config.timing == PM3R_DRIVE_REALTIME ? k.t_us - d->config.lead_us
                                                                       : k.t_us;
        d->now_us = start;
        d->next_cycle_us = start;
        d->next_heartbeat_us = start + d->config.heartbeat_period_us;
    } else {
        const pm3r_drive_knot *newest = pm3r_drive_knot_newest(d);
        const int32_t step = pm3r_drive_time_diff(k.t_us, newest->t_us);
        if (step <= 0 || d->knot_count >= PM3R_DRIVE_KNOTS) {
            pm3r_drive_count(&d->cnt.refused);
            return;
        }
        if (step > (int32_t)d->config.watchdog_us) {
            /* A hole in the stream longer than the watchdog allows. */
            pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, step);
            if (d->config.timing == PM3R_DRIVE_LOCKSTEP) {
                (void)pm3r_drive_send_status(d, k.seq);
            }
            return;
        }
        /* A step no trajectory within the machine's jerk limit can make (pm3r_plausible.h):
         * a value altered on the way, or a stream that jumped. Refused like a value out of
         * range, before it can be used. */
        if (!pm3r_setpoint_plausible(newest, &k, (uint32_t)step, d->limit_raw[PM3R_DRIVE_DDDPHI])) {
            pm3r_drive_count(&d->cnt.bad_range);
            return;
        }
        if (k.seq != (uint16_t)(newest->seq + 1u)) {
            pm3r_drive_count(&d->cnt.seq_gap);
            d->flag_seq_gap = 1u;
        }
        d->knot[(d->knot_first + d->knot_count) % PM3R_DRIVE_KNOTS] = k;
        ++d->knot_count;
    }
    /* Group stop: in lockstep this setpoint's time is the stream's now (silence is judged on
     * it); in real time it lies ahead of the clock, and only a faulted peer counts here. */
    const int lockstep = d->config.timing == PM3R_DRIVE_LOCKSTEP;
    pm3r_peer_setpoint(&d->peers, k.t_us, k.seq);
    const unsigned peer = pm3r_peer_check_stream(&d->peers, k.t_us, lockstep);
    if (peer != 0u) {
        if (lockstep && !pm3r_drive_closed_loop(d)) {
            d->now_us = k.t_us;
        }
        (void)pm3r_drive_peer_fault(d, peer);
        if (lockstep && pm3r_drive_closed_loop(d)) {
            pm3r_drive_lockstep_advance(d, k.t_us, k.seq); /* the hold's cycles up to t; Status, Servo */
        } else if (lockstep) {
            (void)pm3r_drive_send_status(d, k.seq);
        }
        return;
    }
    pm3r_drive_count(&d->cnt.setpoints);
    /* The segments this knot completes, here rather than in the cycle that reaches them. */
    pm3r_drive_segment_ready(d, 0u);
    pm3r_drive_segment_ready(d, 1u);
    if (d->config.timing == PM3R_DRIVE_LOCKSTEP) {
        pm3r_drive_lockstep_advance(d, k.t_us, k.seq);
    }
}

static void on_wrench(pm3r_drive *d, const uint8_t *data)
{
    struct pm3r_can_wrench_t w;
    (void)pm3r_can_wrench_unpack(&w, data, PM3R_CAN_WRENCH_LENGTH);
    const int32_t raw[3][3] = {{w.force_x, w.force_y, w.force_z},
                               {w.point_x, w.point_y, w.point_z},
                               {w.moment_x, w.moment_y, w.moment_z}};
    int ok = pm3r_can_wrench_force_x_is_in_range(w.force_x) &&
             pm3r_can_wrench_force_y_is_in_range(w.force_y) &&
             pm3r_can_wrench_force_z_is_in_range(w.force_z) &&
             pm3r_can_wrench_point_x_is_in_range(w.point_x) &&
             pm3r_can_wrench_point_y_is_in_range(w.point_y) &&
             pm3r_can_wrench_point_z_is_in_range(w.point_z) &&
             pm3r_can_wrench_moment_x_is_in_range(w.moment_x) &&
             pm3r_can_wrench_moment_y_is_in_range(w.moment_y) &&
             pm3r_can_wrench_moment_z_is_in_range(w.moment_z);
    int nonzero = 0;
    for (int r = 0; r < 3; ++r) {
        for (int i = 0; i < 3; ++i) {
            ok = ok && within(raw[r][i], d->wrench_limit_raw[r]);
            nonzero = nonzero || raw[r][i] != 0;
        }
    }
    if (!ok) {
        pm3r_drive_count(&d->cnt.bad_range);
        return;
    }
    /* d->wrench is a union: only the running variant's form is written. */
    PM3R_DRIVE_RUNNING(d, pm3r_drive_wrench_set, d, raw);
    d->wrench_active = (uint8_t)nonzero;
}

static void on_command(pm3r_drive *d, const uint8_t *data)
{
    struct pm3r_can_command_1_t c;
    (void)pm3r_can_command_1_unpack(&c, data, PM3R_CAN_COMMAND_1_LENGTH);
    d->last_command = c.command;
    d->token = c.token;
    if (!pm3r_can_command_1_command_is_in_range(c.command) ||
        !pm3r_can_command_1_output_mode_is_in_range(c.output_mode) ||
        !pm3r_can_command_1_decomp_stream_is_in_range(c.decomp_stream) ||
        !pm3r_can_command_1_profile_is_in_range(c.profile) ||
        !pm3r_can_command_1_ff_torque_is_in_range(c.ff_torque) ||
        !pm3r_can_command_1_ff_friction_is_in_range(c.ff_friction) ||
        !pm3r_can_command_1_watchdog_ms_is_in_range(c.watchdog_ms) ||
        !pm3r_can_command_1_lead_ms_is_in_range(c.lead_ms)) {
        pm3r_drive_count(&d->cnt.bad_range);
        d->last_result = (uint8_t)PM3R_DRIVE_RESULT_INVALID;
    } else {
        d->last_result = (uint8_t)pm3r_drive_answer(d, &c);
    }
    pm3r_drive_send_heartbeat(d);
}

/* Which frame an ID is: its expected length, or 0 for one this node ignores quietly (another
 * node's), or -1 for one not in the DBC. */
typedef enum {
    FRAME_SETPOINT,
    FRAME_SETPOINT_COMPACT,
    FRAME_WRENCH,
    FRAME_COMMAND,
    FRAME_PARAM,
    FRAME_OTHER_NODE,
    FRAME_UNKNOWN
} frame_kind;

static frame_kind classify(const pm3r_drive *d, uint32_t id)
{
    if (id == PM3R_DRIVE_ID_SETPOINT) {
        return FRAME_SETPOINT;
    }
    if (id == PM3R_DRIVE_ID_WRENCH) {
        return FRAME_WRENCH;
    }
    if (id == PM3R_DRIVE_ID_SETPOINT_COMPACT) {
        return FRAME_SETPOINT_COMPACT;
    }
    if (id == PM3R_DRIVE_ID_COMMAND + d->config.node) {
        return FRAME_COMMAND;
    }
    if (id == PM3R_DRIVE_ID_PARAM_REQUEST + d->config.node) {
        return FRAME_PARAM;
    }
    static const uint32_t bases[] = {PM3R_DRIVE_ID_FAULT, PM3R_DRIVE_ID_COMMAND, PM3R_DRIVE_ID_STATUS,
                                     PM3R_DRIVE_ID_DECOMP, PM3R_DRIVE_ID_SERVO,
                                     PM3R_DRIVE_ID_COMPACT, PM3R_DRIVE_ID_HEARTBEAT,
                                     PM3R_DRIVE_ID_PARAM_REPLY, PM3R_DRIVE_ID_PARAM_REQUEST};
    for (size_t b = 0; b < sizeof bases / sizeof bases[0]; ++b) {
        if (id >= bases[b] + PM3R_DRIVE_NODE_MIN && id <= bases[b] + PM3R_DRIVE_NODE_MAX) {
            return FRAME_OTHER_NODE;
        }
    }
    return FRAME_UNKNOWN;
}

void pm3r_drive_handle_frame(pm3r_drive *d, const pm3r_can_frame *f)
{
    if (d == NULL || f == NULL) {
        return;
    }
    if ((f->flags & (PM3R_CAN_FLAG_EXT | PM3R_CAN_FLAG_ERR)) != 0u) {
        pm3r_drive_count(&d->cnt.unknown_id);
        return;
    }
    const frame_kind kind = classify(d, f->id);
    if (kind == FRAME_UNKNOWN) {
        pm3r_drive_count(&d->cnt.unknown_id);
        return;
    }
    if (kind == FRAME_OTHER_NODE) {
        (void)pm3r_drive_peer_fault(d, pm3r_peer_frame(&d->peers, f, d->now_us));
        return;
    }
    const uint8_t expected = kind == FRAME_SETPOINT           ? (uint8_t)PM3R_CAN_SETPOINT_LENGTH
                             : kind == FRAME_SETPOINT_COMPACT ? (uint8_t)PM3R_CAN_SETPOINT_COMPACT_LENGTH
                             : kind == FRAME_WRENCH           ? (uint8_t)PM3R_CAN_WRENCH_LENGTH
                             : kind == FRAME_PARAM            ? (uint8_t)PM3R_CAN_PARAM_REQUEST_1_LENGTH
                                                              : (uint8_t)PM3R_CAN_COMMAND_1_LENGTH;
    if ((f->flags & PM3R_CAN_FLAG_FD) == 0u || (f->flags & PM3R_CAN_FLAG_RTR) != 0u ||
        f->len != expected) {
        pm3r_drive_count(&d->cnt.bad_length);
        return;
    }
    switch (kind) {
    case FRAME_SETPOINT:
        on_setpoint(d, f->data, 0);
        break;
    case FRAME_SETPOINT_COMPACT:
        on_setpoint(d, f->data, 1);
        break;
    case FRAME_WRENCH:
        on_wrench(d, f->data);
        break;
    case FRAME_COMMAND:
        on_command(d, f->data);
        break;
    case FRAME_PARAM:
        pm3r_param_on_request(d, f->data);
        break;
    case FRAME_OTHER_NODE:
    case FRAME_UNKNOWN:
        break;
    }
}

int pm3r_drive_poll(pm3r_drive *d)
{
    if (d == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    int handled = 0;
    for (unsigned n = 0; n < PM3R_DRIVE_POLL_MAX; ++n) {
        pm3r_can_frame f;
        const int rc = d->port.bus.recv(d->port.bus.context, &f);
        if (rc < 0) {
            return rc;
        }
        if (rc == 0) {
            break;
        }
        if (f.len > PM3R_CAN_MAX_LEN) {
            pm3r_drive_count(&d->cnt.bad_length);
        } else {
            pm3r_drive_handle_frame(d, &f);
        }
        ++handled;
    }
    return handled;
}

