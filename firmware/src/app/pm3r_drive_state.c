/* pm3r_drive_state.c: the drive's state machine (pm3r_drive.h, "States" and "Commands"): the
 * answer to each command in each state, the faults and the safe outputs each state gives. */
#include <string.h>

#include "pm3r/pm3r_param.h"
#include "pm3r_can.h"
#include "pm3r_drive_internal.h"

void pm3r_drive_servo_write(pm3r_drive *d)
{
    d->port.axis.servo_write(d->port.axis.context, &d->servo);
}

void pm3r_drive_servo_rest(pm3r_drive *d, uint8_t active, uint8_t hold)
{
    d->servo.omega = 0.0f;
    d->servo.tau = 0.0f;
    d->servo.omega_raw = 0;
    d->servo.tau_raw = 0;
    d->servo.saturated &= 1u; /* theta's clamp, if any, stays with the held theta */
    d->servo.active = active;
    d->servo.hold = hold;
}

void pm3r_drive_last_rest(pm3r_drive *d)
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

void pm3r_drive_clear_stream(pm3r_drive *d)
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

void pm3r_drive_raise_fault(pm3r_drive *d, pm3r_drive_fault fault, int core_status, int32_t detail)
{
    struct pm3r_can_fault_1_t ft;
    memset(&ft, 0, sizeof ft);
    ft.fault = (uint8_t)fault;
    ft.core_status = (int8_t)core_status;
    ft.state_before = (uint8_t)d->state;
    ft.seq = d->knot_count > 0u ? pm3r_drive_knot_newest(d)->seq : 0u;
    ft.time_us = d->now_us;
    ft.detail = detail;
    ft.param_id = d->param.id;
    ft.peer_param_id = fault == PM3R_DRIVE_FAULT_PARAMS ? d->param.fault_peer_id : 0u;

    d->state = PM3R_DRIVE_FAULT;
    d->fault = fault;
    d->core_status = (int8_t)core_status;
    pm3r_drive_clear_stream(d);
    pm3r_drive_servo_rest(d, 1u, 1u);
    pm3r_drive_last_rest(d);
    pm3r_drive_servo_write(d);
    pm3r_drive_loop_hold(d);

    uint8_t buf[PM3R_CAN_FAULT_1_LENGTH];
    (void)pm3r_can_fault_1_pack(buf, &ft, sizeof buf);
    pm3r_drive_send(d, PM3R_DRIVE_ID_FAULT, buf, (uint8_t)sizeof buf);
}

int pm3r_drive_peer_fault(pm3r_drive *d, unsigned node)
{
    if (node == 0u || (d->state != PM3R_DRIVE_IDLE && d->state != PM3R_DRIVE_ENABLED)) {
        return 0;
    }
    pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_PEER, 0, (int32_t)node);
    return 1;
}

int pm3r_drive_power_fault(pm3r_drive *d)
{
    if (d->state != PM3R_DRIVE_IDLE && d->state != PM3R_DRIVE_ENABLED) {
        return 0;
    }
    const int32_t code = d->port.axis.fault(d->port.axis.context);
    if (code == 0) {
        return 0;
    }
    pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_POWER_STAGE, 0, code);
    return 1;
}

/* The end of a command that moves the drive to a resting state: the servo output at rest
 * (active, hold as pm3r_drive_servo_rest) sent to the port, and the command taken. */
static pm3r_drive_result pm3r_drive_rest_taken(pm3r_drive *d, uint8_t active, uint8_t hold)
{
    pm3r_drive_servo_rest(d, active, hold);
    pm3r_drive_servo_write(d);
    return PM3R_DRIVE_RESULT_OK;
}

pm3r_drive_result pm3r_drive_answer(pm3r_drive *d, const struct pm3r_can_command_1_t *c)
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
                pm3r_drive_raise_fault(d, PM3R_DRIVE_FAULT_PARAMS, 0, (int32_t)peer);
                break;
            }
        }
        if (pm3r_drive_power_fault(d)) {
            break; /* no motor to enable */
        }
        d->state = PM3R_DRIVE_ENABLED;
        pm3r_drive_clear_stream(d);
        d->flag_seq_gap = 0u;
        d->flag_underrun = 0u;
        d->enabled_at_us = d->now_us;
        d->loop_armed = 0u;
        d->loop_tracking = 0u;
        return pm3r_drive_rest_taken(d, 1u, 1u);
    case PM3R_DRIVE_CMD_DISABLE:
        if (d->state != PM3R_DRIVE_ENABLED) {
            break;
        }
        d->state = PM3R_DRIVE_IDLE;
        pm3r_drive_clear_stream(d);
        pm3r_drive_last_rest(d);
        return pm3r_drive_rest_taken(d, 0u, 0u);
    case PM3R_DRIVE_CMD_CLEAR_FAULT:
        if (d->state != PM3R_DRIVE_FAULT ||
            pm3r_peer_blocks_clear(&d->peers, d->fault == PM3R_DRIVE_FAULT_PEER) != 0u) {
            break;
        }
        d->state = PM3R_DRIVE_IDLE;
        d->fault = PM3R_DRIVE_FAULT_NONE;
        d->core_status = 0;
        return pm3r_drive_rest_taken(d, 0u, 0u);
    case PM3R_DRIVE_CMD_SET_MODE:
        if (d->state != PM3R_DRIVE_IDLE) {
            break;
        }
        {
            /* Wire -> us (watchdog 1 ms, lead 4 ms a step): watchdog 0 keeps the one in force; the lead is taken as sent. */
            const uint32_t watchdog_us = c->watchdog_ms != 0u ? (uint32_t)c->watchdog_ms * 1000u
                                                              : d->config.watchdog_us;
            const uint32_t lead_us = (uint32_t)c->lead_ms * PM3R_DRIVE_LEAD_LSB_US;
            if (!pm3r_drive_timing_ok(watchdog_us, lead_us, d->config.cycle_period_us)) {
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
        if (pm3r_drive_closed_loop(d)) {
            pm3r_drive_loop_set_ff(d);
        }
        return PM3R_DRIVE_RESULT_OK;
    }
    pm3r_drive_count(&d->cnt.refused);
    return PM3R_DRIVE_RESULT_REFUSED_STATE;
}

