/* pm3r_drive.c: the drive application's init (pm3r_drive.h): the configuration's defaults
 * and checks, the machine's parts (core, servo, rad/m, wire limits) made before anything of a
 * drive is touched, start, and the error texts. The other roles have their own files
 * (pm3r_drive_internal.h lists them). */
#include "pm3r/pm3r_drive.h"

#include <math.h>
#include <string.h>

#include "pm3r/pm3r_param.h"
#include "pm3r_drive_internal.h"
#include "pm3r_wire.h"

#define TWO_PI 6.283185307179586

/* A peer's Compact answers a setpoint up to the buffer's depth behind the newest: the peer
 * watch must remember more setpoints than the drive buffers (and the ring stays a mask). */
_Static_assert(PM3R_PEER_RECENT > PM3R_DRIVE_KNOTS, "the peer watch remembers too few setpoints");
_Static_assert((PM3R_DRIVE_KNOTS & (PM3R_DRIVE_KNOTS - 1u)) == 0u, "PM3R_DRIVE_KNOTS a power of two");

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
           pm3r_drive_timing_ok(c->watchdog_us, c->lead_us, c->cycle_period_us) &&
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
pm3r_drive_err pm3r_drive_prepare_machine(const pm3r_drive_config *config, const pm3r_machine *machine,
                                          pm3r_drive_machine_parts *p)
{
    const unsigned axis = (unsigned)config->node - 1u;
    const double lead = machine->chain[axis].lead;
    if (!(lead > 0.0) || !(TWO_PI / lead < 1e30)) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    if (!pm3r_drive_variant_built(config->variant)) {
        return PM3R_DRIVE_ERR_VARIANT;
    }
    memset(p, 0, sizeof *p);
    pm3r_servo_params sp;
    if (config->closed_loop) {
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
    }
    return (pm3r_drive_err)PM3R_DRIVE_VARIANT(config->variant == PM3R_DRIVE_Q31, pm3r_drive_parts_make, machine, lead,
                              config->closed_loop ? &sp : NULL, p);
}

/* Puts the prepared parts and the machine's wire limits in force (d->config the one they were
 * prepared with). */
static void put_machine(pm3r_drive *d, const pm3r_machine *machine, const pm3r_drive_machine_parts *p)
{
    d->core = p->core;
    d->rad_per_m = p->rad_per_m;
    d->rad_per_m_q = p->rad_per_m_q;
    d->rad_per_m_fb = p->rad_per_m_fb;
    if (d->config.closed_loop) {
        d->loop = p->loop;
        pm3r_drive_loop_set_ff(d);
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

pm3r_drive_err pm3r_drive_init(pm3r_drive *d, const pm3r_drive_config *config, const pm3r_machine *machine,
                               const pm3r_port *port)
{
    if (d == NULL || config == NULL || machine == NULL || port == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    if (port->bus.send == NULL || port->bus.recv == NULL || port->axis.servo_write == NULL ||
        port->axis.fault == NULL ||
        (config->closed_loop && (port->axis.encoder_read == NULL || port->axis.torque_write == NULL))) {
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
    const pm3r_drive_err rc = pm3r_drive_prepare_machine(config, machine, &parts);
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

pm3r_drive_err pm3r_drive_start(pm3r_drive *d)
{
    if (d == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    if (d->state != PM3R_DRIVE_BOOT) {
        return PM3R_DRIVE_ERR_STATE;
    }
    d->state = PM3R_DRIVE_IDLE;
    pm3r_drive_servo_rest(d, 0u, 0u);
    pm3r_drive_servo_write(d);
    pm3r_drive_send_heartbeat(d);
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
    case PM3R_DRIVE_ERR_PORT: return "the port lacks a required function (bus send or recv, axis servo_write or fault; closed loop: encoder_read, torque_write)";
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
    pm3r_drive_send_heartbeat(d);
}
