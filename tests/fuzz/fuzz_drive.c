/* fuzz_drive.c: sequences of CAN frames and control cycles into one drive (pm3r_drive.h), either
 * core variant, either timing mode, through a port of the harness's own that checks every
 * servo write as it happens.
 *
 * Input: a header byte (bit 0 q31, bit 1 real time, bits 2-3 node, bit 4 POSITION mode, bits
 * 5-6 the cycle period, bit 7 the shortest watchdog the config allows), then operations, each
 * an opcode byte and its fields (fuzz_common.h reads zeros past the end):
 *   0 setpoint: flags, dt, 12 values (scaled within the machine's limits, or raw int32)
 *   1 command to this node: command, output mode, decomp stream, token
 *   2 wrench: flags, 9 values (scaled within the limits, or raw)
 *   3 ticks: a count 1..64 (real time; in lockstep a tick must change nothing)
 *   4 raw frame: ID, flags, length, payload (through pm3r_drive_poll, which sees lengths > 64)
 *   5 an own ID with the right length and flags and a raw payload
 *   6 a frame of another node (must change nothing at all)
 * The opcode's bit 3 sends frames through pm3r_drive_poll rather than handle_frame.
 *
 * Invariants, at every servo write: theta, omega and tau finite; no torque and no speed outside
 * ENABLED or in a hold, nor torque in POSITION mode; FAULT holds (active, hold); IDLE is off;
 * theta changes only by a valid step (ENABLED, no hold). After every operation: the state one
 * of IDLE, ENABLED, FAULT, with a fault code exactly in FAULT and the hold in place; counters
 * never decrease; a frame counted as refused, bad or unknown writes nothing to the servo and
 * changes neither the state nor the servo command; setpoints are counted only when ENABLED;
 * frames sent are the node's own, at most 64 bytes (a ParamReply among them: a parameter
 * request queued by a frame is carried out after it, pm3r_param_work). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fake_port.h"
#include "fuzz_common.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"

typedef struct harness {
    const pm3r_drive *d;
    pm3r_servo_cmd prev; /* the last servo write */
    size_t writes, sends;
    pm3r_can_frame rx;   /* the one frame pm3r_drive_poll will receive */
    int rx_pending;
} harness;

static void check_servo(const harness *h, const pm3r_servo_cmd *c)
{
    const pm3r_drive_state s = h->d->state;
    FUZZ_CHECK(isfinite(c->theta) && isfinite(c->omega) && isfinite(c->tau), "theta %g omega %g tau %g",
               (double)c->theta, (double)c->omega, (double)c->tau);
    if (s != PM3R_DRIVE_ENABLED || c->hold) {
        FUZZ_CHECK(c->tau == 0.0f && c->omega == 0.0f, "state %d hold %u: omega %g tau %g", (int)s,
                   c->hold, (double)c->omega, (double)c->tau);
        FUZZ_CHECK(memcmp(&c->theta, &h->prev.theta, sizeof c->theta) == 0,
                   "state %d hold %u: theta moved %g -> %g", (int)s, c->hold, (double)h->prev.theta,
                   (double)c->theta);
    }
    if (h->d->output_mode == PM3R_DRIVE_MODE_POSITION) {
        FUZZ_CHECK(c->tau == 0.0f, "POSITION mode: tau %g", (double)c->tau);
    }
    switch (s) {
    case PM3R_DRIVE_FAULT:
        FUZZ_CHECK(c->active == 1u && c->hold == 1u, "FAULT: active %u hold %u", c->active, c->hold);
        break;
    case PM3R_DRIVE_IDLE:
    case PM3R_DRIVE_BOOT:
        FUZZ_CHECK(c->active == 0u && c->hold == 0u, "state %d: active %u hold %u", (int)s, c->active,
                   c->hold);
        break;
    case PM3R_DRIVE_ENABLED:
        FUZZ_CHECK(c->active == 1u, "ENABLED: active %u", c->active);
        break;
    default:
        FUZZ_CHECK(0, "servo written in state %d", (int)s);
    }
}

static void port_servo(void *context, const pm3r_servo_cmd *cmd)
{
    harness *h = context;
    check_servo(h, cmd);
    h->prev = *cmd;
    ++h->writes;
}

/* The power stage: sound (the harness fuzzes the bus, not the hardware). */
static int32_t port_power(void *context)
{
    (void)context;
    return 0;
}

static int port_send(void *context, const pm3r_can_frame *f)
{
    harness *h = context;
    const uint32_t node = h->d->config.node;
    FUZZ_CHECK(f->len <= PM3R_CAN_MAX_LEN, "sent length %u", f->len);
    FUZZ_CHECK(f->id == PM3R_DRIVE_ID_FAULT + node || f->id == PM3R_DRIVE_ID_STATUS + node ||
                   f->id == PM3R_DRIVE_ID_DECOMP + node || f->id == PM3R_DRIVE_ID_HEARTBEAT + node ||
                   f->id == PM3R_DRIVE_ID_PARAM_REPLY + node,
               "sent ID 0x%x from node %u", (unsigned)f->id, (unsigned)node);
    ++h->sends;
    return 0;
}

static int port_recv(void *context, pm3r_can_frame *f)
{
    harness *h = context;
    if (!h->rx_pending) {
        return 0;
    }
    *f = h->rx;
    h->rx_pending = 0;
    return 1;
}

static uint32_t port_clock(void *context)
{
    (void)context;
    return 0u;
}

/* The state every operation leaves behind. */
static void check_drive(const pm3r_drive *d)
{
    FUZZ_CHECK(d->state == PM3R_DRIVE_IDLE || d->state == PM3R_DRIVE_ENABLED ||
                   d->state == PM3R_DRIVE_FAULT,
               "state %d", (int)d->state);
    FUZZ_CHECK((d->state == PM3R_DRIVE_FAULT) == (d->fault != PM3R_DRIVE_FAULT_NONE), "state %d fault %d",
               (int)d->state, (int)d->fault);
    if (d->state == PM3R_DRIVE_FAULT) {
        FUZZ_CHECK(d->servo.hold == 1u && d->servo.tau == 0.0f, "FAULT without the hold");
    }
    FUZZ_CHECK(d->knot_count <= PM3R_DRIVE_KNOTS && d->knot_first < PM3R_DRIVE_KNOTS, "knots %u/%u",
               d->knot_count, d->knot_first);
}

static void check_counters(const pm3r_drive_counters *a, const pm3r_drive_counters *b)
{
    FUZZ_CHECK(b->setpoints >= a->setpoints && b->bad_length >= a->bad_length &&
                   b->bad_range >= a->bad_range && b->refused >= a->refused &&
                   b->unknown_id >= a->unknown_id && b->seq_gap >= a->seq_gap &&
                   b->underrun >= a->underrun && b->tx_error >= a->tx_error,
               "a counter went down");
}

static int rejected(const pm3r_drive_counters *a, const pm3r_drive_counters *b)
{
    return b->bad_length != a->bad_length || b->bad_range != a->bad_range || b->refused != a->refused ||
           b->unknown_id != a->unknown_id;
}

/* Hands one frame to the drive and checks what a frame may do. */
static void deliver(pm3r_drive *d, harness *h, const pm3r_can_frame *f, int via_poll)
{
    const pm3r_drive_state state = d->state;
    const pm3r_drive_counters cnt = d->cnt;
    const pm3r_servo_cmd servo = d->servo;
    const size_t writes = h->writes;
    if (via_poll) {
        h->rx = *f;
        h->rx_pending = 1;
        FUZZ_CHECK(pm3r_drive_poll(d) == 1, "poll did not take the frame");
    } else {
        pm3r_drive_handle_frame(d, f);
    }
    /* A parameter write or set the frame queued, as the port's main loop carries it out. */
    (void)pm3r_param_work(d);
    check_counters(&cnt, &d->cnt);
    if (rejected(&cnt, &d->cnt)) {
        FUZZ_CHECK(h->writes == writes, "a refused frame wrote the servo");
        FUZZ_CHECK(d->state == state, "a refused frame changed the state %d -> %d", (int)state,
                   (int)d->state);
        FUZZ_CHECK(memcmp(&d->servo, &servo, sizeof servo) == 0, "a refused frame changed the servo command");
    }
    if (d->cnt.setpoints != cnt.setpoints) {
        FUZZ_CHECK(state == PM3R_DRIVE_ENABLED, "a setpoint counted in state %d", (int)state);
    }
}

typedef struct stream {
    uint32_t t_us;
    uint16_t seq;
} stream;

static void op_setpoint(pm3r_drive *d, harness *h, fuzz_reader *r, stream *s, int via_poll)
{
    const uint8_t flags = fuzz_u8(r);
    static const uint32_t unit_us[4] = {1u, 10u, 100u, 1000u};
    const uint32_t dt = (uint32_t)fuzz_u8(r) * unit_us[flags & 3u];
    s->t_us = (flags & 0x10u) ? s->t_us - dt : s->t_us + dt;
    s->seq = (flags & 0x20u) ? (uint16_t)(s->seq + fuzz_u8(r)) : (uint16_t)(s->seq + 1u);
    int32_t raw[4][3];
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            raw[q][i] = (flags & 0x04u) ? fuzz_i32(r) : fuzz_scaled(r, d->limit_raw[q]);
        }
    }
    pm3r_can_frame f;
    fake_setpoint_raw(&f, s->seq, s->t_us, (const int32_t(*)[3])raw);
    deliver(d, h, &f, via_poll);
}

static void op_wrench(pm3r_drive *d, harness *h, fuzz_reader *r, int via_poll)
{
    const uint8_t flags = fuzz_u8(r);
    int32_t v[9];
    for (int k = 0; k < 9; ++k) {
        v[k] = (flags & 1u) ? fuzz_i32(r) : fuzz_scaled(r, d->wrench_limit_raw[k / 3]);
    }
    pm3r_can_frame f;
    fake_wrench_raw(&f, v);
    deliver(d, h, &f, via_poll);
}

static void op_ticks(pm3r_drive *d, harness *h, fuzz_reader *r)
{
    const unsigned n = (unsigned)(fuzz_u8(r) % 64u) + 1u;
    for (unsigned k = 0; k < n; ++k) {
        const pm3r_drive_counters cnt = d->cnt;
        if (d->config.timing == PM3R_DRIVE_LOCKSTEP) {
            pm3r_drive before;
            memcpy(&before, d, sizeof before);
            const size_t writes = h->writes, sends = h->sends;
            FUZZ_CHECK(pm3r_drive_tick(d) == PM3R_DRIVE_ERR_STATE, "lockstep tick accepted");
            FUZZ_CHECK(memcmp(&before, d, sizeof before) == 0 && writes == h->writes && sends == h->sends,
                       "a refused lockstep tick changed the drive");
            return;
        }
        FUZZ_CHECK(pm3r_drive_tick(d) == PM3R_DRIVE_OK, "tick refused");
        check_counters(&cnt, &d->cnt);
        check_drive(d);
    }
}

/* A frame another node owns: nothing of this drive may change. */
static void op_other_node(pm3r_drive *d, harness *h, fuzz_reader *r, int via_poll)
{
    static const uint32_t bases[] = {PM3R_DRIVE_ID_FAULT, PM3R_DRIVE_ID_COMMAND, PM3R_DRIVE_ID_STATUS,
                                     PM3R_DRIVE_ID_DECOMP, PM3R_DRIVE_ID_HEARTBEAT};
    const uint8_t sel = fuzz_u8(r);
    const uint32_t node = d->config.node;
    uint32_t other = PM3R_DRIVE_NODE_MIN + (sel >> 4) % PM3R_DRIVE_NODE_MAX;
    if (other == node) {
        other = other % PM3R_DRIVE_NODE_MAX + 1u;
    }
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = bases[(sel & 0x0Fu) % (sizeof bases / sizeof bases[0])] + other;
    f.flags = (uint8_t)(fuzz_u8(r) & (PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS | PM3R_CAN_FLAG_RTR));
    f.len = (uint8_t)(fuzz_u8(r) % (PM3R_CAN_MAX_LEN + 1u));
    for (unsigned k = 0; k < f.len; ++k) {
        f.data[k] = fuzz_u8(r);
    }
    pm3r_drive before;
    memcpy(&before, d, sizeof before);
    const size_t writes = h->writes, sends = h->sends;
    deliver(d, h, &f, via_poll);
    /* With group stop on, a peer's Status, Heartbeat and Fault frames are the peer watch's input
     * (a peer's fault stops this drive too): only with it off must they leave the drive alone. */
    if (d->config.peer_timeout_periods == 0u) {
        FUZZ_CHECK(memcmp(&before, d, sizeof before) == 0 && writes == h->writes && sends == h->sends,
                   "node %u changed on node %u's frame 0x%x", (unsigned)node, (unsigned)other,
                   (unsigned)f.id);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_reader r = {data, size, 0u};
    const uint8_t head = fuzz_u8(&r);
    pm3r_drive_config config;
    pm3r_drive_config_default(&config);
    config.variant = (head & 1u) ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32;
    config.timing = (head & 2u) ? PM3R_DRIVE_REALTIME : PM3R_DRIVE_LOCKSTEP;
    config.node = (uint8_t)(1u + ((head >> 2) & 3u) % PM3R_DRIVE_NODE_MAX);
    /* Group stop on only where the node bits say 3 (node 1 again): a lone drive hears no peer,
     * so with it on most inputs would end in FAULT PEER and reach little else. */
    config.peer_timeout_periods = ((head >> 2) & 3u) == 3u ? config.peer_timeout_periods : 0u;
    config.output_mode = (head & 0x10u) ? PM3R_DRIVE_MODE_POSITION : PM3R_DRIVE_MODE_FEEDFORWARD;
    static const uint32_t periods_us[4] = {100u, 1000u, 50u, 200u};
    config.cycle_period_us = periods_us[(head >> 5) & 3u];
    if (head & 0x80u) {
        config.watchdog_us = 2u * config.cycle_period_us;
    }

    static harness h;
    static pm3r_drive d;
    memset(&h, 0, sizeof h);
    h.d = &d;
    const pm3r_port port = {
        .bus = {.context = &h, .send = port_send, .recv = port_recv},
        .clock = {.context = &h, .ns = port_clock},
        .axis = {.context = &h, .servo_write = port_servo, .fault = port_power},
        .store = {.context = NULL, .write = NULL},
    };
    const pm3r_machine_entry *m = pm3r_machine_by_name("default");
    FUZZ_CHECK(m != NULL, "no default machine");
    FUZZ_CHECK(pm3r_drive_init(&d, &config, &m->machine, &port) == PM3R_DRIVE_OK, "init refused");
    FUZZ_CHECK(pm3r_drive_start(&d) == PM3R_DRIVE_OK && d.state == PM3R_DRIVE_IDLE, "start refused");

    stream s = {0u, 0u};
    while (fuzz_more(&r)) {
        const uint8_t op = fuzz_u8(&r);
        const int via_poll = (op & 0x08u) != 0u;
        pm3r_can_frame f;
        switch (op & 7u) {
        case 0:
            op_setpoint(&d, &h, &r, &s, via_poll);
            break;
        case 1: {
            const unsigned cmd = fuzz_u8(&r), mode = fuzz_u8(&r), decomp = fuzz_u8(&r), token = fuzz_u8(&r);
            /* Mostly commands of the DBC (and one past it), sometimes any byte. */
            fake_command(&f, d.config.node, (op & 0x10u) ? cmd : cmd % 7u, (op & 0x10u) ? mode : mode % 2u,
                         (op & 0x10u) ? decomp : decomp % 2u, token);
            deliver(&d, &h, &f, via_poll);
            break;
        }
        case 2:
            op_wrench(&d, &h, &r, via_poll);
            break;
        case 3:
            op_ticks(&d, &h, &r);
            break;
        case 4: {
            memset(&f, 0, sizeof f);
            const uint32_t id = fuzz_u32(&r);
            f.flags = fuzz_u8(&r);
            f.id = (f.flags & PM3R_CAN_FLAG_EXT) ? id & 0x1FFFFFFFu : id & 0x7FFu;
            f.len = fuzz_u8(&r);
            for (unsigned k = 0; k < f.len && k < PM3R_CAN_MAX_LEN; ++k) {
                f.data[k] = fuzz_u8(&r);
            }
            if (f.len > PM3R_CAN_MAX_LEN) {
                /* Only a port can hand over such a length: pm3r_drive_poll checks it. */
                h.rx = f;
                h.rx_pending = 1;
                const pm3r_drive_counters cnt = d.cnt;
                const size_t writes = h.writes;
                FUZZ_CHECK(pm3r_drive_poll(&d) == 1, "poll did not take the frame");
                FUZZ_CHECK(d.cnt.bad_length == cnt.bad_length + 1u && h.writes == writes,
                           "length %u not refused", f.len);
            } else {
                deliver(&d, &h, &f, via_poll);
            }
            break;
        }
        case 5: {
            static const uint32_t ids[4] = {PM3R_DRIVE_ID_SETPOINT, PM3R_DRIVE_ID_WRENCH, PM3R_DRIVE_ID_COMMAND,
                                            PM3R_DRIVE_ID_SETPOINT_COMPACT};
            static const uint8_t lens[4] = {PM3R_CAN_SETPOINT_LENGTH, PM3R_CAN_WRENCH_LENGTH,
                                            PM3R_CAN_COMMAND_1_LENGTH, PM3R_CAN_SETPOINT_COMPACT_LENGTH};
            const unsigned k = (unsigned)(op >> 4) % 4u;
            uint8_t buf[PM3R_CAN_MAX_LEN];
            for (unsigned b = 0; b < lens[k]; ++b) {
                buf[b] = fuzz_u8(&r);
            }
            fake_fd_frame(&f, ids[k] + (k == 2u ? d.config.node : 0u), buf, lens[k]);
            deliver(&d, &h, &f, via_poll);
            break;
        }
        case 6:
            op_other_node(&d, &h, &r, via_poll);
            break;
        default:
            op_ticks(&d, &h, &r);
            break;
        }
        check_drive(&d);
    }
    if (getenv("PM3R_FUZZ_TRACE") != NULL) {
        /* What an input reached, to judge the seeds by. */
        fprintf(stderr, "state %d fault %d setpoints %u refused %u bad_range %u bad_length %u unknown %u "
                        "underrun %u servo writes %zu sends %zu tau %g\n",
                (int)d.state, (int)d.fault, d.cnt.setpoints, d.cnt.refused, d.cnt.bad_range, d.cnt.bad_length,
                d.cnt.unknown_id, d.cnt.underrun, h.writes, h.sends, (double)h.prev.tau);
    }
    return 0;
}
