/* pm3r_drive.c: the drive application (pm3r_drive.h): frame checks, the state machine, the
 * control cycle, the watchdog and the frames it answers with. Frames are packed and unpacked
 * by the code cantools generates from firmware/protocol/pm3r.dbc (pm3r_can.h); a node's frames
 * use the node-1 functions at ID base + node (the generator checks that the layouts match). */
#include "pm3r/pm3r_drive.h"

#include <math.h>
#include <string.h>

#include "pm3r_can.h"
#include "pm3r_drive_q31.h"
#include "pm3r_plausible.h"
#include "pm3r_wire.h"

#define TWO_PI 6.283185307179586

/* A peer's Compact answers a setpoint up to the buffer's depth behind the newest: the peer
 * watch must remember more setpoints than the drive buffers (and the ring stays a mask). */
_Static_assert(PM3R_PEER_RECENT > PM3R_DRIVE_KNOTS, "the peer watch remembers too few setpoints");
_Static_assert((PM3R_DRIVE_KNOTS & (PM3R_DRIVE_KNOTS - 1u)) == 0u, "PM3R_DRIVE_KNOTS a power of two");

/* ---- Small helpers ------------------------------------------------------------------------ */

/* Signed difference a - b of two wrapping microsecond times. */
static int32_t time_diff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    return d <= (uint32_t)INT32_MAX ? (int32_t)d : -(int32_t)(~d) - 1;
}

static uint16_t sat16(uint32_t n)
{
    return n > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)n;
}

static void count(uint32_t *counter)
{
    if (*counter != UINT32_MAX) {
        ++*counter;
    }
}

static void send(pm3r_drive *d, uint32_t base, const uint8_t *data, uint8_t len)
{
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = base + d->config.node;
    f.len = len;
    f.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    memcpy(f.data, data, len);
    if (d->port.can_send(d->port.context, &f) != 0) {
        count(&d->cnt.tx_error);
    }
}

static uint32_t clock_ns(const pm3r_drive *d)
{
    return d->port.clock_ns != NULL ? d->port.clock_ns(d->port.context) : 0u;
}

static void servo_write(pm3r_drive *d)
{
    if (d->port.servo_write != NULL) {
        d->port.servo_write(d->port.context, &d->servo);
    }
}

/* The servo output of a state without a valid step: theta held, no speed, no torque. */
static void servo_rest(pm3r_drive *d, uint8_t active, uint8_t hold)
{
    d->servo.omega = 0.0f;
    d->servo.tau = 0.0f;
    d->servo.omega_raw = 0;
    d->servo.tau_raw = 0;
    d->servo.saturated &= 1u; /* theta's clamp, if any, stays with the held theta */
    d->servo.active = active;
    d->servo.hold = hold;
}

/* The reported values once no valid step stands behind them: q held, the rest 0. */
static void last_rest(pm3r_drive *d)
{
    d->last.qd = 0;
    d->last.qdd = 0;
    d->last.tau = 0;
    d->last.power = 0;
    memset(d->last.tau_cause, 0, sizeof d->last.tau_cause);
    memset(d->last.tau_body, 0, sizeof d->last.tau_body);
    d->last.saturated = 0u;
    d->last.decomp_saturated = 0u;
}

static void clear_stream(pm3r_drive *d)
{
    d->knot_first = 0u;
    d->knot_count = 0u;
    d->seg_cur = 0u;
    d->seg_valid = 0u;
    d->streaming = 0u;
    d->reported_any = 0u;
    d->decomp_once = 0u;
    d->status_once = 0u;
    pm3r_peer_stream_end(&d->peers);
}

static const pm3r_drive_knot *knot_at(const pm3r_drive *d, unsigned k)
{
    return &d->knot[(d->knot_first + k) % PM3R_DRIVE_KNOTS];
}

static const pm3r_drive_knot *knot_newest(const pm3r_drive *d)
{
    return knot_at(d, (unsigned)d->knot_count - 1u);
}

/* Real time, streaming, the clock still in the lead before the first setpoint's time (after
 * it, the oldest knot kept is always at or before the clock). */
static int before_stream(const pm3r_drive *d, uint32_t t)
{
    return d->streaming && d->knot_count > 0u && time_diff(t, knot_at(d, 0u)->t_us) < 0;
}

/* The watchdog and the lead (us) a cycle period allows: the watchdog at least two cycles and
 * at most 10 s, the lead at most PM3R_DRIVE_LEAD_MAX_US and a whole number of cycles (so the
 * cycles still fall on the setpoints' times). */
static int timing_ok(uint32_t watchdog_us, uint32_t lead_us, uint32_t cycle_us)
{
    return cycle_us > 0u && watchdog_us >= 2u * cycle_us && watchdog_us <= 10000000u &&
           lead_us <= PM3R_DRIVE_LEAD_MAX_US && lead_us % cycle_us == 0u;
}

/* ---- Frames out --------------------------------------------------------------------------- */

static void send_heartbeat(pm3r_drive *d)
{
    struct pm3r_can_heartbeat_1_t hb;
    memset(&hb, 0, sizeof hb);
    hb.state = (uint8_t)d->state;
    hb.output_mode = d->output_mode;
    hb.decomp_stream = d->decomp_stream;
    hb.variant = (uint8_t)d->config.variant;
    hb.profile = d->profile;
    hb.fault = (uint8_t)d->fault;
    hb.core_status = d->core_status;
    hb.last_command = d->last_command;
    hb.last_result = d->last_result;
    hb.token = d->token;
    hb.node = d->config.node;
    hb.time_us = d->now_us;
    hb.cnt_setpoints = sat16(d->cnt.setpoints);
    hb.cnt_bad_length = sat16(d->cnt.bad_length);
    hb.cnt_bad_range = sat16(d->cnt.bad_range);
    hb.cnt_refused = sat16(d->cnt.refused);
    hb.cnt_unknown_id = sat16(d->cnt.unknown_id);
    hb.cnt_seq_gap = sat16(d->cnt.seq_gap);
    hb.cnt_underrun = sat16(d->cnt.underrun);
    hb.cnt_tx_error = sat16(d->cnt.tx_error);
    hb.param_id = d->param.id;
    uint8_t buf[PM3R_CAN_HEARTBEAT_1_LENGTH];
    (void)pm3r_can_heartbeat_1_pack(buf, &hb, sizeof buf);
    send(d, PM3R_DRIVE_ID_HEARTBEAT, buf, (uint8_t)sizeof buf);
}

static void heartbeat_if_due(pm3r_drive *d)
{
    if (time_diff(d->now_us, d->next_heartbeat_us) < 0) {
        return;
    }
    send_heartbeat(d);
    d->next_heartbeat_us += d->config.heartbeat_period_us;
    /* Far behind (the clock jumped): restart the period rather than send a burst. */
    if (time_diff(d->now_us, d->next_heartbeat_us) >= 0) {
        d->next_heartbeat_us = d->now_us + d->config.heartbeat_period_us;
    }
}

static void send_status_full(pm3r_drive *d, uint16_t seq)
{
    struct pm3r_can_status_1_t st;
    memset(&st, 0, sizeof st);
    uint8_t saturated = d->last.saturated;
    st.seq = seq;
    st.time_us = d->now_us;
    st.state = (uint8_t)d->state;
    st.output_mode = d->output_mode;
    st.flag_seq_gap = d->flag_seq_gap;
    st.flag_underrun = d->flag_underrun;
    st.fault = (uint8_t)d->fault;
    st.q = d->last.q;
    st.qd = d->last.qd;
    st.qdd = d->last.qdd;
    st.tau = d->last.tau;
    st.power = d->last.power;
    st.theta_cmd = d->servo.theta_raw;
    st.omega_cmd = d->servo.omega_raw;
    st.tau_cmd = d->servo.tau_raw;
    st.flag_saturated = saturated | (d->servo.saturated != 0u ? 1u : 0u);
    st.compute_ns = d->compute_ns;
    uint8_t buf[PM3R_CAN_STATUS_1_LENGTH];
    (void)pm3r_can_status_1_pack(buf, &st, sizeof buf);
    send(d, PM3R_DRIVE_ID_STATUS, buf, (uint8_t)sizeof buf);
    d->flag_seq_gap = 0u;
    d->flag_underrun = 0u;
}

/* A raw value of 2^-from in 2^-(from - shift) units (shift > 0), rounded to nearest (halves
 * up), clamped to a signed field of `bits` bits; *saturated set on a clamp. */
static int32_t narrow_field(int32_t raw, int shift, int bits, uint8_t *saturated)
{
    const int64_t v = ((int64_t)raw + (INT64_C(1) << (shift - 1))) >> shift;
    const int64_t hi = (INT64_C(1) << (bits - 1)) - 1;
    if (v > hi || v < -hi - 1) {
        *saturated = 1u;
        return (int32_t)(v > hi ? hi : -hi - 1);
    }
    return (int32_t)v;
}

/* The Compact frame (pm3r.dbc, Compact_1): the Status's tau (2^-27 N*m) in 24 bits of 2^-19,
 * theta_cmd's low 24 bits (2^-20 rad, wrapping every 16 rad), omega_cmd (2^-17 rad/s) in 20
 * bits of 2^-7, the closed loop's following error (2^-28 rad) in 12 bits of 2^-11; integers
 * only, the same for both variants. */
static void send_compact(pm3r_drive *d, uint16_t seq)
{
    struct pm3r_can_compact_1_t c;
    memset(&c, 0, sizeof c);
    uint8_t saturated = (uint8_t)(d->last.saturated | (d->servo.saturated != 0u ? 1u : 0u));
    c.seq = (uint8_t)seq;
    c.state = (uint8_t)d->state;
    c.fault = (uint8_t)d->fault;
    c.flag_seq_gap = d->flag_seq_gap;
    c.flag_underrun = d->flag_underrun;
    c.tau = narrow_field(d->last.tau, PM3R_WIRE_FB_TAU - PM3R_WIRE_FB_C_TAU, 24, &saturated);
    /* The generated pack keeps the low 24 bits: the wrap. */
    c.theta_cmd = d->servo.theta_raw;
    c.omega_cmd = narrow_field(d->servo.omega_raw, PM3R_WIRE_FB_OMEGA - PM3R_WIRE_FB_C_OMEGA, 20, &saturated);
    if (d->config.closed_loop != 0u) {
        c.following_error = (int16_t)narrow_field(d->following_error, PM3R_WIRE_FB_FOLLOWING - PM3R_WIRE_FB_C_FOLLOWING,
                                                    12, &saturated);
    }
    c.flag_saturated = saturated;
    /* Servo's tau_mean covers the cycles since the previous answer (Compact or Servo), so a
     * requested Servo frame averages over one setpoint period as in the verification profile. */
    d->tau_sum = 0;
    d->tau_cycles = 0u;
    uint8_t buf[PM3R_CAN_COMPACT_1_LENGTH];
    (void)pm3r_can_compact_1_pack(buf, &c, sizeof buf);
    send(d, PM3R_DRIVE_ID_COMPACT, buf, (uint8_t)sizeof buf);
    d->flag_seq_gap = 0u;
    d->flag_underrun = 0u;
}

/* The answer to one setpoint in the profile in force: the full Status (VERIFICATION, or a
 * REQUEST_STATUS pending) or the Compact frame. Returns 1 if the full Status went out (the
 * Servo frame goes with it in closed loop). */
static int send_status(pm3r_drive *d, uint16_t seq)
{
    if (d->profile == (uint8_t)PM3R_DRIVE_PROFILE_COMPACT && !d->status_once) {
        send_compact(d, seq);
        return 0;
    }
    d->status_once = 0u;
    send_status_full(d, seq);
    return 1;
}

static void send_decomp(pm3r_drive *d, uint16_t seq)
{
    struct pm3r_can_decomp_1_t dc;
    memset(&dc, 0, sizeof dc);
    dc.seq = seq;
    dc.time_us = d->now_us;
    dc.flag_saturated = d->last.decomp_saturated;
    dc.tau_acc = d->last.tau_cause[PM3R_CAUSE_ACC];
    dc.tau_vel = d->last.tau_cause[PM3R_CAUSE_VEL];
    dc.tau_grav = d->last.tau_cause[PM3R_CAUSE_GRAV];
    dc.tau_ext = d->last.tau_cause[PM3R_CAUSE_EXT];
    dc.tau_platform = d->last.tau_body[PM3R_BODY_PLATFORM];
    dc.tau_strut = d->last.tau_body[PM3R_BODY_STRUT];
    dc.tau_slider = d->last.tau_body[PM3R_BODY_SLIDER];
    dc.tau_screw = d->last.tau_body[PM3R_BODY_SCREW];
    dc.tau_rotor = d->last.tau_body[PM3R_BODY_ROTOR];
    uint8_t buf[PM3R_CAN_DECOMP_1_LENGTH];
    (void)pm3r_can_decomp_1_pack(buf, &dc, sizeof buf);
    send(d, PM3R_DRIVE_ID_DECOMP, buf, (uint8_t)sizeof buf);
}

/* This axis' values of one core step: the wire values (decomposition only on the full path),
 * and q, qd, qdd and tau for the servo output and loops, in the running core's own numbers. */
typedef struct {
    pm3r_drive_axis v;
    float q, qd, qdd, tau; /* the float core's (m, m/s, m/s^2, N*m) */
    int32_t q_q31, qd_q31, qdd_q31, tau_q31; /* the q31 core's (Q3.28, Q6.25, Q9.22, Q10.21) */
} axis_step;

/* 1 if the q31 core runs (the only one built, or the one configured). The closed loop's servo
 * is the same variant as the core: the q31 drive's loops are pm3r_servo_*_q31, on the q31
 * core's values, with no float in between. */
static int running_q31(const pm3r_drive *d)
{
    (void)d;
#if PM3R_DRIVE_HAVE_Q31 && PM3R_DRIVE_HAVE_F32
    return d->config.variant == PM3R_DRIVE_Q31;
#else
    return PM3R_DRIVE_HAVE_Q31;
#endif
}

/* ---- The servo loops (closed loop) -------------------------------------------------------- */

static int closed_loop(const pm3r_drive *d)
{
    return d->config.closed_loop != 0u;
}

/* Each helper below has the two variants' branches under their build switches, so that a
 * build without the float core has no float servo either (tools/fw_nofloat.py). */
static void loop_reset(pm3r_drive *d, int32_t count)
{
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_servo_arm_q31(&d->loop.q31, count);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_servo_arm_f32(&d->loop.f32, count);
#endif
}

static int loop_holding(const pm3r_drive *d)
{
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        return d->loop.q31.hold != 0u;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    return d->loop.f32.hold != 0u;
#else
    return 0;
#endif
}

/* The safe state with feedback: hold the last angle read, FF off. Once holding, the angle
 * held stays the one of the first fault. */
static void loop_hold(pm3r_drive *d)
{
    if (!closed_loop(d) || !d->have_count) {
        return;
    }
    if (!d->loop_armed) {
        loop_reset(d, d->count);
        d->loop_armed = 1u;
    }
    d->loop_tracking = 0u;
    if (loop_holding(d)) {
        return;
    }
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_servo_hold_q31(&d->loop.q31);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_servo_hold_f32(&d->loop.f32);
#endif
}

static void loop_set_ff(pm3r_drive *d)
{
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_servo_set_ff_q31(&d->loop.q31, d->ff_torque, d->ff_friction);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_servo_set_ff_f32(&d->loop.f32, d->ff_torque, d->ff_friction);
#endif
}

/* Writes one cycle's torque (wire units of 2^-27 N*m, converted to the port's 2^-24) and
 * keeps it for the Servo frame's mean. */
static void torque_out(pm3r_drive *d, int32_t tau_wire, uint8_t flags)
{
    d->tau_motor = tau_wire;
    d->tau_sum += tau_wire;
    ++d->tau_cycles;
    const int32_t raw = (int32_t)(((int64_t)tau_wire + 4) >> 3); /* 2^-27 -> 2^-24, rounded */
    d->port.torque_write(d->port.context, raw, flags);
}

/* One step of the loops on the last count: following the core's values at the cycle's
 * mid-point (mid), or holding (mid NULL). Returns 1 if the following error went over its
 * maximum (the loops then hold already in this cycle: pm3r_servo_step). The q31 branch is
 * integer from the core's Q formats to the torque written; the Servo frame's fields are
 * narrowed from the servo's Q formats (pm3r_servo.h) to the frame's. */
static int loop_step(pm3r_drive *d, const axis_step *mid)
{
    uint8_t sat = 0u;
    int over = 0;
    int32_t tau_wire = 0;
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_servo_instance_q31 *l = &d->loop.q31;
        pm3r_servo_ref_q31 ref;
        if (mid != NULL) {
            pm3r_servo_ref_core_q31(l, mid->q_q31, mid->qd_q31, mid->qdd_q31, mid->tau_q31, &ref);
        }
        pm3r_servo_out_q31 out;
        pm3r_servo_step_q31(l, mid != NULL ? &ref : NULL, d->count, &out);
        over = out.over;
        d->theta_meas = pm3r_wire_to_q(out.theta, PM3R_SQF_ANGLE, PM3R_WIRE_FB_THETA);
        d->following_error = pm3r_wire_from_q(out.following_error, PM3R_SQF_ANGLE, 28, &sat);
        d->omega_meas = pm3r_wire_to_q(out.omega, PM3R_SQF_SPEED, PM3R_WIRE_FB_OMEGA);
        d->tau_ff = pm3r_wire_from_q(out.tau_ff, PM3R_SQF_TORQUE, PM3R_WIRE_FB_TAU, &sat);
        tau_wire = pm3r_wire_from_q(out.tau, PM3R_SQF_TORQUE, PM3R_WIRE_FB_TAU, &sat);
        d->loop_limited = out.limited;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    if (!running_q31(d)) {
        pm3r_servo_instance_f32 *l = &d->loop.f32;
        pm3r_servo_ref_f32 ref;
        if (mid != NULL) {
            pm3r_servo_ref_core_f32(l, mid->q, mid->qd, mid->qdd, mid->tau, &ref);
        }
        pm3r_servo_out_f32 out;
        pm3r_servo_step_f32(l, mid != NULL ? &ref : NULL, d->count, &out);
        over = out.over;
        d->theta_meas = pm3r_wire_from_float(out.theta, PM3R_WIRE_FB_THETA, &sat);
        d->following_error = pm3r_wire_from_float(out.following_error, 28, &sat);
        d->omega_meas = pm3r_wire_from_float(out.omega, PM3R_WIRE_FB_OMEGA, &sat);
        d->tau_ff = pm3r_wire_from_float(out.tau_ff, PM3R_WIRE_FB_TAU, &sat);
        tau_wire = pm3r_wire_from_float(out.tau, PM3R_WIRE_FB_TAU, &sat);
        d->loop_limited = out.limited;
    }
#endif
    const uint8_t flags = (uint8_t)(PM3R_TORQUE_ACTIVE | (loop_holding(d) ? PM3R_TORQUE_HOLD : 0u));
    torque_out(d, tau_wire, flags);
    return over;
}

/* Motor off (IDLE, BOOT, or no count ever read): torque 0, not active. */
static void loop_off(pm3r_drive *d)
{
    d->loop_limited = 0u;
    d->tau_ff = 0;
    d->following_error = 0;
    torque_out(d, 0, 0u);
}

static void send_servo(pm3r_drive *d, uint16_t seq)
{
    struct pm3r_can_servo_1_t sv;
    memset(&sv, 0, sizeof sv);
    const int hold = d->state == PM3R_DRIVE_FAULT || loop_holding(d);
    sv.seq = seq;
    sv.time_us = d->now_us;
    sv.ff_torque = (uint8_t)(d->ff_torque && !hold);
    sv.ff_friction = (uint8_t)(d->ff_friction && !hold);
    sv.torque_limited = d->loop_limited;
    sv.hold = (uint8_t)hold;
    sv.theta_meas = d->theta_meas;
    sv.following_error = d->following_error;
    sv.omega_meas = d->omega_meas;
    sv.tau_motor = d->tau_motor;
    sv.tau_ff = d->tau_ff;
    sv.tau_mean = d->tau_cycles > 0u ? (int32_t)(d->tau_sum / (int64_t)d->tau_cycles) : d->tau_motor;
    d->tau_sum = 0;
    d->tau_cycles = 0u;
    uint8_t buf[PM3R_CAN_SERVO_1_LENGTH];
    (void)pm3r_can_servo_1_pack(buf, &sv, sizeof buf);
    send(d, PM3R_DRIVE_ID_SERVO, buf, (uint8_t)sizeof buf);
}

/* Enters FAULT with the safe output, and says so once (Fault frame). */
static void raise_fault(pm3r_drive *d, pm3r_drive_fault fault, int core_status, int32_t detail)
{
    struct pm3r_can_fault_1_t ft;
    memset(&ft, 0, sizeof ft);
    ft.fault = (uint8_t)fault;
    ft.core_status = (int8_t)core_status;
    ft.state_before = (uint8_t)d->state;
    ft.seq = d->knot_count > 0u ? knot_newest(d)->seq : 0u;
    ft.time_us = d->now_us;
    ft.detail = detail;
    ft.param_id = d->param.id;
    ft.peer_param_id = fault == PM3R_DRIVE_FAULT_PARAMS ? d->param.fault_peer_id : 0u;

    d->state = PM3R_DRIVE_FAULT;
    d->fault = fault;
    d->core_status = (int8_t)core_status;
    clear_stream(d);
    servo_rest(d, 1u, 1u);
    last_rest(d);
    servo_write(d);
    loop_hold(d);

    uint8_t buf[PM3R_CAN_FAULT_1_LENGTH];
    (void)pm3r_can_fault_1_pack(buf, &ft, sizeof buf);
    send(d, PM3R_DRIVE_ID_FAULT, buf, (uint8_t)sizeof buf);
}

/* Group stop: a peer's verdict (pm3r_peer.h, node 0: none) stops an IDLE or ENABLED drive. */
static int peer_fault(pm3r_drive *d, unsigned node)
{
    if (node == 0u || (d->state != PM3R_DRIVE_IDLE && d->state != PM3R_DRIVE_ENABLED)) {
        return 0;
    }
    raise_fault(d, PM3R_DRIVE_FAULT_PEER, 0, (int32_t)node);
    return 1;
}

/* ---- The control cycle -------------------------------------------------------------------- */


/* One cycle's setpoint in the running variant's form, and the interpolation of each variant
 * (pm3r_interp_f32.c, pm3r_interp_q31.c). */
typedef union {
    pm3r_drive_point f32;
#if PM3R_DRIVE_HAVE_Q31
    pm3r_setpoint_q31 q31;
#endif
} cycle_point;

/* Sets up segment j of the stream (0: knot[first] to the next, 1: the pair after it) in its
 * slot, unless it is set up or its second knot has not arrived. */
static void segment_ready(pm3r_drive *d, unsigned j)
{
    const unsigned slot = d->seg_cur ^ j;
    if (d->knot_count < j + 2u || ((unsigned)d->seg_valid >> slot & 1u) != 0u) {
        return;
    }
    const pm3r_drive_knot *k0 = knot_at(d, j);
    const pm3r_drive_knot *k1 = knot_at(d, j + 1u);
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_drive_segment_setup_q31(&d->seg[slot].q31, k0, k1);
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    if (!running_q31(d)) {
        pm3r_drive_segment_setup_f32(&d->seg[slot].f32, k0, k1);
    }
#endif
    d->seg_valid = (uint8_t)(d->seg_valid | 1u << slot);
}

/* The point at t of the segment from knot[first] to the next (set up here only if its
 * setpoint's reception did not). */
static void cycle_eval(pm3r_drive *d, uint32_t t, cycle_point *pt)
{
    segment_ready(d, 0u);
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_drive_segment_eval_q31(&d->seg[d->seg_cur].q31, t, &pt->q31);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_drive_segment_eval_f32(&d->seg[d->seg_cur].f32, t, &pt->f32);
#endif
}

static void cycle_hold(const pm3r_drive *d, const pm3r_drive_knot *k, cycle_point *pt)
{
    (void)d;
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_drive_knot_to_q31(k, &pt->q31);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_drive_point_from_knot_f32(k, &pt->f32);
#endif
}

/* The point dt_us after knot k by the knot's own Taylor series (closed loop, past the newest
 * knot by at most half a cycle), in the running variant's form: the q31 drive's in integers
 * (pm3r_drive_knot_extrapolate_q31), the float drive's in float. */
static void cycle_extrapolate(const pm3r_drive *d, const pm3r_drive_knot *k, uint32_t dt_us,
                              cycle_point *pt)
{
    (void)d;
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        pm3r_drive_knot_extrapolate_q31(k, dt_us, &pt->q31);
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    pm3r_drive_knot_extrapolate_f32(k, (float)dt_us * 1e-6f, &pt->f32);
#endif
}

/* The f32 core on one point, timed if ns is not NULL (*ns set only when the core accepts).
 * The fast path's output is read where it lies, not copied into a full one. */
#if PM3R_DRIVE_HAVE_F32
static int core_step_f32(pm3r_drive *d, const pm3r_drive_point *pt, int full, uint32_t *ns,
                         axis_step *out)
{
    const unsigned a = d->axis;
    pm3r_setpoint_f32 sp;
    pm3r_drive_point_to_f32(pt, &sp);
    const pm3r_wrench_f32 *ext = d->wrench_active ? &d->wrench.f32 : NULL;
    union {
        pm3r_ff_f32 fast;
        pm3r_ff_full_f32 full;
    } ff;
    const uint32_t t0 = ns != NULL ? clock_ns(d) : 0u;
    const pm3r_status rc = full ? pm3r_ff_step_full_f32(&d->core.f32, &sp, ext, &ff.full)
                                : pm3r_ff_step_f32(&d->core.f32, &sp, ext, &ff.fast);
    const uint32_t t1 = ns != NULL ? clock_ns(d) : 0u;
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
#endif

#if PM3R_DRIVE_HAVE_Q31
/* The q31 twin of core_step_f32, on the setpoint already in the core's formats. */
static int core_step_q31(pm3r_drive *d, const pm3r_setpoint_q31 *sp, int full, uint32_t *ns,
                         axis_step *out)
{
    const unsigned a = d->axis;
    const pm3r_wrench_q31 *ext = d->wrench_active ? &d->wrench.q31 : NULL;
    union {
        pm3r_ff_q31 fast;
        pm3r_ff_full_q31 full;
    } ff;
    const uint32_t t0 = ns != NULL ? clock_ns(d) : 0u;
    const pm3r_status rc = full ? pm3r_ff_step_full_q31(&d->core.q31, sp, ext, &ff.full)
                                : pm3r_ff_step_q31(&d->core.q31, sp, ext, &ff.fast);
    const uint32_t t1 = ns != NULL ? clock_ns(d) : 0u;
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
#endif

/* Runs the core on one point and, if it accepts, keeps this axis' values and sets the servo
 * output (and *keep, if not NULL: the step's values for the closed loop's servo). Returns the
 * core's status (on a refusal nothing is kept). */
static int core_step(pm3r_drive *d, const cycle_point *pt, int full, int timed, axis_step *keep)
{
    /* What the running variant's step does not write, zeroed here field by field: a memset of
     * the whole was a hundred instructions a cycle. */
    axis_step s;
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
    uint32_t *ns = timed ? &d->compute_ns : NULL;
    /* pm3r_drive_init refuses a variant that is not built. */
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        const int rc = core_step_q31(d, &pt->q31, full, ns, &s);
        if (rc != (int)PM3R_OK) {
            return rc;
        }
        pm3r_drive_servo_from_q31(d->rev_per_m_q, d->rev_per_m_fb, s.q_q31, s.qd_q31, s.tau_q31,
                                  d->output_mode == PM3R_DRIVE_MODE_FEEDFORWARD, &d->servo);
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    if (!running_q31(d)) {
        const int rc = core_step_f32(d, &pt->f32, full, ns, &s);
        if (rc != (int)PM3R_OK) {
            return rc;
        }
        d->servo.theta = d->rev_per_m * s.q;
        d->servo.omega = d->rev_per_m * s.qd;
        d->servo.tau = d->output_mode == PM3R_DRIVE_MODE_FEEDFORWARD ? s.tau : 0.0f;
        uint8_t sat[3] = {0u, 0u, 0u};
        d->servo.theta_raw = pm3r_wire_from_float(d->servo.theta, PM3R_WIRE_FB_THETA, &sat[0]);
        d->servo.omega_raw = pm3r_wire_from_float(d->servo.omega, PM3R_WIRE_FB_OMEGA, &sat[1]);
        d->servo.tau_raw = pm3r_wire_from_float(d->servo.tau, PM3R_WIRE_FB_TAU, &sat[2]);
        d->servo.saturated = (uint8_t)(sat[0] | sat[1] << 1 | sat[2] << 2);
    }
#endif
    d->last = s.v;
    d->servo.active = 1u;
    d->servo.hold = 0u;
    servo_write(d);
    if (keep != NULL) {
        *keep = s;
    }
    return (int)PM3R_OK;
}

/* Drops the knots the clock has passed: knot[first] becomes the newest one at or before t. */
static void drop_passed(pm3r_drive *d, uint32_t t)
{
    while (d->knot_count >= 2u && time_diff(knot_at(d, 1u)->t_us, t) <= 0) {
        d->knot_first = (uint8_t)((d->knot_first + 1u) % PM3R_DRIVE_KNOTS);
        --d->knot_count;
        /* The next pair's slot becomes the current one; the passed one's is free. */
        d->seg_valid = (uint8_t)(d->seg_valid & ~(1u << d->seg_cur));
        d->seg_cur = (uint8_t)(d->seg_cur ^ 1u);
    }
}


/* Closed loop: the setpoint at the middle of the cycle starting at t (t_mid = t + T/2), from
 * the segment around it, or past the newest knot (lockstep, or a knot less than T/2 ahead)
 * by that knot's Taylor series over at most T/2; in an underrun, the newest knot held. */
static void point_mid(pm3r_drive *d, uint32_t t, cycle_point *pt)
{
    const uint32_t half = d->config.cycle_period_us / 2u;
    const uint32_t t_mid = t + half;
    const pm3r_drive_knot *k0 = knot_at(d, 0u);
    if (d->knot_count >= 2u && time_diff(knot_at(d, 1u)->t_us, t_mid) >= 0) {
        cycle_eval(d, t_mid, pt);
        return;
    }
    const pm3r_drive_knot *kn = d->knot_count >= 2u ? knot_at(d, 1u) : k0;
    const int32_t ahead = time_diff(t_mid, kn->t_us);
    if (ahead >= 0 && ahead <= (int32_t)half) {
        cycle_extrapolate(d, kn, (uint32_t)ahead, pt);
    } else {
        cycle_hold(d, kn, pt);
    }
}

/* A cycle with no core step behind it: the loops hold (FAULT, or before the first setpoint).
 * Returns 0, run_step's "no valid step". */
static int hold_cycle(pm3r_drive *d)
{
    (void)loop_step(d, NULL);
    return 0;
}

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
    count(&d->encoder_held);
    d->count = (int32_t)((uint32_t)d->count + (uint32_t)d->count_step);
    return 1;
}

/* One closed-loop cycle at t: read the encoder, run the loops (following the core at the
 * cycle's mid-point when ENABLED and streaming, else holding, or off in IDLE), write the
 * torque. Returns 1 if a valid core step stands behind the outputs. */
static int closed_step(pm3r_drive *d, uint32_t t, int status)
{
    int32_t fresh = d->count;
    int rc = d->port.encoder_read(d->port.context, &fresh);
    if (rc == 1) {
        take_count(d, fresh);
    } else if (rc == 0 && hold_count(d)) {
        rc = 1;
    }
    if (d->state != PM3R_DRIVE_ENABLED && d->state != PM3R_DRIVE_FAULT) {
        servo_write(d);
        loop_off(d);
        return 0;
    }
    if (rc != 1 && d->state == PM3R_DRIVE_ENABLED) {
        raise_fault(d, PM3R_DRIVE_FAULT_ENCODER, 0, rc);
    }
    if (!d->have_count) {
        loop_off(d);
        return 0;
    }
    if (d->state == PM3R_DRIVE_ENABLED && !d->streaming) {
        const int32_t waited = time_diff(t, d->enabled_at_us);
        if (waited > (int32_t)d->config.watchdog_us) {
            raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, waited);
        } else {
            loop_hold(d);
            servo_write(d);
        }
        return hold_cycle(d);
    }
    if (d->state == PM3R_DRIVE_FAULT) {
        return hold_cycle(d);
    }
    if (before_stream(d, t)) {
        /* The lead before the first setpoint's time: hold, as before the first setpoint. */
        loop_hold(d);
        servo_write(d);
        return hold_cycle(d);
    }
    drop_passed(d, t);
    const int32_t behind = time_diff(t, knot_newest(d)->t_us);
    if (behind > 0) {
        count(&d->cnt.underrun);
        d->flag_underrun = 1u;
        if (behind > (int32_t)d->config.watchdog_us) {
            raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, behind);
            return hold_cycle(d);
        }
    }
    cycle_point pt;
    point_mid(d, t, &pt);
    axis_step mid;
    const int full = status && (d->decomp_stream || d->decomp_once);
    const int crc = core_step(d, &pt, full, status, &mid);
    if (crc != (int)PM3R_OK) {
        raise_fault(d, PM3R_DRIVE_FAULT_CORE, crc, 0);
        return hold_cycle(d);
    }
    if (!d->loop_armed || !d->loop_tracking) {
        /* The first cycle that follows: from the angle just read, armed bumplessly (its speed
         * estimate and integral seeded from the reference: pm3r_servo_arm). */
        loop_reset(d, d->count);
        d->loop_armed = 1u;
        d->loop_tracking = 1u;
    }
    if (loop_step(d, &mid)) {
        const int64_t e = (int64_t)d->following_error >> 8; /* 2^-28 -> 2^-20 rad */
        raise_fault(d, PM3R_DRIVE_FAULT_FOLLOWING_ERROR, 0,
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
    if (closed_loop(d)) {
        return closed_step(d, t, status);
    }
    if (d->state != PM3R_DRIVE_ENABLED) {
        servo_write(d);
        return 0;
    }
    if (!d->streaming) {
        /* ENABLED, waiting for the first setpoint: the safe output, under the watchdog. */
        const int32_t waited = time_diff(t, d->enabled_at_us);
        if (waited > (int32_t)d->config.watchdog_us) {
            raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, waited);
        } else {
            servo_write(d);
        }
        return 0;
    }
    if (before_stream(d, t)) {
        /* The lead before the first setpoint's time: still the safe output. */
        servo_write(d);
        return 0;
    }
    drop_passed(d, t);
    cycle_point pt;
    const pm3r_drive_knot *k0 = knot_at(d, 0u);
    if (d->knot_count >= 2u) {
        cycle_eval(d, t, &pt);
    } else {
        const int32_t behind = time_diff(t, k0->t_us);
        if (behind > 0) {
            /* Underrun: no setpoint at or after t. Hold the newest one, under the watchdog. */
            count(&d->cnt.underrun);
            d->flag_underrun = 1u;
            if (behind > (int32_t)d->config.watchdog_us) {
                raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, behind);
                return 0;
            }
        }
        cycle_hold(d, k0, &pt);
    }
    const int full = status && (d->decomp_stream || d->decomp_once);
    const int rc = core_step(d, &pt, full, status, NULL);
    if (rc != (int)PM3R_OK) {
        raise_fault(d, PM3R_DRIVE_FAULT_CORE, rc, 0);
        return 0;
    }
    return 1;
}

/* After a reported step: the Decomp if one is wanted. */
static void decomp_if_wanted(pm3r_drive *d, uint16_t seq)
{
    if (d->state == PM3R_DRIVE_ENABLED && (d->decomp_stream || d->decomp_once)) {
        send_decomp(d, seq);
        d->decomp_once = 0u;
    }
}

/* Closed-loop lockstep: runs the grid cycles up to t (in FAULT too: the hold runs on the
 * plant), the last of them the reported one, and answers with Status and Servo. */
static void lockstep_closed(pm3r_drive *d, uint32_t t, uint16_t seq)
{
    const uint32_t period = d->config.cycle_period_us;
    while (time_diff(t, d->next_cycle_us) >= 0) {
        const uint32_t tc = d->next_cycle_us;
        d->next_cycle_us += period;
        (void)run_step(d, tc, time_diff(t, d->next_cycle_us) < 0);
    }
    if (send_status(d, seq)) {
        send_servo(d, seq);
    }
    decomp_if_wanted(d, seq);
    heartbeat_if_due(d);
}

/* Lockstep: runs the cycles due before t, then the step at exactly t, and answers. */
static void lockstep_advance(pm3r_drive *d, uint32_t t, uint16_t seq)
{
    if (closed_loop(d)) {
        lockstep_closed(d, t, seq);
        return;
    }
    const uint32_t period = d->config.cycle_period_us;
    while (d->state == PM3R_DRIVE_ENABLED && time_diff(t, d->next_cycle_us) > 0) {
        (void)run_step(d, d->next_cycle_us, 0);
        d->next_cycle_us += period;
    }
    if (d->state == PM3R_DRIVE_ENABLED) {
        (void)run_step(d, t, 1);
        if (d->next_cycle_us == t) {
            d->next_cycle_us += period;
        }
    }
    (void)send_status(d, seq);
    decomp_if_wanted(d, seq);
    heartbeat_if_due(d);
}

/* ---- Frames in ---------------------------------------------------------------------------- */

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
    const pm3r_drive_knot *newest = have ? knot_newest(d) : NULL;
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
        count(&d->cnt.bad_range);
        return;
    }
    if (d->state != PM3R_DRIVE_ENABLED) {
        count(&d->cnt.refused);
        /* Closed-loop lockstep in FAULT: the setpoint's time still advances the hold's cycles,
         * by at most the watchdog time (a bounded run). */
        const int32_t step = time_diff(k.t_us, d->now_us);
        if (closed_loop(d) && d->config.timing == PM3R_DRIVE_LOCKSTEP &&
            d->state == PM3R_DRIVE_FAULT && d->loop_armed && step > 0 &&
            step <= (int32_t)d->config.watchdog_us) {
            lockstep_advance(d, k.t_us, k.seq);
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
        const pm3r_drive_knot *newest = knot_newest(d);
        const int32_t step = time_diff(k.t_us, newest->t_us);
        if (step <= 0 || d->knot_count >= PM3R_DRIVE_KNOTS) {
            count(&d->cnt.refused);
            return;
        }
        if (step > (int32_t)d->config.watchdog_us) {
            /* A hole in the stream longer than the watchdog allows. */
            raise_fault(d, PM3R_DRIVE_FAULT_WATCHDOG, 0, step);
            if (d->config.timing == PM3R_DRIVE_LOCKSTEP) {
                (void)send_status(d, k.seq);
            }
            return;
        }
        /* A step no trajectory within the machine's jerk limit can make (pm3r_plausible.h):
         * a value altered on the way, or a stream that jumped. Refused like a value out of
         * range, before it can be used. */
        if (!pm3r_setpoint_plausible(newest, &k, (uint32_t)step, d->limit_raw[PM3R_DRIVE_DDDPHI])) {
            count(&d->cnt.bad_range);
            return;
        }
        if (k.seq != (uint16_t)(newest->seq + 1u)) {
            count(&d->cnt.seq_gap);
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
        if (lockstep && !closed_loop(d)) {
            d->now_us = k.t_us;
        }
        (void)peer_fault(d, peer);
        if (lockstep && closed_loop(d)) {
            lockstep_advance(d, k.t_us, k.seq); /* the hold's cycles up to t; Status, Servo */
        } else if (lockstep) {
            (void)send_status(d, k.seq);
        }
        return;
    }
    count(&d->cnt.setpoints);
    /* The segments this knot completes, here rather than in the cycle that reaches them. */
    segment_ready(d, 0u);
    segment_ready(d, 1u);
    if (d->config.timing == PM3R_DRIVE_LOCKSTEP) {
        lockstep_advance(d, k.t_us, k.seq);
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
        count(&d->cnt.bad_range);
        return;
    }
    /* d->wrench is a union: only the running variant's form is written. */
#if PM3R_DRIVE_HAVE_Q31
    if (running_q31(d)) {
        for (int i = 0; i < 3; ++i) {
            d->wrench.q31.force[i] = pm3r_wire_to_q(raw[0][i], PM3R_WIRE_FB_FORCE, PM3R_QF_FORCE);
            d->wrench.q31.point[i] = pm3r_wire_to_q(raw[1][i], PM3R_WIRE_FB_POINT, PM3R_QF_LEN);
            d->wrench.q31.moment[i] = pm3r_wire_to_q(raw[2][i], PM3R_WIRE_FB_MOMENT, PM3R_QF_MOMENT);
        }
        d->wrench_active = (uint8_t)nonzero;
        return;
    }
#endif
#if PM3R_DRIVE_HAVE_F32
    for (int i = 0; i < 3; ++i) {
        d->wrench.f32.force[i] = pm3r_wire_to_float(raw[0][i], PM3R_WIRE_FB_FORCE);
        d->wrench.f32.point[i] = pm3r_wire_to_float(raw[1][i], PM3R_WIRE_FB_POINT);
        d->wrench.f32.moment[i] = pm3r_wire_to_float(raw[2][i], PM3R_WIRE_FB_MOMENT);
    }
    d->wrench_active = (uint8_t)nonzero;
#endif
}

/* The state machine's answer to a command: the result, and the transition if any. */
static pm3r_drive_result command(pm3r_drive *d, const struct pm3r_can_command_1_t *c)
{
    switch ((pm3r_drive_command)c->command) {
    case PM3R_DRIVE_CMD_PING:
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_ENABLE:
        if (d->state != PM3R_DRIVE_IDLE || pm3r_peer_blocks_enable(&d->peers) != 0u) {
            break;
        }
        {
            /* The three drives must hold one parameter set: a fault naming both IDs. */
            const unsigned peer = pm3r_param_peer_mismatch(d, &d->param.fault_peer_id);
            if (peer != 0u) {
                raise_fault(d, PM3R_DRIVE_FAULT_PARAMS, 0, (int32_t)peer);
                break;
            }
        }
        d->state = PM3R_DRIVE_ENABLED;
        clear_stream(d);
        d->flag_seq_gap = 0u;
        d->flag_underrun = 0u;
        d->enabled_at_us = d->now_us;
        d->loop_armed = 0u;
        d->loop_tracking = 0u;
        servo_rest(d, 1u, 1u);
        servo_write(d);
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_DISABLE:
        if (d->state != PM3R_DRIVE_ENABLED) {
            break;
        }
        d->state = PM3R_DRIVE_IDLE;
        clear_stream(d);
        servo_rest(d, 0u, 0u);
        last_rest(d);
        servo_write(d);
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_CLEAR_FAULT:
        if (d->state != PM3R_DRIVE_FAULT ||
            pm3r_peer_blocks_clear(&d->peers, d->fault == PM3R_DRIVE_FAULT_PEER) != 0u) {
            break;
        }
        d->state = PM3R_DRIVE_IDLE;
        d->fault = PM3R_DRIVE_FAULT_NONE;
        d->core_status = 0;
        servo_rest(d, 0u, 0u);
        servo_write(d);
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_SET_MODE:
        if (d->state != PM3R_DRIVE_IDLE) {
            break;
        }
        {
            /* Wire -> us (watchdog 1 ms, lead 4 ms a step): watchdog 0 keeps the one in force; the lead is taken as sent. */
            const uint32_t watchdog_us = c->watchdog_ms != 0u ? (uint32_t)c->watchdog_ms * 1000u
                                                              : d->config.watchdog_us;
            const uint32_t lead_us = (uint32_t)c->lead_ms * PM3R_DRIVE_LEAD_LSB_US;
            if (!timing_ok(watchdog_us, lead_us, d->config.cycle_period_us)) {
                return PM3R_DRIVE_RESULT_INVALID;
            }
            d->config.watchdog_us = watchdog_us;
            d->config.lead_us = lead_us;
        }
        d->output_mode = c->output_mode;
        d->decomp_stream = c->decomp_stream;
        d->profile = c->profile;
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_REQUEST_STATUS:
        if (d->state != PM3R_DRIVE_ENABLED) {
            break;
        }
        d->status_once = 1u;
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_REQUEST_DECOMP:
        if (d->state != PM3R_DRIVE_ENABLED) {
            break;
        }
        d->decomp_once = 1u;
        return PM3R_DRIVE_RESULT_OK;
    case PM3R_DRIVE_CMD_SET_FF:
        d->ff_torque = c->ff_torque;
        d->ff_friction = c->ff_friction;
        if (closed_loop(d)) {
            loop_set_ff(d);
        }
        return PM3R_DRIVE_RESULT_OK;
    }
    count(&d->cnt.refused);
    return PM3R_DRIVE_RESULT_REFUSED_STATE;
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
        count(&d->cnt.bad_range);
        d->last_result = (uint8_t)PM3R_DRIVE_RESULT_INVALID;
    } else {
        d->last_result = (uint8_t)command(d, &c);
    }
    send_heartbeat(d);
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
        count(&d->cnt.unknown_id);
        return;
    }
    const frame_kind kind = classify(d, f->id);
    if (kind == FRAME_UNKNOWN) {
        count(&d->cnt.unknown_id);
        return;
    }
    if (kind == FRAME_OTHER_NODE) {
        (void)peer_fault(d, pm3r_peer_frame(&d->peers, f, d->now_us));
        return;
    }
    const uint8_t expected = kind == FRAME_SETPOINT           ? (uint8_t)PM3R_CAN_SETPOINT_LENGTH
                             : kind == FRAME_SETPOINT_COMPACT ? (uint8_t)PM3R_CAN_SETPOINT_COMPACT_LENGTH
                             : kind == FRAME_WRENCH           ? (uint8_t)PM3R_CAN_WRENCH_LENGTH
                             : kind == FRAME_PARAM            ? (uint8_t)PM3R_CAN_PARAM_REQUEST_1_LENGTH
                                                              : (uint8_t)PM3R_CAN_COMMAND_1_LENGTH;
    if ((f->flags & PM3R_CAN_FLAG_FD) == 0u || (f->flags & PM3R_CAN_FLAG_RTR) != 0u ||
        f->len != expected) {
        count(&d->cnt.bad_length);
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
        const int rc = d->port.can_recv(d->port.context, &f);
        if (rc < 0) {
            return rc;
        }
        if (rc == 0) {
            break;
        }
        if (f.len > PM3R_CAN_MAX_LEN) {
            count(&d->cnt.bad_length);
        } else {
            pm3r_drive_handle_frame(d, &f);
        }
        ++handled;
    }
    return handled;
}

int pm3r_drive_tick(pm3r_drive *d)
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
    if (!peer_fault(d, pm3r_peer_check_clock(&d->peers, t)) && d->state == PM3R_DRIVE_ENABLED &&
        d->streaming) {
        const uint32_t newest = knot_newest(d)->t_us;
        (void)peer_fault(d, pm3r_peer_check_stream(&d->peers, time_diff(t, newest) < 0 ? t : newest, 1));
    }
    /* This cycle reports the newest setpoint at or before t, unless that one was reported. */
    int report = 0;
    uint16_t seq = 0u;
    if (d->state == PM3R_DRIVE_ENABLED && d->streaming) {
        drop_passed(d, t);
        const pm3r_drive_knot *k0 = knot_at(d, 0u);
        if (time_diff(t, k0->t_us) >= 0 && (!d->reported_any || k0->t_us != d->reported_t_us)) {
            report = 1;
            seq = k0->seq;
            d->reported_any = 1u;
            d->reported_t_us = k0->t_us;
        }
    }
    int reported = 0;
    if (run_step(d, t, report) && report) {
        if (send_status(d, seq) && closed_loop(d)) {
            send_servo(d, seq);
        }
        decomp_if_wanted(d, seq);
        reported = 1;
    }
    d->next_cycle_us = t + d->config.cycle_period_us;
    /* A heartbeat that falls due in a cycle that reported waits for the next cycle, so that no
     * cycle packs both frames; one cycle at most (it goes out then, report or not). */
    if (!reported || time_diff(t, d->next_heartbeat_us) >= (int32_t)d->config.cycle_period_us) {
        heartbeat_if_due(d);
    }
    return PM3R_DRIVE_OK;
}

/* ---- Init --------------------------------------------------------------------------------- */

void pm3r_drive_config_default(pm3r_drive_config *config)
{
    if (config == NULL) {
        return;
    }
    config->node = 1u;
    config->variant = PM3R_DRIVE_F32;
    config->timing = PM3R_DRIVE_LOCKSTEP;
    config->cycle_period_us = 100u;
    config->watchdog_us = 5000u;
    config->lead_us = 0u;
    config->heartbeat_period_us = 100000u;
    config->output_mode = PM3R_DRIVE_MODE_FEEDFORWARD;
    config->peer_timeout_periods = 3u;
    config->peer_heartbeat_periods = 3u;
    config->peer_period_us = 0u;
    config->closed_loop = 0u;
    config->encoder_cpr = 1048576u;
    config->kp = 50.0;
    config->fv = 100.0;
    config->fi = 20.0;
    config->following_error_max = 1.0;
    config->encoder_hold_cycles = 0u;
    config->ff_torque = 1u;
    config->ff_friction = 1u;
}

void pm3r_drive_config_alone(pm3r_drive_config *config)
{
    pm3r_drive_config_default(config);
    if (config != NULL) {
        config->peer_timeout_periods = 0u;
    }
}

int pm3r_drive_variant_built(pm3r_drive_variant variant)
{
    return (variant == PM3R_DRIVE_F32 && PM3R_DRIVE_HAVE_F32) ||
           (variant == PM3R_DRIVE_Q31 && PM3R_DRIVE_HAVE_Q31);
}

static int config_ok(const pm3r_drive_config *c)
{
    return c->node >= PM3R_DRIVE_NODE_MIN && c->node <= PM3R_DRIVE_NODE_MAX &&
           (c->variant == PM3R_DRIVE_F32 || c->variant == PM3R_DRIVE_Q31) &&
           (c->timing == PM3R_DRIVE_LOCKSTEP || c->timing == PM3R_DRIVE_REALTIME) &&
           c->cycle_period_us >= 10u && c->cycle_period_us <= 10000u &&
           timing_ok(c->watchdog_us, c->lead_us, c->cycle_period_us) &&
           c->heartbeat_period_us >= c->cycle_period_us && c->heartbeat_period_us <= 60000000u &&
           (c->output_mode == PM3R_DRIVE_MODE_POSITION || c->output_mode == PM3R_DRIVE_MODE_FEEDFORWARD) &&
           c->peer_timeout_periods <= PM3R_DRIVE_PEER_PERIODS_MAX &&
           c->peer_heartbeat_periods >= 1u && c->peer_heartbeat_periods <= PM3R_DRIVE_PEER_PERIODS_MAX &&
           c->peer_period_us <= 10000000u &&
           c->closed_loop <= 1u && c->ff_torque <= 1u && c->ff_friction <= 1u &&
           c->encoder_hold_cycles <= PM3R_DRIVE_ENCODER_HOLD_MAX &&
           (!c->closed_loop || c->cycle_period_us % 2u == 0u);
}

/* The servo's design values from the configuration and this axis of the machine. */
static void servo_params(const pm3r_drive_config *c, const pm3r_machine *m, unsigned axis,
                         pm3r_servo_params *p)
{
    const pm3r_machine_chain *ch = &m->chain[axis];
    pm3r_servo_params_default(p);
    p->inertia = pm3r_machine_axis_inertia(m, axis);
    p->lead = ch->lead;
    p->stroke_max_abs = fmax(fabs(ch->stroke_min), fabs(ch->stroke_max));
    p->period = (double)c->cycle_period_us * 1e-6;
    p->encoder_cpr = c->encoder_cpr;
    p->kp = c->kp;
    p->fv = c->fv;
    p->fi = c->fi;
    p->torque_peak = ch->torque_peak;
    p->friction_coulomb = ch->friction_coulomb;
    p->friction_viscous = ch->friction_viscous;
    p->friction_omega_s = ch->friction_omega_s;
    p->following_error_max = c->following_error_max;
}

/* A machine limit in wire units, rounded down so that a raw value within it is within the
 * limit; 0 (refuse everything) for a limit that is not positive. */
static int32_t limit_raw(double limit, int fb)
{
    const double y = floor(limit * (double)(UINT32_C(1) << fb));
    if (!(y > 0.0)) {
        return 0;
    }
    return y >= 2147483647.0 ? INT32_MAX : (int32_t)y;
}

/* The machine-dependent part of a drive (pm3r_drive.h), made and checked before anything of
 * the drive is touched: the core's instance, the closed loop's servo (of the core's variant:
 * only the running one is set up), the q31 drive's rad/m. */
int pm3r_drive_prepare_machine(const pm3r_drive_config *config, const pm3r_machine *machine,
                               pm3r_drive_machine_parts *p)
{
    const unsigned axis = (unsigned)config->node - 1u;
    const double lead = machine->chain[axis].lead;
    if (!(lead > 0.0) || !(TWO_PI / lead < 1e30)) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    memset(p, 0, sizeof *p);
    if (config->closed_loop) {
        pm3r_servo_params sp;
        servo_params(config, machine, axis, &sp);
        if (!pm3r_servo_params_ok(&sp)) {
            /* The gains, cpr or following error (config), or the machine's torque, friction
             * or inertia. */
            return config->encoder_cpr < PM3R_SERVO_CPR_MIN || config->encoder_cpr > PM3R_SERVO_CPR_MAX ||
                           !(config->kp > 0.0 && config->kp <= 3.141592653589793 * config->fv) ||
                           !(config->fv > 0.0 && config->fv * sp.period <= 0.25) ||
                           !(config->fi >= 0.0 && config->fi <= 0.5 * config->fv) ||
                           !(config->following_error_max > 0.0 && config->following_error_max <= 256.0)
                       ? PM3R_DRIVE_ERR_CONFIG
                       : PM3R_DRIVE_ERR_MACHINE;
        }
        int src = PM3R_SERVO_ERR_ARG;
#if PM3R_DRIVE_HAVE_Q31
        if (config->variant == PM3R_DRIVE_Q31) {
            src = pm3r_servo_init_q31(&p->loop.q31, &sp);
        }
#endif
#if PM3R_DRIVE_HAVE_F32
        if (config->variant == PM3R_DRIVE_F32) {
            src = pm3r_servo_init_f32(&p->loop.f32, &sp);
        }
#endif
        if (src != PM3R_SERVO_OK) {
            return PM3R_DRIVE_ERR_MACHINE;
        }
    }
#if PM3R_DRIVE_HAVE_F32
    if (config->variant == PM3R_DRIVE_F32) {
        pm3r_params_f32 params;
        if (pm3r_machine_to_f32(machine, &params) != PM3R_DRIVE_OK ||
            pm3r_init_f32(&p->core.f32, &params) != PM3R_OK) {
            return PM3R_DRIVE_ERR_MACHINE;
        }
        p->rev_per_m = (float)(TWO_PI / lead);
    }
#endif
#if PM3R_DRIVE_HAVE_Q31
    if (config->variant == PM3R_DRIVE_Q31) {
        pm3r_params_q31 params;
        if (pm3r_machine_to_q31(machine, &params) != PM3R_DRIVE_OK ||
            pm3r_init_q31(&p->core.q31, &params) != PM3R_OK ||
            pm3r_drive_rev_per_m_q31(lead, &p->rev_per_m_q, &p->rev_per_m_fb) != 0) {
            return PM3R_DRIVE_ERR_MACHINE;
        }
    }
#endif
    return PM3R_DRIVE_OK;
}

/* Puts the prepared parts and the machine's wire limits in force (d->config the one they were
 * prepared with). */
static void put_machine(pm3r_drive *d, const pm3r_machine *machine, const pm3r_drive_machine_parts *p)
{
    /* The same members as pm3r_drive's unions (two anonymous unions are distinct types). */
    _Static_assert(sizeof d->core == sizeof p->core && sizeof d->loop == sizeof p->loop,
                   "pm3r_drive_machine_parts and pm3r_drive disagree");
    memcpy(&d->core, &p->core, sizeof d->core);
    d->rev_per_m = p->rev_per_m;
    d->rev_per_m_q = p->rev_per_m_q;
    d->rev_per_m_fb = p->rev_per_m_fb;
    if (d->config.closed_loop) {
        memcpy(&d->loop, &p->loop, sizeof d->loop);
        loop_set_ff(d);
    }
    const pm3r_machine_limits *l = &machine->limits;
    d->limit_raw[PM3R_DRIVE_PHI] = limit_raw(l->phi_max, PM3R_WIRE_FB_PHI);
    d->limit_raw[PM3R_DRIVE_DPHI] = limit_raw(l->dphi_max, PM3R_WIRE_FB_DPHI);
    d->limit_raw[PM3R_DRIVE_DDPHI] = limit_raw(l->ddphi_max, PM3R_WIRE_FB_DDPHI);
    d->limit_raw[PM3R_DRIVE_DDDPHI] = limit_raw(l->dddphi_max, PM3R_WIRE_FB_DDDPHI);
    d->wrench_limit_raw[0] = limit_raw(l->force_max, PM3R_WIRE_FB_FORCE);
    d->wrench_limit_raw[1] = limit_raw(l->point_max, PM3R_WIRE_FB_POINT);
    d->wrench_limit_raw[2] = limit_raw(l->moment_max, PM3R_WIRE_FB_MOMENT);
}

int pm3r_drive_init(pm3r_drive *d, const pm3r_drive_config *config, const pm3r_machine *machine,
                    const pm3r_port *port)
{
    if (d == NULL || config == NULL || machine == NULL || port == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    if (port->can_send == NULL || port->can_recv == NULL ||
        (config->closed_loop && (port->encoder_read == NULL || port->torque_write == NULL))) {
        return PM3R_DRIVE_ERR_PORT;
    }
    if (!config_ok(config)) {
        return PM3R_DRIVE_ERR_CONFIG;
    }
    if (!pm3r_drive_variant_built(config->variant)) {
        return PM3R_DRIVE_ERR_VARIANT;
    }
    /* Everything is checked into locals first, so that a refusal leaves *d alone. */
    pm3r_drive_machine_parts parts;
    const int rc = pm3r_drive_prepare_machine(config, machine, &parts);
    if (rc != PM3R_DRIVE_OK) {
        return rc;
    }

    memset(d, 0, sizeof *d);
    d->config = *config;
    d->port = *port;
    d->state = PM3R_DRIVE_BOOT;
    d->axis = (uint8_t)(config->node - 1u);
    d->output_mode = (uint8_t)config->output_mode;
    pm3r_param_init(&d->param, machine, config);
    d->ff_torque = config->ff_torque;
    d->ff_friction = config->ff_friction;
    put_machine(d, machine, &parts);
    d->next_heartbeat_us = config->heartbeat_period_us;
    pm3r_peer_init(&d->peers, config->node, config->peer_timeout_periods, config->peer_period_us,
                   config->peer_heartbeat_periods, config->heartbeat_period_us,
                   config->timing == PM3R_DRIVE_REALTIME);
    return PM3R_DRIVE_OK;
}

int pm3r_drive_start(pm3r_drive *d)
{
    if (d == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    if (d->state != PM3R_DRIVE_BOOT) {
        return PM3R_DRIVE_ERR_STATE;
    }
    d->state = PM3R_DRIVE_IDLE;
    servo_rest(d, 0u, 0u);
    servo_write(d);
    send_heartbeat(d);
    d->next_heartbeat_us = d->now_us + d->config.heartbeat_period_us;
    return PM3R_DRIVE_OK;
}

const char *pm3r_drive_err_str(int err)
{
    switch (err) {
    case PM3R_DRIVE_OK: return "ok";
    case PM3R_DRIVE_ERR_ARG: return "a NULL argument";
    case PM3R_DRIVE_ERR_CONFIG: return "a configuration value out of range";
    case PM3R_DRIVE_ERR_MACHINE: return "machine parameters refused by the core (or beyond its number format)";
    case PM3R_DRIVE_ERR_VARIANT: return "core variant not built into this program";
    case PM3R_DRIVE_ERR_PORT: return "the port lacks can_send or can_recv";
    case PM3R_DRIVE_ERR_STATE: return "not allowed in the drive's state or timing mode";
    case PM3R_DRIVE_ERR_PORT_AGAIN: return "port: transmit queue full";
    case PM3R_DRIVE_ERR_PORT_IO: return "port: I/O error";
    case PM3R_DRIVE_ERR_PORT_DOWN: return "port: interface down";
    default: return "unknown error";
    }
}

void pm3r_drive_take_machine(pm3r_drive *d, const pm3r_machine *machine, const pm3r_drive_config *config,
                             const pm3r_drive_machine_parts *parts)
{
    if (d == NULL || machine == NULL || config == NULL || parts == NULL || d->state != PM3R_DRIVE_IDLE) {
        return;
    }
    d->config.kp = config->kp;
    d->config.fv = config->fv;
    d->config.fi = config->fi;
    d->config.following_error_max = config->following_error_max;
    put_machine(d, machine, parts);
    send_heartbeat(d);
}
