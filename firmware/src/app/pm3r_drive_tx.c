/* pm3r_drive_tx.c: the drive's frames out (pm3r_drive.h): Heartbeat, Status, Compact, Decomp
 * and Servo, packed by the code cantools generates from firmware/protocol/pm3r.dbc
 * (pm3r_can.h); a node's frames use the node-1 functions at ID base + node (the generator
 * checks that the layouts match). The Fault frame goes out with the fault
 * (pm3r_drive_state.c). */
#include <string.h>

#include "pm3r_can.h"
#include "pm3r_drive_internal.h"
#include "pm3r_wire.h"

static uint16_t sat16(uint32_t n)
{
    return n > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)n;
}

void pm3r_drive_send(pm3r_drive *d, uint32_t base, const uint8_t *data, uint8_t len)
{
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = base + d->config.node;
    f.len = len;
    f.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    memcpy(f.data, data, len);
    if (d->port.bus.send(d->port.bus.context, &f) != 0) {
        pm3r_drive_count(&d->cnt.tx_error);
    }
}

void pm3r_drive_send_heartbeat(pm3r_drive *d)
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
    pm3r_drive_send(d, PM3R_DRIVE_ID_HEARTBEAT, buf, (uint8_t)sizeof buf);
}

void pm3r_drive_heartbeat_if_due(pm3r_drive *d)
{
    if (pm3r_drive_time_diff(d->now_us, d->next_heartbeat_us) < 0) {
        return;
    }
    pm3r_drive_send_heartbeat(d);
    d->next_heartbeat_us += d->config.heartbeat_period_us;
    /* Far behind (the clock jumped): restart the period rather than send a burst. */
    if (pm3r_drive_time_diff(d->now_us, d->next_heartbeat_us) >= 0) {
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
    pm3r_drive_send(d, PM3R_DRIVE_ID_STATUS, buf, (uint8_t)sizeof buf);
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
    pm3r_drive_send(d, PM3R_DRIVE_ID_COMPACT, buf, (uint8_t)sizeof buf);
    d->flag_seq_gap = 0u;
    d->flag_underrun = 0u;
}

int pm3r_drive_send_status(pm3r_drive *d, uint16_t seq)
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
    pm3r_drive_send(d, PM3R_DRIVE_ID_DECOMP, buf, (uint8_t)sizeof buf);
}

void pm3r_drive_send_servo(pm3r_drive *d, uint16_t seq)
{
    struct pm3r_can_servo_1_t sv;
    memset(&sv, 0, sizeof sv);
    const int hold = d->state == PM3R_DRIVE_FAULT || PM3R_DRIVE_RUNNING(d, pm3r_drive_loop_holding, d);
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
    pm3r_drive_send(d, PM3R_DRIVE_ID_SERVO, buf, (uint8_t)sizeof buf);
}

void pm3r_drive_decomp_if_wanted(pm3r_drive *d, uint16_t seq)
{
    if (d->state == PM3R_DRIVE_ENABLED && (d->decomp_stream || d->decomp_once)) {
        send_decomp(d, seq);
        d->decomp_once = 0u;
    }
}

