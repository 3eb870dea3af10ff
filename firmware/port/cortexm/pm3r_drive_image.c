/* pm3r_drive_image.c: the Cortex-M drive images (firmware/app.mk): the drive application with
 * one core variant, the built-in default machine and the mailbox port. One source for
 *   build/fw/drive_m4f_f32.elf  Cortex-M4F, float core            (QEMU mps2-an386)
 *   build/fw/drive_m3_q31.elf   Cortex-M3, fixed-point core       (QEMU mps2-an385)
 *   build/fw/drive_m0p_q31.elf  Cortex-M0+, fixed-point core      (QEMU microbit, an M0)
 * chosen by PM3R_DRIVE_IMAGE_VARIANT, _NAME and _CPU_HZ (the SysTick clock). The q31 images are
 * built without the float core (PM3R_DRIVE_HAVE_F32=0), and this harness uses no float either.
 *
 * QEMU's boards have no CAN controller, so instead of a board's CAN driver this main plays the
 * bus through the mailboxes, as the interrupts would:
 *   lockstep: an ENABLE command and the 200 setpoints of pm3r_drive_frames.h (coning at 1 kHz),
 *     one at a time, then the drive's frames out of the tx mailbox. It checks the conversation
 *     (one status per setpoint with its sequence number, state ENABLED, no fault frame, the
 *     Decomp asked for, the slider inside its stroke) and prints each status
 *     ("status SEQ Q QD QDD TAU POWER THETA_CMD OMEGA_CMD TAU_CMD SATURATED", raw wire
 *     integers) for the QEMU test to judge against the reference at those very setpoints.
 *   real time: the same setpoints streamed ahead of a 10 kHz control cycle (pm3r_drive_tick),
 *     each cycle timed on its own.
 *   parameters: a drive booted from the port's parameter store (two banks behind pm3r_flash.h,
 *     here in RAM: QEMU's boards emulate no flash writes) is pushed another built-in machine's
 *     set over the bus (SET_BEGIN, 16 SET_DATA, SET_COMMIT; pm3r_param_work between frames, as
 *     a main loop calls it), is rebooted from the store and must come up with that set: its
 *     boot heartbeat's param_id the pushed ID ("params pushed 0x... booted 0x...").
 * It prints "measure KEY VALUE" lines (nanoseconds of the port's SysTick clock, the clock's own
 * read overhead subtracted): under `qemu-run.sh --icount` (one instruction per virtual ns)
 * they count instructions; without it they mean little. tools/bench_run.py reads them:
 *   status_step          the core call of a lockstep status step (the drive's compute_ns)
 *   setpoint             one setpoint's whole handling in lockstep: unpack, checks, 10 control
 *                        cycles of interpolation and core (the last with the status), status
 *   cycle                one real-time control cycle, mean over all
 *   cycle_interp         a cycle between setpoints: interpolation, core fast path, servo
 *   cycle_status         a cycle at a setpoint's time: core fast path, servo, status packed and
 *                        queued (also its max)
 *   cycle_max            the worst cycle while setpoints still arrive (each completes the
 *                        segment after the current one, set up on its reception)
 *   cycle_tail_max       the worst cycle of the stream's tail, after the last setpoint came:
 *                        those cycles set up the queued segments themselves
 *   rx_setpoint          one setpoint's reception in real time: unpack, checks, queue, the
 *                        set-up of the segment it completes
 *   interp_setup         the interpolation's set-up of one segment (once per setpoint)
 *   interp_eval          one interpolated point in the core's setpoint format
 * Exit status 0 when every check passed. */
#include <stdint.h>
#include <string.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_drive_frames.h"
#include "pm3r_interp.h"
#include "pm3r_param_flash.h"
#include "pm3r_port_cortexm.h"
#include "pm3r_wire.h"
#include "semihost.h"
#include "startup.h"

#ifndef PM3R_DRIVE_IMAGE_VARIANT
#define PM3R_DRIVE_IMAGE_VARIANT PM3R_DRIVE_F32
#endif
#ifndef PM3R_DRIVE_IMAGE_NAME
#define PM3R_DRIVE_IMAGE_NAME "drive_m4f_f32"
#endif
#ifndef PM3R_DRIVE_IMAGE_CPU_HZ
#define PM3R_DRIVE_IMAGE_CPU_HZ 25000000u /* mps2 boards' SysTick clock */
#endif
/* Real-time phase: setpoints kept this far ahead of the drive's clock (us). */
#define LEAD_US 3000u

static void put(const char *text)
{
    pm3r_semihost_write0(text);
}

static void put_u32(uint32_t v)
{
    char buf[12];
    int n = 11;
    buf[n] = '\0';
    do {
        buf[--n] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u && n > 0);
    put(&buf[n]);
}

static void put_i32(int32_t v)
{
    if (v < 0) {
        put("-");
        put_u32(0u - (uint32_t)v);
    } else {
        put_u32((uint32_t)v);
    }
}

static void check(int ok, const char *what, uint32_t *failures)
{
    if (!ok) {
        put(PM3R_DRIVE_IMAGE_NAME ": FAILED: ");
        put(what);
        put("\n");
        ++*failures;
    }
}

static void measure(const char *key, uint32_t value)
{
    put("measure ");
    put(key);
    put(" ");
    put_u32(value);
    put("\n");
}

static void push_frame(pm3r_cortexm_port *port, uint32_t id, const uint8_t *data, uint8_t len)
{
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = len;
    f.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    memcpy(f.data, data, len);
    (void)pm3r_cortexm_can_received(port, &f);
}

static void push_command(pm3r_cortexm_port *port, uint8_t node, uint8_t cmd, uint8_t token)
{
    struct pm3r_can_command_1_t c = {.command = cmd, .output_mode = 0u, .decomp_stream = 0u, .token = token};
    uint8_t buf[PM3R_CAN_COMMAND_1_LENGTH];
    (void)pm3r_can_command_1_pack(buf, &c, sizeof buf);
    push_frame(port, PM3R_DRIVE_ID_COMMAND + node, buf, (uint8_t)sizeof buf);
}

/* Setpoint k of the table. */
static void push_setpoint(pm3r_cortexm_port *port, uint16_t k)
{
    const int32_t(*v)[3] = pm3r_drive_frames[k];
    struct pm3r_can_setpoint_t sp = {
        .seq = k,
        .time_us = (uint32_t)k * PM3R_DRIVE_FRAME_PERIOD_US,
        .phi_x = v[0][0], .phi_y = v[0][1], .phi_z = v[0][2],
        .dphi_x = v[1][0], .dphi_y = v[1][1], .dphi_z = v[1][2],
        .ddphi_x = v[2][0], .ddphi_y = v[2][1], .ddphi_z = v[2][2],
        .dddphi_x = v[3][0], .dddphi_y = v[3][1], .dddphi_z = v[3][2],
    };
    uint8_t buf[PM3R_CAN_SETPOINT_LENGTH];
    (void)pm3r_can_setpoint_pack(buf, &sp, sizeof buf);
    push_frame(port, PM3R_DRIVE_ID_SETPOINT, buf, (uint8_t)sizeof buf);
}

static int start_drive(pm3r_drive *drive, pm3r_cortexm_port *port_state, pm3r_port *port,
                       pm3r_drive_timing timing)
{
    pm3r_cortexm_port_init(port_state, PM3R_DRIVE_IMAGE_CPU_HZ, port);
    pm3r_drive_config config;
    pm3r_drive_config_alone(&config); /* this image plays the bus itself: no peer drives */
    config.variant = PM3R_DRIVE_IMAGE_VARIANT;
    config.timing = timing;
    const pm3r_machine_entry *entry = pm3r_machine_by_name("default");
    if (entry == NULL) {
        put(PM3R_DRIVE_IMAGE_NAME ": no built-in machine 'default'\n");
        return 1;
    }
    const int rc = pm3r_drive_init(drive, &config, &entry->machine, port);
    if (rc != PM3R_DRIVE_OK) {
        put(PM3R_DRIVE_IMAGE_NAME ": pm3r_drive_init: ");
        put(pm3r_drive_err_str(rc));
        put("\n");
        return 1;
    }
    (void)pm3r_drive_start(drive);
    push_command(port_state, config.node, (uint8_t)PM3R_DRIVE_CMD_ENABLE, 7u);
    (void)pm3r_drive_poll(drive);
    pm3r_can_frame f;
    while (pm3r_cortexm_can_next_tx(port_state, &f)) {
    }
    return drive->state == PM3R_DRIVE_ENABLED ? 0 : 1;
}

/* Mean nanoseconds of an empty timed region (two clock reads back to back). */
static uint32_t clock_overhead(const pm3r_port *port)
{
    uint64_t sum = 0u;
    for (unsigned n = 0; n < 256u; ++n) {
        const uint32_t t0 = port->clock.ns(port->clock.context);
        sum += port->clock.ns(port->clock.context) - t0;
    }
    return (uint32_t)(sum / 256u);
}

static uint32_t net(uint64_t sum, uint32_t n, uint32_t overhead)
{
    const uint32_t mean = n > 0u ? (uint32_t)(sum / n) : 0u;
    return mean > overhead ? mean - overhead : 0u;
}

static uint32_t lockstep_run(pm3r_drive *drive, pm3r_cortexm_port *port_state, pm3r_port *port,
                             uint32_t overhead)
{
    uint32_t failures = 0u;
    const uint8_t node = drive->config.node;
    uint32_t statuses = 0u, decomps = 0u, faults = 0u, heartbeats = 0u, other = 0u;
    uint32_t ns_max = 0u, poll_max = 0u;
    uint64_t ns_sum = 0u, poll_sum = 0u;
    for (uint16_t k = 0u; k < PM3R_DRIVE_FRAMES; ++k) {
        if (k == PM3R_DRIVE_FRAMES / 2u) {
            push_command(port_state, node, (uint8_t)PM3R_DRIVE_CMD_REQUEST_DECOMP, 8u);
        }
        push_setpoint(port_state, k);
        const uint32_t t0 = port->clock.ns(port->clock.context);
        (void)pm3r_drive_poll(drive);
        const uint32_t spent = port->clock.ns(port->clock.context) - t0;
        poll_max = spent > poll_max ? spent : poll_max;
        poll_sum += spent;
        pm3r_can_frame f;
        while (pm3r_cortexm_can_next_tx(port_state, &f)) {
            if (f.id == PM3R_DRIVE_ID_STATUS + node) {
                struct pm3r_can_status_1_t st;
                (void)pm3r_can_status_1_unpack(&st, f.data, f.len);
                check(st.seq == k, "status answers its setpoint", &failures);
                check(st.state == (uint8_t)PM3R_DRIVE_ENABLED && st.fault == 0u, "status: ENABLED, no fault",
                      &failures);
                /* The default machine's stroke is 0 to 0.12 m: 0.12 * 2^31 = 257698037.76. */
                check(st.q > 0 && st.q < 257698037, "q inside the stroke", &failures);
                ns_max = st.compute_ns > ns_max ? st.compute_ns : ns_max;
                ns_sum += st.compute_ns;
                ++statuses;
                put("status ");
                put_u32(st.seq);
                const int32_t values[] = {st.q, st.qd, st.qdd, st.tau, st.power,
                                          st.theta_cmd, st.omega_cmd, st.tau_cmd, (int32_t)st.flag_saturated};
                for (size_t v = 0; v < sizeof values / sizeof values[0]; ++v) {
                    put(" ");
                    put_i32(values[v]);
                }
                put("\n");
            } else if (f.id == PM3R_DRIVE_ID_DECOMP + node) {
                ++decomps;
            } else if (f.id == PM3R_DRIVE_ID_FAULT + node) {
                ++faults;
            } else if (f.id == PM3R_DRIVE_ID_HEARTBEAT + node) {
                ++heartbeats;
            } else {
                ++other;
            }
        }
    }
    check(statuses == PM3R_DRIVE_FRAMES, "one status per setpoint", &failures);
    check(decomps == 1u, "one decomposition as requested", &failures);
    check(faults == 0u && other == 0u, "no fault frame, no stray frame", &failures);
    check(drive->servo.active == 1u && drive->servo.hold == 0u, "servo following", &failures);

    put(PM3R_DRIVE_IMAGE_NAME ": lockstep: ");
    put_u32(PM3R_DRIVE_FRAMES);
    put(" setpoints, ");
    put_u32(statuses);
    put(" statuses, ");
    put_u32(decomps);
    put(" decomposition, ");
    put_u32(heartbeats);
    put(" heartbeats\n");
    /* compute_ns is the drive's own reading around the core call, overhead included. */
    measure("status_step_mean", net(ns_sum, statuses, overhead));
    measure("status_step_max", ns_max > overhead ? ns_max - overhead : 0u);
    measure("setpoint_mean", net(poll_sum, PM3R_DRIVE_FRAMES, overhead));
    measure("setpoint_max", poll_max > overhead ? poll_max - overhead : 0u);
    return failures;
}

static uint32_t realtime_run(pm3r_drive *drive, pm3r_cortexm_port *port_state, pm3r_port *port,
                             uint32_t overhead)
{
    uint32_t failures = 0u;
    const uint8_t node = drive->config.node;
    uint16_t next = 0u;
    uint32_t cycles = 0u, n_status = 0u, n_interp = 0u, status_max = 0u, faults = 0u;
    uint32_t streaming_max = 0u, tail_max = 0u, n_rx = 0u, rx_max = 0u;
    uint64_t sum = 0u, sum_status = 0u, sum_interp = 0u, sum_rx = 0u;
    /* The first setpoint starts the clock; then one cycle per 100 us up to the last one. */
    push_setpoint(port_state, next++);
    (void)pm3r_drive_poll(drive);
    const uint32_t last_t = (PM3R_DRIVE_FRAMES - 1u) * PM3R_DRIVE_FRAME_PERIOD_US;
    while (drive->state == PM3R_DRIVE_ENABLED && drive->next_cycle_us <= last_t) {
        while (next < PM3R_DRIVE_FRAMES &&
               (uint32_t)next * PM3R_DRIVE_FRAME_PERIOD_US <= drive->next_cycle_us + LEAD_US) {
            push_setpoint(port_state, next++);
            /* One setpoint's reception: unpack, checks, queued, the segments it completes. */
            const uint32_t r0 = port->clock.ns(port->clock.context);
            (void)pm3r_drive_poll(drive);
            const uint32_t rx = port->clock.ns(port->clock.context) - r0;
            ++n_rx;
            sum_rx += rx;
            rx_max = rx > rx_max ? rx : rx_max;
        }
        /* The stream's tail: no setpoint is left to arrive and set up the segments after the
         * queued ones, so the cycles that reach them do. */
        const int tail = next >= PM3R_DRIVE_FRAMES;
        const uint32_t t0 = port->clock.ns(port->clock.context);
        (void)pm3r_drive_tick(drive);
        const uint32_t spent = port->clock.ns(port->clock.context) - t0;
        int had_status = 0;
        pm3r_can_frame f;
        while (pm3r_cortexm_can_next_tx(port_state, &f)) {
            had_status = had_status || f.id == PM3R_DRIVE_ID_STATUS + node;
            faults += f.id == PM3R_DRIVE_ID_FAULT + node ? 1u : 0u;
        }
        ++cycles;
        sum += spent;
        if (tail) {
            tail_max = spent > tail_max ? spent : tail_max;
        } else {
            streaming_max = spent > streaming_max ? spent : streaming_max;
        }
        if (had_status) {
            ++n_status;
            sum_status += spent;
            status_max = spent > status_max ? spent : status_max;
        } else {
            ++n_interp;
            sum_interp += spent;
        }
    }
    check(faults == 0u && drive->state == PM3R_DRIVE_ENABLED, "real time: no fault", &failures);
    check(n_status == PM3R_DRIVE_FRAMES, "real time: one status per setpoint", &failures);
    check(drive->cnt.underrun == 0u, "real time: no underrun", &failures);
    put(PM3R_DRIVE_IMAGE_NAME ": real time: ");
    put_u32(cycles);
    put(" control cycles, ");
    put_u32(n_status);
    put(" statuses\n");
    measure("cycle_mean", net(sum, cycles, overhead));
    measure("cycle_interp_mean", net(sum_interp, n_interp, overhead));
    measure("cycle_status_mean", net(sum_status, n_status, overhead));
    measure("cycle_status_max", status_max > overhead ? status_max - overhead : 0u);
    measure("cycle_max", streaming_max > overhead ? streaming_max - overhead : 0u);
    measure("cycle_tail_max", tail_max > overhead ? tail_max - overhead : 0u);
    measure("rx_setpoint_mean", net(sum_rx, n_rx, overhead));
    measure("rx_setpoint_max", rx_max > overhead ? rx_max - overhead : 0u);
    return failures;
}

/* The interpolation alone, on the table's first two setpoints: one segment set-up, and one
 * evaluation with its conversion to the core's setpoint, each the mean of 64. */
static void interp_run(const pm3r_port *port, uint32_t overhead)
{
    pm3r_drive_knot k[2];
    for (int n = 0; n < 2; ++n) {
        memset(&k[n], 0, sizeof k[n]);
        k[n].t_us = (uint32_t)n * PM3R_DRIVE_FRAME_PERIOD_US;
        memcpy(k[n].raw, pm3r_drive_frames[n], sizeof k[n].raw);
    }
    uint64_t setup = 0u, eval = 0u;
    int32_t sink = 0;
    for (uint32_t n = 0; n < 64u; ++n) {
#if PM3R_DRIVE_HAVE_F32
        pm3r_drive_segment seg;
        pm3r_drive_point pt;
        pm3r_setpoint_f32 sp;
        uint32_t t0 = port->clock.ns(port->clock.context);
        pm3r_drive_segment_setup_f32(&seg, &k[0], &k[1]);
        uint32_t t1 = port->clock.ns(port->clock.context);
        pm3r_drive_segment_eval_f32(&seg, 100u + 10u * n, &pt);
        pm3r_drive_point_to_f32(&pt, &sp);
        uint32_t t2 = port->clock.ns(port->clock.context);
        sink += pt.base[0][0];
#else
        pm3r_drive_segment_q31 seg;
        pm3r_setpoint_q31 sp;
        uint32_t t0 = port->clock.ns(port->clock.context);
        pm3r_drive_segment_setup_q31(&seg, &k[0], &k[1]);
        uint32_t t1 = port->clock.ns(port->clock.context);
        pm3r_drive_segment_eval_q31(&seg, 100u + 10u * n, &sp);
        uint32_t t2 = port->clock.ns(port->clock.context);
        sink += sp.phi[0];
#endif
        setup += t1 - t0;
        eval += t2 - t1;
    }
    measure("interp_setup_mean", net(setup, 64u, overhead));
    measure("interp_eval_mean", net(eval, 64u, overhead));
    measure("interp_sink", (uint32_t)sink & 1u);
}

/* The parameter store's two banks, in RAM. */
static uint8_t flash_banks[2][PM3R_PARAM_FLASH_RECORD_BYTES];

static int ram_erase(void *context, unsigned bank)
{
    (void)context;
    memset(flash_banks[bank & 1u], 0xFF, sizeof flash_banks[0]);
    return 0;
}

static int ram_program(void *context, unsigned bank, uint32_t offset, const uint8_t *data, uint32_t n)
{
    (void)context;
    if (offset > sizeof flash_banks[0] || n > sizeof flash_banks[0] - offset) {
        return -1;
    }
    uint8_t *cell = &flash_banks[bank & 1u][offset];
    for (uint32_t i = 0; i < n; ++i) {
        cell[i] &= data[i]; /* flash programs 1 -> 0 only */
    }
    return 0;
}

static int ram_read(void *context, unsigned bank, uint32_t offset, uint8_t *data, uint32_t n)
{
    (void)context;
    if (offset > sizeof flash_banks[0] || n > sizeof flash_banks[0] - offset) {
        return -1;
    }
    memcpy(data, &flash_banks[bank & 1u][offset], n);
    return 0;
}

static const pm3r_flash ram_flash = {NULL, sizeof flash_banks[0], ram_erase, ram_program, ram_read};

/* A boot: the store's set (or the compiled default), the drive initialised and started with
 * the store as its port's. Returns the boot heartbeat's param_id, 0 on failure. */
static uint32_t params_boot(pm3r_drive *drive, pm3r_cortexm_port *port_state, pm3r_port *port,
                            pm3r_param_flash *store)
{
    pm3r_cortexm_port_init(port_state, PM3R_DRIVE_IMAGE_CPU_HZ, port);
    port->store.write = pm3r_param_flash_store;
    port->store.context = store;
    pm3r_drive_config config;
    pm3r_drive_config_alone(&config);
    config.variant = PM3R_DRIVE_IMAGE_VARIANT;
    static pm3r_machine machine;
    uint32_t id = 0u;
    if (pm3r_param_flash_load(store, &ram_flash, &machine, &config, &id) != 1) {
        machine = pm3r_machine_by_name("default")->machine;
    }
    if (pm3r_drive_init(drive, &config, &machine, port) != PM3R_DRIVE_OK ||
        pm3r_drive_start(drive) != PM3R_DRIVE_OK) {
        return 0u;
    }
    pm3r_can_frame f;
    uint32_t hb_id = 0u;
    while (pm3r_cortexm_can_next_tx(port_state, &f)) {
        if (f.id == PM3R_DRIVE_ID_HEARTBEAT + config.node) {
            struct pm3r_can_heartbeat_1_t hb;
            (void)pm3r_can_heartbeat_1_unpack(&hb, f.data, f.len);
            hb_id = hb.param_id;
        }
    }
    return hb_id;
}

/* One ParamRequest and its answer's result (-1: no answer). */
static int param_request(pm3r_drive *drive, pm3r_cortexm_port *port_state,
                         const struct pm3r_can_param_request_1_t *q, uint32_t *set_id)
{
    uint8_t buf[PM3R_CAN_PARAM_REQUEST_1_LENGTH];
    (void)pm3r_can_param_request_1_pack(buf, q, sizeof buf);
    push_frame(port_state, PM3R_DRIVE_ID_PARAM_REQUEST + drive->config.node, buf, (uint8_t)sizeof buf);
    (void)pm3r_drive_poll(drive);
    (void)pm3r_param_work(drive);
    int result = -1;
    pm3r_can_frame f;
    while (pm3r_cortexm_can_next_tx(port_state, &f)) {
        if (f.id == PM3R_DRIVE_ID_PARAM_REPLY + drive->config.node) {
            struct pm3r_can_param_reply_1_t r;
            (void)pm3r_can_param_reply_1_unpack(&r, f.data, f.len);
            result = r.result;
            *set_id = r.set_id;
        }
    }
    return result;
}

static uint32_t params_run(pm3r_drive *drive, pm3r_cortexm_port *port_state, pm3r_port *port)
{
    static pm3r_param_flash store;
    uint32_t failures = 0u;
    (void)ram_erase(NULL, 0u);
    (void)ram_erase(NULL, 1u);
    const pm3r_machine_entry *def = pm3r_machine_by_name("default");
    const pm3r_machine_entry *next = pm3r_machine_by_name("asymmetric");
    check(def != NULL && next != NULL, "params: built-in machines", &failures);
    if (failures != 0u) {
        return failures;
    }
    const uint32_t first = params_boot(drive, port_state, port, &store);
    check(first == pm3r_param_id(&def->machine, &drive->config), "params: first boot with the compiled machine",
          &failures);
    /* Another machine and another gain: both are the set, and the reboot must have both. */
    pm3r_drive_config gains = drive->config;
    gains.kp = 0.5 * gains.kp;
    const uint32_t id = pm3r_param_id(&next->machine, &gains);
    struct pm3r_can_param_request_1_t q;
    memset(&q, 0, sizeof q);
    q.set_id = id;
    uint32_t held = 0u;
    q.op = (uint8_t)PM3R_PARAM_OP_SET_BEGIN;
    int ok = param_request(drive, port_state, &q, &held) == PM3R_PARAM_OK;
    for (uint16_t s = 0; s < PM3R_PARAM_SEGMENTS; ++s) {
        double x[PM3R_PARAM_SEGMENT_SCALARS];
        for (unsigned j = 0; j < PM3R_PARAM_SEGMENT_SCALARS; ++j) {
            const unsigned k = PM3R_PARAM_SEGMENT_SCALARS * s + j;
            x[j] = pm3r_param_value(&next->machine, &gains, k);
        }
        q.op = (uint8_t)PM3R_PARAM_OP_SET_DATA;
        q.index = s;
        q.value_0 = x[0], q.value_1 = x[1], q.value_2 = x[2], q.value_3 = x[3];
        q.value_4 = x[4], q.value_5 = x[5], q.value_6 = x[6];
        ok = ok && param_request(drive, port_state, &q, &held) == PM3R_PARAM_OK;
    }
    q.op = (uint8_t)PM3R_PARAM_OP_SET_COMMIT;
    ok = ok && param_request(drive, port_state, &q, &held) == PM3R_PARAM_OK && held == id;
    check(ok, "params: the pushed set taken", &failures);
    const uint32_t booted = params_boot(drive, port_state, port, &store);
    check(booted == id && drive->config.kp == gains.kp, "params: reboot with the pushed set, its gains too",
          &failures);
    put("params pushed 0x");
    for (int sh = 28; sh >= 0; sh -= 4) {
        put((const char[2]){"0123456789abcdef"[(id >> sh) & 15u], '\0'});
    }
    put(" booted 0x");
    for (int sh = 28; sh >= 0; sh -= 4) {
        put((const char[2]){"0123456789abcdef"[(booted >> sh) & 15u], '\0'});
    }
    put("\n");
    return failures;
}

int pm3r_target_main(void)
{
    static pm3r_cortexm_port port_state;
    static pm3r_drive drive;
    pm3r_port port;
    uint32_t failures = 0u;
    if (start_drive(&drive, &port_state, &port, PM3R_DRIVE_LOCKSTEP) != 0) {
        put(PM3R_DRIVE_IMAGE_NAME ": FAILED: ENABLE\n");
        return 1;
    }
    const uint32_t overhead = clock_overhead(&port);
    measure("clock_overhead", overhead);
    failures += lockstep_run(&drive, &port_state, &port, overhead);
    if (start_drive(&drive, &port_state, &port, PM3R_DRIVE_REALTIME) != 0) {
        put(PM3R_DRIVE_IMAGE_NAME ": FAILED: ENABLE (real time)\n");
        return 1;
    }
    failures += realtime_run(&drive, &port_state, &port, overhead);
    interp_run(&port, overhead);
    failures += params_run(&drive, &port_state, &port);
    measure("sizeof_drive", (uint32_t)sizeof drive);
    put(failures == 0u ? PM3R_DRIVE_IMAGE_NAME ": all checks passed\n" : PM3R_DRIVE_IMAGE_NAME ": CHECKS FAILED\n");
    return failures == 0u ? 0 : 1;
}
