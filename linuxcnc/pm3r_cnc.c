/* pm3r_cnc.c: the controller side of the pm3r drives' bus (pm3r_cnc.h). Every frame is packed
 * and unpacked by the C generated from firmware/protocol/pm3r.dbc (pm3r_can.h). */
#include "pm3r_cnc.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "pm3r_can.h"

static const double kDegPerRad = 57.295779513082320876798154814105;
/* The drives answer at once; the heartbeat comes every 100 ms of drive time: a drive that is
 * not streaming and sends nothing for ten of them is gone (pm3r-drive's own peer rule). */
#define IDLE_SILENT_US 1000000u

static double clampd(double x, double lim)
{
    return x > lim ? lim : (x < -lim ? -lim : x);
}

int pm3r_cnc_init(pm3r_cnc *c, const pm3r_machine *m, const pm3r_cnc_config *cfg, char *err,
                  size_t err_len)
{
    if (cfg->profile != PM3R_CNC_FULL && cfg->profile != PM3R_CNC_COMPACT) {
        snprintf(err, err_len, "profile %d: expected full or compact", (int)cfg->profile);
        return -1;
    }
    /* the wire: time_us in whole us; the compact frame's 16-bit time steps 1..32767 us */
    if (cfg->period_us == 0u || cfg->period_us > 1000000u ||
        (cfg->profile == PM3R_CNC_COMPACT && cfg->period_us > 32767u)) {
        snprintf(err, err_len,
                 "servo period %u us: the %s setpoint carries steps of 1 to %u us", cfg->period_us,
                 cfg->profile == PM3R_CNC_COMPACT ? "compact" : "full",
                 cfg->profile == PM3R_CNC_COMPACT ? 32767u : 1000000u);
        return -1;
    }
    if (cfg->lead_ms < 4u || cfg->lead_ms > PM3R_DRIVE_LEAD_MAX_US / 1000u || cfg->lead_ms % 4u != 0u) {
        snprintf(err, err_len, "lead %u ms: the Command frame carries 4 to 1020 ms in steps of 4",
                 cfg->lead_ms);
        return -1;
    }
    if (cfg->watchdog_ms < 1u || cfg->watchdog_ms > 10000u) {
        snprintf(err, err_len, "watchdog %u ms: the Command frame carries 1 to 10000 ms",
                 cfg->watchdog_ms);
        return -1;
    }
    if ((uint64_t)cfg->lead_ms * 1000u > (uint64_t)(PM3R_DRIVE_KNOTS - 2u) * cfg->period_us) {
        snprintf(err, err_len,
                 "servo period %u us: the drives buffer %u setpoints, so the lead of %u ms can be "
                 "at most %u periods",
                 cfg->period_us, PM3R_DRIVE_KNOTS, cfg->lead_ms, PM3R_DRIVE_KNOTS - 2u);
        return -1;
    }
    pm3r_params_f32 p;
    if (pm3r_machine_to_f32(m, &p) != PM3R_DRIVE_OK || pm3r_init_f32(&c->S, &p) != PM3R_OK) {
        snprintf(err, err_len, "the machine is refused by the float core's checks (pm3r_init_f32)");
        return -1;
    }
    memset(c->drive, 0, sizeof c->drive);
    c->cfg = *cfg;
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        c->rad_per_m[i] = 2.0 * 3.14159265358979323846 / m->chain[i].lead;
    }
    c->phi_max = m->limits.phi_max;
    c->dddphi_max = m->limits.dddphi_max;
    c->now_us = 0u;
    c->enabled = 0;
    c->streaming = 0;
    c->enable_us = 0u;
    c->stream_us = 0u;
    memset(c->p, 0, sizeof c->p);
    c->history = 0;
    memset(c->ddphi_prev, 0, sizeof c->ddphi_prev);
    c->seq = 0u;
    c->t_us = 0u;
    c->ff = -1;
    c->token = 0u;
    memset(c->phi_fb, 0, sizeof c->phi_fb);
    c->fb_valid = 0;
    c->fb_status = PM3R_FK_OK;
    c->cnt_rx = c->cnt_rx_bad = c->cnt_tx = c->cnt_setpoints = 0u;
    return 0;
}

/* The node 1..3 of a per-node frame at base + node, else 0. */
static int node_of(uint32_t id, uint32_t base)
{
    return id > base && id <= base + PM3R_CNC_NODES ? (int)(id - base) : 0;
}

/* Compact theta_cmd: the value with these 24 bits (16 rad wrap) nearest to the previous one. */
static double unwrap16(double prev, double wrapped)
{
    const double span = 16.0;
    return wrapped + span * floor((prev - wrapped) / span + 0.5);
}

void pm3r_cnc_rx(pm3r_cnc *c, const pm3r_can_frame *f)
{
    int n;
    /* frames are taken at the start of the coming period: they count at its time */
    const uint64_t now_us = c->now_us + c->cfg.period_us;
    ++c->cnt_rx;
    if ((n = node_of(f->id, PM3R_DRIVE_ID_STATUS)) != 0 && f->len == PM3R_CAN_STATUS_1_LENGTH) {
        struct pm3r_can_status_1_t s;
        if (pm3r_can_status_1_unpack(&s, f->data, f->len) != 0) {
            ++c->cnt_rx_bad;
            return;
        }
        pm3r_cnc_drive *d = &c->drive[n - 1];
        d->state = s.state;
        d->fault = s.fault;
        d->theta_cmd = pm3r_can_status_1_theta_cmd_decode(s.theta_cmd);
        d->compact_anchor = 1;
        if (!d->have_servo) {
            d->theta_meas = d->theta_cmd;
            d->tau_ff = pm3r_can_status_1_tau_decode(s.tau);
        }
        d->heard = 1;
        d->heard_us = d->status_us = now_us;
    } else if ((n = node_of(f->id, PM3R_DRIVE_ID_SERVO)) != 0 && f->len == PM3R_CAN_SERVO_1_LENGTH) {
        struct pm3r_can_servo_1_t s;
        if (pm3r_can_servo_1_unpack(&s, f->data, f->len) != 0) {
            ++c->cnt_rx_bad;
            return;
        }
        pm3r_cnc_drive *d = &c->drive[n - 1];
        d->have_servo = 1;
        d->theta_meas = pm3r_can_servo_1_theta_meas_decode(s.theta_meas);
        d->following_error = pm3r_can_servo_1_following_error_decode(s.following_error);
        d->tau_ff = pm3r_can_servo_1_tau_ff_decode(s.tau_ff);
        d->heard = 1;
        d->heard_us = now_us;
    } else if ((n = node_of(f->id, PM3R_DRIVE_ID_COMPACT)) != 0 &&
               f->len == PM3R_CAN_COMPACT_1_LENGTH) {
        struct pm3r_can_compact_1_t s;
        if (pm3r_can_compact_1_unpack(&s, f->data, f->len) != 0) {
            ++c->cnt_rx_bad;
            return;
        }
        pm3r_cnc_drive *d = &c->drive[n - 1];
        d->state = s.state;
        d->fault = s.fault;
        const double w = pm3r_can_compact_1_theta_cmd_decode(s.theta_cmd);
        /* anchored on a full Status or on the commanded angle (pm3r_cnc_period) */
        d->theta_cmd = d->compact_anchor ? unwrap16(d->theta_cmd, w) : w;
        d->compact_anchor = 1;
        d->following_error = pm3r_can_compact_1_following_error_decode(s.following_error);
        d->theta_meas = d->theta_cmd - d->following_error;
        d->tau_ff = pm3r_can_compact_1_tau_decode(s.tau);
        d->heard = 1;
        d->heard_us = d->status_us = now_us;
    } else if ((n = node_of(f->id, PM3R_DRIVE_ID_HEARTBEAT)) != 0 &&
               f->len == PM3R_CAN_HEARTBEAT_1_LENGTH) {
        struct pm3r_can_heartbeat_1_t h;
        if (pm3r_can_heartbeat_1_unpack(&h, f->data, f->len) != 0) {
            ++c->cnt_rx_bad;
            return;
        }
        pm3r_cnc_drive *d = &c->drive[n - 1];
        d->state = h.state;
        d->fault = h.fault;
        d->heard = 1;
        d->heard_us = now_us;
    } else if ((n = node_of(f->id, PM3R_DRIVE_ID_FAULT)) != 0 && f->len == PM3R_CAN_FAULT_1_LENGTH) {
        struct pm3r_can_fault_1_t ft;
        if (pm3r_can_fault_1_unpack(&ft, f->data, f->len) != 0) {
            ++c->cnt_rx_bad;
            return;
        }
        pm3r_cnc_drive *d = &c->drive[n - 1];
        d->state = PM3R_DRIVE_FAULT;
        d->fault = ft.fault;
        d->heard = 1;
        d->heard_us = now_us;
    }
    /* anything else on the bus (the setpoints' echo, Decomp, other nodes) is not the
     * controller's business */
}

static void command(pm3r_cnc *c, int node, unsigned cmd, int ff, pm3r_can_frame *f)
{
    struct pm3r_can_command_1_t m;
    memset(&m, 0, sizeof m);
    m.command = (uint8_t)cmd;
    m.output_mode = (uint8_t)PM3R_DRIVE_MODE_FEEDFORWARD;
    m.token = ++c->token;
    if (cmd == PM3R_DRIVE_CMD_SET_MODE) {
        m.profile = (uint8_t)(c->cfg.profile == PM3R_CNC_COMPACT ? PM3R_DRIVE_PROFILE_COMPACT
                                                                 : PM3R_DRIVE_PROFILE_VERIFICATION);
        m.watchdog_ms = (uint16_t)c->cfg.watchdog_ms;
        m.lead_ms = pm3r_can_command_1_lead_ms_encode((double)c->cfg.lead_ms);
    }
    if (cmd == PM3R_DRIVE_CMD_SET_FF) {
        m.ff_torque = (uint8_t)(ff != 0);
        m.ff_friction = (uint8_t)(ff != 0);
    }
    memset(f, 0, sizeof *f);
    f->id = PM3R_DRIVE_ID_COMMAND + (uint32_t)node;
    f->len = PM3R_CAN_COMMAND_1_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD;
    (void)pm3r_can_command_1_pack(f->data, &m, sizeof f->data);
}

/* The setpoint of time t_{k-1} from the last three position commands (rad). */
static void setpoint_frame(pm3r_cnc *c, pm3r_can_frame *f)
{
    const double T = (double)c->cfg.period_us * 1e-6;
    double phi[3], dphi[3], ddphi[3], dddphi[3];
    const pm3r_limits_f32 *L = &c->S.limits;
    for (int k = 0; k < 3; ++k) {
        phi[k] = c->p[1][k];
        dphi[k] = (c->p[0][k] - c->p[2][k]) / (2.0 * T);
        ddphi[k] = (c->p[0][k] - 2.0 * c->p[1][k] + c->p[2][k]) / (T * T);
        dddphi[k] = c->cnt_setpoints == 0u ? 0.0 : (ddphi[k] - c->ddphi_prev[k]) / T;
        /* within the machine's limits, which the drives check; LinuxCNC's own limits (the INI,
         * generated from the same machine file) keep all but dddphi well inside */
        phi[k] = clampd(phi[k], (double)L->phi_max);
        dphi[k] = clampd(dphi[k], (double)L->dphi_max);
        ddphi[k] = clampd(ddphi[k], (double)L->ddphi_max);
        dddphi[k] = clampd(dddphi[k], (double)L->dddphi_max);
        c->ddphi_prev[k] = ddphi[k];
    }
    memset(f, 0, sizeof *f);
    f->flags = PM3R_CAN_FLAG_FD;
    if (c->cfg.profile == PM3R_CNC_COMPACT) {
        struct pm3r_can_setpoint_compact_t s;
        s.seq = (uint8_t)(c->seq & 0xFFu);
        s.time_us = (uint16_t)(c->t_us & 0xFFFFu);
        s.phi_x = pm3r_can_setpoint_compact_phi_x_encode(phi[0]);
        s.phi_y = pm3r_can_setpoint_compact_phi_y_encode(phi[1]);
        s.phi_z = pm3r_can_setpoint_compact_phi_z_encode(phi[2]);
        s.dphi_x = pm3r_can_setpoint_compact_dphi_x_encode(dphi[0]);
        s.dphi_y = pm3r_can_setpoint_compact_dphi_y_encode(dphi[1]);
        s.dphi_z = pm3r_can_setpoint_compact_dphi_z_encode(dphi[2]);
        s.ddphi_x = pm3r_can_setpoint_compact_ddphi_x_encode(ddphi[0]);
        s.ddphi_y = pm3r_can_setpoint_compact_ddphi_y_encode(ddphi[1]);
        s.ddphi_z = pm3r_can_setpoint_compact_ddphi_z_encode(ddphi[2]);
        f->id = PM3R_DRIVE_ID_SETPOINT_COMPACT;
        f->len = PM3R_CAN_SETPOINT_COMPACT_LENGTH;
        (void)pm3r_can_setpoint_compact_pack(f->data, &s, sizeof f->data);
    } else {
        struct pm3r_can_setpoint_t s;
        s.seq = (uint16_t)(c->seq & 0xFFFFu);
        s.time_us = (uint32_t)(c->t_us & 0xFFFFFFFFu);
        s.phi_x = pm3r_can_setpoint_phi_x_encode(phi[0]);
        s.phi_y = pm3r_can_setpoint_phi_y_encode(phi[1]);
        s.phi_z = pm3r_can_setpoint_phi_z_encode(phi[2]);
        s.dphi_x = pm3r_can_setpoint_dphi_x_encode(dphi[0]);
        s.dphi_y = pm3r_can_setpoint_dphi_y_encode(dphi[1]);
        s.dphi_z = pm3r_can_setpoint_dphi_z_encode(dphi[2]);
        s.ddphi_x = pm3r_can_setpoint_ddphi_x_encode(ddphi[0]);
        s.ddphi_y = pm3r_can_setpoint_ddphi_y_encode(ddphi[1]);
        s.ddphi_z = pm3r_can_setpoint_ddphi_z_encode(ddphi[2]);
        s.dddphi_x = pm3r_can_setpoint_dddphi_x_encode(dddphi[0]);
        s.dddphi_y = pm3r_can_setpoint_dddphi_y_encode(dddphi[1]);
        s.dddphi_z = pm3r_can_setpoint_dddphi_z_encode(dddphi[2]);
        f->id = PM3R_DRIVE_ID_SETPOINT;
        f->len = PM3R_CAN_SETPOINT_LENGTH;
        (void)pm3r_can_setpoint_pack(f->data, &s, sizeof f->data);
    }
    ++c->seq;
    c->t_us += c->cfg.period_us;
    ++c->cnt_setpoints;
}

static void update_faults(pm3r_cnc *c)
{
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        pm3r_cnc_drive *d = &c->drive[i];
        if (d->why != PM3R_CNC_OK) {
            continue; /* latched until the next enable */
        }
        if (d->heard && d->state == PM3R_DRIVE_FAULT && (!c->enabled || c->streaming)) {
            d->why = PM3R_CNC_DRIVE_FAULT;
        } else if (c->streaming) {
            /* a drive that has not answered the new stream within the enable timeout never
             * started; one that answered and then stops for silent_us has gone silent */
            const uint64_t since = c->now_us - c->stream_us;
            const int answered = d->status_us > c->stream_us;
            if (!answered && since > c->cfg.enable_timeout_us) {
                d->why = PM3R_CNC_NO_ENABLE;
            } else if (answered && c->now_us - d->status_us > c->cfg.silent_us) {
                d->why = PM3R_CNC_SILENT;
            }
        } else if (c->now_us > IDLE_SILENT_US && (!d->heard || c->now_us - d->heard_us > IDLE_SILENT_US)) {
            d->why = PM3R_CNC_SILENT;
        }
    }
}

size_t pm3r_cnc_period(pm3r_cnc *c, const double pos_cmd[3], const int amp_enable[3], int estop,
                       int ff, pm3r_can_frame *tx)
{
    size_t n = 0;
    c->now_us += c->cfg.period_us;
    /* the command history, rad */
    memmove(c->p[1], c->p[0], 2 * sizeof c->p[0]);
    for (int k = 0; k < 3; ++k) {
        c->p[0][k] = pos_cmd[k] / kDegPerRad;
    }
    if (c->history < 3) {
        ++c->history;
    }
    int any_fault = 0;
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        any_fault |= c->drive[i].why != PM3R_CNC_OK;
    }
    const int want = !estop && amp_enable[0] && amp_enable[1] && amp_enable[2];
    if (want && !c->enabled) {
        /* rising edge: clear what is faulted (the drives' own faults first, then the group's
         * PEER faults: a drive in PEER may clear only once no peer is in a fault of its own);
         * the drives' states count again from their answers on */
        for (int pass = 0; pass < 2; ++pass) {
            for (int i = 0; i < PM3R_CNC_NODES; ++i) {
                const pm3r_cnc_drive *d = &c->drive[i];
                const int own = d->fault != PM3R_DRIVE_FAULT_PEER;
                if (d->state == PM3R_DRIVE_FAULT && (pass == 0) == own) {
                    command(c, i + 1, PM3R_DRIVE_CMD_CLEAR_FAULT, 0, &tx[n++]);
                }
            }
        }
        for (int i = 0; i < PM3R_CNC_NODES; ++i) {
            c->drive[i].why = PM3R_CNC_OK;
        }
        c->enabled = 1;
        c->streaming = 0;
        c->enable_us = c->now_us;
        any_fault = 0;
    } else if (!want && c->enabled) {
        /* every drive, whatever its last answer said: one in another state refuses it */
        for (int i = 0; i < PM3R_CNC_NODES; ++i) {
            command(c, i + 1, PM3R_DRIVE_CMD_DISABLE, 0, &tx[n++]);
        }
        c->enabled = 0;
        c->streaming = 0;
    }
    if (c->enabled && !c->streaming && !any_fault) {
        /* start once all three are IDLE (after a clear, each heard again): set the timing and
         * the profile, enable, and the first setpoint right behind, so that the drives'
         * watchdog from ENABLE to the first setpoint is met */
        int idle = 1;
        for (int i = 0; i < PM3R_CNC_NODES; ++i) {
            idle &= c->drive[i].state == PM3R_DRIVE_IDLE && c->drive[i].heard_us > c->enable_us;
        }
        if (c->now_us == c->enable_us + c->cfg.period_us) {
            /* the first period after the edge: drives that were IDLE already count */
            idle = 1;
            for (int i = 0; i < PM3R_CNC_NODES; ++i) {
                idle &= c->drive[i].state == PM3R_DRIVE_IDLE;
            }
        }
        if (idle) {
            for (int i = 0; i < PM3R_CNC_NODES; ++i) {
                command(c, i + 1, PM3R_DRIVE_CMD_SET_MODE, 0, &tx[n++]);
                command(c, i + 1, PM3R_DRIVE_CMD_ENABLE, 0, &tx[n++]);
                c->drive[i].status_us = c->now_us;
                c->drive[i].compact_anchor = 0;
            }
            c->streaming = 1;
            c->stream_us = c->now_us;
            /* a fresh stream: the history is the held position (no jump in dphi or ddphi) */
            for (int k = 0; k < 3; ++k) {
                c->p[1][k] = c->p[2][k] = c->p[0][k];
                c->ddphi_prev[k] = 0.0;
            }
            c->cnt_setpoints = 0u;
            c->ff = -1;
        } else if (c->now_us - c->enable_us > c->cfg.enable_timeout_us) {
            for (int i = 0; i < PM3R_CNC_NODES; ++i) {
                if (c->drive[i].state != PM3R_DRIVE_IDLE) {
                    c->drive[i].why = PM3R_CNC_NO_ENABLE;
                }
            }
        }
    }
    if (c->streaming && (ff != 0) != c->ff) {
        for (int i = 0; i < PM3R_CNC_NODES; ++i) {
            command(c, i + 1, PM3R_DRIVE_CMD_SET_FF, ff, &tx[n++]);
        }
        c->ff = ff != 0;
    }
    update_faults(c);
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        any_fault |= c->drive[i].why != PM3R_CNC_OK; /* a fault found now stops this period */
    }
    if (c->streaming && !any_fault) {
        if (c->cnt_setpoints == 0u) {
            /* anchor a compact stream's 24-bit angles on the commanded ones */
            pm3r_setpoint_f32 sp;
            memset(&sp, 0, sizeof sp);
            for (int k = 0; k < 3; ++k) {
                sp.phi[k] = (float)c->p[1][k];
            }
            pm3r_kin_f32 kin;
            if (pm3r_ik_step_f32(&c->S, &sp, &kin) == PM3R_OK) {
                for (int i = 0; i < PM3R_CNC_NODES; ++i) {
                    if (!c->drive[i].compact_anchor) {
                        c->drive[i].theta_cmd = (double)kin.q[i] * c->rad_per_m[i];
                        c->drive[i].theta_meas = c->drive[i].theta_cmd;
                        c->drive[i].compact_anchor = 1;
                    }
                }
            }
        }
        setpoint_frame(c, &tx[n++]);
    }
    c->cnt_tx += (uint32_t)n;
    return n;
}

int pm3r_cnc_feedback(pm3r_cnc *c, const double pos_cmd[3], double pos_fb[3])
{
    /* measured angles from all three drives since the stream began: before, the feedback is
     * the command (LinuxCNC's following error 0 while the drives start) */
    int have = c->streaming;
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        have &= c->drive[i].status_us > c->stream_us;
    }
    if (!have) {
        for (int k = 0; k < 3; ++k) {
            pos_fb[k] = pos_cmd[k];
        }
        return PM3R_FK_OK;
    }
    float q[3];
    for (int i = 0; i < PM3R_CNC_NODES; ++i) {
        q[i] = (float)(c->drive[i].theta_meas / c->rad_per_m[i]);
    }
    float start[3];
    for (int k = 0; k < 3; ++k) {
        start[k] = c->fb_valid ? c->phi_fb[k] : (float)(pos_cmd[k] / kDegPerRad);
    }
    float phi[3];
    pm3r_status cs;
    const pm3r_fk_status st = pm3r_fk_f32(&c->S, q, start, PM3R_CNC_FK_TOL_M, phi, NULL, &cs);
    c->fb_status = st;
    if (st == PM3R_FK_OK) {
        memcpy(c->phi_fb, phi, sizeof phi);
        c->fb_valid = 1;
    } else {
        for (int i = 0; i < PM3R_CNC_NODES; ++i) {
            if (c->drive[i].why == PM3R_CNC_OK && c->streaming) {
                c->drive[i].why = PM3R_CNC_FEEDBACK;
            }
        }
    }
    for (int k = 0; k < 3; ++k) {
        pos_fb[k] = c->fb_valid ? (double)c->phi_fb[k] * kDegPerRad : pos_cmd[k];
    }
    return st;
}

int pm3r_cnc_amp_fault(const pm3r_cnc *c, int i)
{
    /* raised while enabled only: LinuxCNC latches it, and a raised pin at machine-on would
     * refuse the very enable that clears the drives */
    return i >= 0 && i < PM3R_CNC_NODES && c->enabled && c->drive[i].why != PM3R_CNC_OK;
}
