/* fake_port.c: the fake port of the drive's unit tests (fake_port.h). */
#include "fake_port.h"

#include <math.h>
#include <string.h>

#include "pm3r_can.h"
#include "pm3r_wire.h"

static int fake_send(void *context, const pm3r_can_frame *frame)
{
    fake_port *f = context;
    const size_t n = f->sends++;
    if (n >= f->fail_send_from && n < f->fail_send_from + f->fail_send_count) {
        return f->fail_send_code;
    }
    if (f->tx_count >= FAKE_PORT_TX_MAX) {
        ++f->tx_overflow;
        return PM3R_PORT_ERR_AGAIN;
    }
    f->tx[f->tx_count++] = *frame;
    return 0;
}

static int fake_recv(void *context, pm3r_can_frame *frame)
{
    fake_port *f = context;
    if (f->recv_error_pending) {
        f->recv_error_pending = 0;
        return PM3R_PORT_ERR_IO;
    }
    if (f->rx_count == 0u) {
        return 0;
    }
    *frame = f->rx[f->rx_head];
    f->rx_head = (f->rx_head + 1u) % FAKE_PORT_RX_MAX;
    --f->rx_count;
    return 1;
}

static uint32_t fake_clock(void *context)
{
    fake_port *f = context;
    const uint32_t now = f->clock_ns;
    f->clock_ns += f->clock_step_ns;
    return now;
}

static void fake_servo(void *context, const pm3r_servo_cmd *cmd)
{
    fake_port *f = context;
    f->servo = *cmd;
    ++f->servo_writes;
}

static int32_t fake_encoder_count(fake_port *f)
{
    if (f->enc_count > 0u) {
        const int32_t c = f->enc_queue[f->enc_head];
        f->enc_head = (f->enc_head + 1u) % FAKE_PORT_ENC_MAX;
        --f->enc_count;
        return c;
    }
    if (f->plant_inertia > 0.0) {
        const double c = nearbyint(f->plant_theta * (double)f->plant_cpr / (2.0 * 3.14159265358979323846));
        return (int32_t)(int64_t)c;
    }
    return f->encoder_count;
}

static int fake_encoder(void *context, int32_t *count)
{
    fake_port *f = context;
    ++f->encoder_reads;
    if (f->encoder_silent) {
        return f->encoder_error < 0 ? f->encoder_error : 0;
    }
    *count = fake_encoder_count(f);
    if (f->encoder_logged < FAKE_PORT_TORQUE_MAX) {
        f->encoder_log[f->encoder_logged] = *count;
    }
    ++f->encoder_logged;
    return 1;
}

static void fake_torque(void *context, int32_t tau_raw, uint8_t flags)
{
    fake_port *f = context;
    if (f->torque_writes < FAKE_PORT_TORQUE_MAX) {
        f->torque_raw[f->torque_writes] = tau_raw;
        f->torque_flags[f->torque_writes] = flags;
    }
    ++f->torque_writes;
    if (f->plant_inertia > 0.0) {
        /* Exact for a held torque: theta'' constant over the cycle. */
        const double tau = (flags & PM3R_TORQUE_ACTIVE ? ldexp((double)tau_raw, -PM3R_TORQUE_FB) : 0.0) +
                           f->plant_load;
        const double a = tau / f->plant_inertia, h = f->plant_period;
        f->plant_theta += f->plant_omega * h + 0.5 * a * h * h;
        f->plant_omega += a * h;
    }
}

static int32_t fake_power_fault(void *context)
{
    fake_port *f = context;
    ++f->power_reads;
    return f->power_fault;
}

void fake_port_plant(fake_port *f, double inertia, double period, uint32_t cpr, double theta0)
{
    f->plant_inertia = inertia;
    f->plant_period = period;
    f->plant_cpr = cpr;
    f->plant_theta = theta0;
    f->plant_omega = 0.0;
    f->plant_load = 0.0;
}

int fake_port_encoder_push(fake_port *f, int32_t count)
{
    if (f->enc_count >= FAKE_PORT_ENC_MAX) {
        return -1;
    }
    f->enc_queue[(f->enc_head + f->enc_count) % FAKE_PORT_ENC_MAX] = count;
    ++f->enc_count;
    return 0;
}

double fake_port_torque(const fake_port *f, size_t index)
{
    if (index >= f->torque_writes || index >= FAKE_PORT_TORQUE_MAX) {
        return 0.0;
    }
    return ldexp((double)f->torque_raw[index], -PM3R_TORQUE_FB);
}

void fake_port_init(fake_port *f, pm3r_port *port)
{
    memset(f, 0, sizeof *f);
    f->fail_send_code = PM3R_PORT_ERR_AGAIN;
    f->clock_step_ns = 1000u;
    *port = (pm3r_port){
        .bus = {.context = f, .send = fake_send, .recv = fake_recv},
        .clock = {.context = f, .ns = fake_clock},
        .axis = {.context = f, .servo_write = fake_servo, .fault = fake_power_fault, .encoder_read = fake_encoder,
                 .torque_write = fake_torque},
        .store = {.context = NULL, .write = NULL},
    };
}

void fake_port_alone(fake_port *f, pm3r_port *port, pm3r_drive_config *config)
{
    fake_port_init(f, port);
    pm3r_drive_config_alone(config);
}

int fake_port_inject(fake_port *f, const pm3r_can_frame *frame)
{
    if (f->rx_count >= FAKE_PORT_RX_MAX) {
        return -1;
    }
    f->rx[(f->rx_head + f->rx_count) % FAKE_PORT_RX_MAX] = *frame;
    ++f->rx_count;
    return 0;
}

void fake_port_clear_tx(fake_port *f)
{
    f->tx_count = 0u;
}

size_t fake_port_count_id(const fake_port *f, uint32_t id)
{
    size_t n = 0u;
    for (size_t i = 0; i < f->tx_count; ++i) {
        n += f->tx[i].id == id;
    }
    return n;
}

const pm3r_can_frame *fake_port_find_id(const fake_port *f, uint32_t id, size_t index)
{
    for (size_t i = 0; i < f->tx_count; ++i) {
        if (f->tx[i].id == id && index-- == 0u) {
            return &f->tx[i];
        }
    }
    return NULL;
}

static const pm3r_can_frame *sent(const fake_port *f, uint32_t id, size_t index)
{
    const size_t n = fake_port_count_id(f, id);
    return index == FAKE_LAST ? (n > 0u ? fake_port_find_id(f, id, n - 1u) : NULL) : fake_port_find_id(f, id, index);
}

/* One decoder per message the tests read back; node 1's layout serves every node. */
#define FAKE_PORT_DECODER(name, message)                                                          \
    int fake_port_##name(const fake_port *f, uint32_t id, size_t index, struct message##_t *out) \
    {                                                                                             \
        const pm3r_can_frame *fr = sent(f, id, index);                                            \
        return fr != NULL && message##_unpack(out, fr->data, fr->len) == 0 ? 0 : -1;             \
    }
FAKE_PORT_DECODER(status, pm3r_can_status_1)
FAKE_PORT_DECODER(fault, pm3r_can_fault_1)
FAKE_PORT_DECODER(heartbeat, pm3r_can_heartbeat_1)

void fake_coning(double t, double v[4][3])
{
    const double a = 0.15, w = 2.0 * 3.14159265358979323846;
    const double sn = sin(w * t), cs = cos(w * t);
    const double r[4][3] = {{a * sn, a * cs, 0.0},
                            {a * w * cs, -a * w * sn, 0.0},
                            {-a * w * w * sn, -a * w * w * cs, 0.0},
                            {-a * w * w * w * cs, a * w * w * w * sn, 0.0}};
    memcpy(v, r, sizeof r);
}

int fake_to_raw(double x, int fb, int32_t *out)
{
    const double y = nearbyint(ldexp(x, fb));
    if (!(y >= -2147483648.0 && y <= 2147483647.0)) {
        return -1;
    }
    *out = (int32_t)y;
    return 0;
}

void fake_fd_frame(pm3r_can_frame *f, uint32_t id, const uint8_t *data, uint8_t len)
{
    memset(f, 0, sizeof *f);
    f->id = id;
    f->len = len;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    memcpy(f->data, data, len);
}

void fake_setpoint_raw(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, const int32_t raw[4][3])
{
    const struct pm3r_can_setpoint_t s = {
        .seq = seq, .time_us = t_us,
        .phi_x = raw[0][0], .phi_y = raw[0][1], .phi_z = raw[0][2],
        .dphi_x = raw[1][0], .dphi_y = raw[1][1], .dphi_z = raw[1][2],
        .ddphi_x = raw[2][0], .ddphi_y = raw[2][1], .ddphi_z = raw[2][2],
        .dddphi_x = raw[3][0], .dddphi_y = raw[3][1], .dddphi_z = raw[3][2],
    };
    uint8_t buf[PM3R_CAN_SETPOINT_LENGTH];
    (void)pm3r_can_setpoint_pack(buf, &s, sizeof buf);
    fake_fd_frame(f, PM3R_CAN_SETPOINT_FRAME_ID, buf, (uint8_t)sizeof buf);
}

void fake_setpoint_compact_raw(pm3r_can_frame *f, unsigned seq, uint32_t t_us, const int32_t raw[3][3])
{
    const struct pm3r_can_setpoint_compact_t s = {
        .seq = (uint8_t)(seq & 0xFFu), .time_us = (uint16_t)(t_us & 0xFFFFu),
        .phi_x = raw[0][0], .phi_y = raw[0][1], .phi_z = raw[0][2],
        .dphi_x = (int16_t)raw[1][0], .dphi_y = (int16_t)raw[1][1], .dphi_z = (int16_t)raw[1][2],
        .ddphi_x = (int16_t)raw[2][0], .ddphi_y = (int16_t)raw[2][1], .ddphi_z = (int16_t)raw[2][2],
    };
    uint8_t buf[PM3R_CAN_SETPOINT_COMPACT_LENGTH];
    (void)pm3r_can_setpoint_compact_pack(buf, &s, sizeof buf);
    fake_fd_frame(f, PM3R_CAN_SETPOINT_COMPACT_FRAME_ID, buf, (uint8_t)sizeof buf);
}

int fake_setpoint(pm3r_can_frame *f, uint16_t seq, uint32_t t_us, const double phi[3],
                  const double dphi[3], const double ddphi[3], const double dddphi[3])
{
    static const int fb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI,
                              PM3R_WIRE_FB_DDDPHI};
    const double *v[4] = {phi, dphi, ddphi, dddphi};
    int32_t raw[4][3];
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            if (fake_to_raw(v[q][i], fb[q], &raw[q][i]) != 0) {
                return -1;
            }
        }
    }
    fake_setpoint_raw(f, seq, t_us, raw);
    return 0;
}

void fake_command(pm3r_can_frame *f, unsigned node, unsigned command, unsigned output_mode,
                  unsigned decomp_stream, unsigned token)
{
    const struct pm3r_can_command_1_t c = {
        .command = (uint8_t)command, .output_mode = (uint8_t)output_mode,
        .decomp_stream = (uint8_t)decomp_stream, .token = (uint8_t)token,
    };
    uint8_t buf[PM3R_CAN_COMMAND_1_LENGTH];
    (void)pm3r_can_command_1_pack(buf, &c, sizeof buf);
    fake_fd_frame(f, PM3R_CAN_COMMAND_1_FRAME_ID - 1u + node, buf, (uint8_t)sizeof buf);
}

void fake_wrench_raw(pm3r_can_frame *f, const int32_t raw[9])
{
    const struct pm3r_can_wrench_t w = {
        .force_x = raw[0], .force_y = raw[1], .force_z = raw[2],
        .point_x = raw[3], .point_y = raw[4], .point_z = raw[5],
        .moment_x = raw[6], .moment_y = raw[7], .moment_z = raw[8],
    };
    uint8_t buf[PM3R_CAN_WRENCH_LENGTH];
    (void)pm3r_can_wrench_pack(buf, &w, sizeof buf);
    fake_fd_frame(f, PM3R_CAN_WRENCH_FRAME_ID, buf, (uint8_t)sizeof buf);
}

int fake_wrench(pm3r_can_frame *f, const double force[3], const double point[3],
                const double moment[3])
{
    int32_t r[9];
    for (int i = 0; i < 3; ++i) {
        if (fake_to_raw(force[i], PM3R_WIRE_FB_FORCE, &r[i]) != 0 ||
            fake_to_raw(point[i], PM3R_WIRE_FB_POINT, &r[3 + i]) != 0 ||
            fake_to_raw(moment[i], PM3R_WIRE_FB_MOMENT, &r[6 + i]) != 0) {
            return -1;
        }
    }
    fake_wrench_raw(f, r);
    return 0;
}

int fake_drive_init(pm3r_drive *d, fake_port *f, unsigned node, pm3r_drive_variant variant,
                    pm3r_drive_timing timing)
{
    pm3r_port port;
    pm3r_drive_config config;
    fake_port_alone(f, &port, &config);
    config.node = (uint8_t)node;
    config.variant = variant;
    config.timing = timing;
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    if (e == NULL) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    const int rc = pm3r_drive_init(d, &config, &e->machine, &port);
    if (rc != PM3R_DRIVE_OK) {
        return rc;
    }
    return pm3r_drive_start(d);
}

void fake_send_frame(pm3r_drive *d, fake_port *f, const pm3r_can_frame *frame)
{
    (void)fake_port_inject(f, frame);
    (void)pm3r_drive_poll(d);
    (void)pm3r_param_work(d); /* as a port's main loop, outside the control cycle */
}

void fake_send_command(pm3r_drive *d, fake_port *f, unsigned command, unsigned token)
{
    pm3r_can_frame frame;
    fake_command(&frame, d->config.node, command, 0u, 0u, token);
    fake_send_frame(d, f, &frame);
}

int fake_group_init(fake_group *g, pm3r_drive_variant variant, pm3r_drive_timing timing,
                    unsigned peer_timeout_periods)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    if (e == NULL) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    for (unsigned n = 0; n < 3u; ++n) {
        pm3r_port port;
        fake_port_init(&g->port[n], &port);
        pm3r_drive_config config;
        pm3r_drive_config_default(&config);
        config.node = (uint8_t)(n + 1u);
        config.variant = variant;
        config.timing = timing;
        config.peer_timeout_periods = (uint8_t)peer_timeout_periods;
        int rc = pm3r_drive_init(&g->drive[n], &config, &e->machine, &port);
        if (rc != PM3R_DRIVE_OK) {
            return rc;
        }
        g->routed[n] = 0u;
        g->alive[n] = 1;
    }
    /* All three are listening before any boots, as the bridge has them. */
    for (unsigned n = 0; n < 3u; ++n) {
        const int rc = pm3r_drive_start(&g->drive[n]);
        if (rc != PM3R_DRIVE_OK) {
            return rc;
        }
    }
    fake_group_settle(g);
    return 0;
}

/* Queues port n's new frames to the other live drives; returns how many it moved. */
static size_t route(fake_group *g, unsigned n)
{
    size_t moved = 0u;
    for (; g->routed[n] < g->port[n].tx_count; ++g->routed[n]) {
        for (unsigned m = 0; m < 3u; ++m) {
            if (m != n && g->alive[m]) {
                (void)fake_port_inject(&g->port[m], &g->port[n].tx[g->routed[n]]);
            }
        }
        ++moved;
    }
    return moved;
}

void fake_group_settle(fake_group *g)
{
    /* Each round lets every drive take its queue and delivers what it said; a quiet bus (or
     * 16 rounds: a chain of answers is at most a few frames deep) ends it. */
    for (int round = 0; round < 16; ++round) {
        size_t moved = 0u;
        for (unsigned n = 0; n < 3u; ++n) {
            if (!g->alive[n]) {
                g->routed[n] = g->port[n].tx_count;
                continue;
            }
            (void)pm3r_drive_poll(&g->drive[n]);
            (void)pm3r_param_work(&g->drive[n]);
            moved += route(g, n);
        }
        if (moved == 0u) {
            return;
        }
    }
}

void fake_group_send(fake_group *g, const pm3r_can_frame *frame)
{
    for (unsigned n = 0; n < 3u; ++n) {
        if (g->alive[n]) {
            (void)fake_port_inject(&g->port[n], frame);
        }
    }
    fake_group_settle(g);
}

void fake_group_command(fake_group *g, unsigned node, unsigned command, unsigned token)
{
    pm3r_can_frame frame;
    fake_command(&frame, node, command, 0u, 0u, token);
    fake_group_send(g, &frame);
}

void fake_group_tick(fake_group *g)
{
    for (unsigned n = 0; n < 3u; ++n) {
        if (g->alive[n]) {
            (void)pm3r_drive_poll(&g->drive[n]);
            (void)pm3r_drive_tick(&g->drive[n]);
            (void)route(g, n);
        }
    }
    fake_group_settle(g);
}

void fake_group_clear_tx(fake_group *g)
{
    for (unsigned n = 0; n < 3u; ++n) {
        fake_port_clear_tx(&g->port[n]);
        g->routed[n] = 0u;
    }
}
