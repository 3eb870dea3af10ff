/* pm3r_drive_image.c: the Cortex-M4F drive image (build/fw/drive_m4f_f32.elf): the drive
 * application with the float core, the built-in default machine and the mailbox port.
 *
 * QEMU's mps2-an386 has no CAN controller, so instead of a board's CAN driver this main plays
 * the bus through the mailboxes, as the interrupts would: it puts an ENABLE command and 200
 * setpoints of a coning motion (phi_x = A sin 2 pi f t, phi_y = A cos 2 pi f t, A = 0.15 rad,
 * f = 1 Hz, at 1 kHz) into the rx mailbox, runs the drive in lockstep, and takes the drive's
 * frames out of the tx mailbox. It checks the conversation (one status per setpoint with its
 * sequence number, state ENABLED, no fault frame, the Decomp asked for, the slider inside its
 * stroke) and prints through semihosting the compute time of the status steps' core calls and
 * of the whole handling of one setpoint (10 control cycles). Under `qemu-run.sh --icount` (one
 * instruction per virtual ns) these nanoseconds count instructions; without it they mean little. Exit status 0 when every check passed. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_port_cortexm.h"
#include "pm3r_wire.h"
#include "semihost.h"
#include "startup.h"

#define CPU_HZ 25000000u /* mps2 boards' SysTick clock */
#define SETPOINTS 200u
#define SETPOINT_PERIOD_US 1000u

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

static void check(int ok, const char *what, uint32_t *failures)
{
    if (!ok) {
        put("drive_m4f_f32: FAILED: ");
        put(what);
        put("\n");
        ++*failures;
    }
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

/* The coning setpoint k, from its closed-form derivatives. */
static void push_setpoint(pm3r_cortexm_port *port, uint16_t k)
{
    const float amp = 0.15f;                  /* rad */
    const float w = 6.283185307f;             /* rad/s, 1 Hz */
    const float t = (float)k * ((float)SETPOINT_PERIOD_US * 1e-6f);
    const float s = sinf(w * t);
    const float c = cosf(w * t);
    const float v[4][3] = {{amp * s, amp * c, 0.0f},
                           {amp * w * c, -amp * w * s, 0.0f},
                           {-amp * w * w * s, -amp * w * w * c, 0.0f},
                           {-amp * w * w * w * c, amp * w * w * w * s, 0.0f}};
    uint8_t sat = 0u;
    struct pm3r_can_setpoint_t sp = {
        .seq = k,
        .time_us = (uint32_t)k * SETPOINT_PERIOD_US,
        .phi_x = pm3r_wire_from_float(v[0][0], PM3R_WIRE_FB_PHI, &sat),
        .phi_y = pm3r_wire_from_float(v[0][1], PM3R_WIRE_FB_PHI, &sat),
        .phi_z = pm3r_wire_from_float(v[0][2], PM3R_WIRE_FB_PHI, &sat),
        .dphi_x = pm3r_wire_from_float(v[1][0], PM3R_WIRE_FB_DPHI, &sat),
        .dphi_y = pm3r_wire_from_float(v[1][1], PM3R_WIRE_FB_DPHI, &sat),
        .dphi_z = pm3r_wire_from_float(v[1][2], PM3R_WIRE_FB_DPHI, &sat),
        .ddphi_x = pm3r_wire_from_float(v[2][0], PM3R_WIRE_FB_DDPHI, &sat),
        .ddphi_y = pm3r_wire_from_float(v[2][1], PM3R_WIRE_FB_DDPHI, &sat),
        .ddphi_z = pm3r_wire_from_float(v[2][2], PM3R_WIRE_FB_DDPHI, &sat),
        .dddphi_x = pm3r_wire_from_float(v[3][0], PM3R_WIRE_FB_DDDPHI, &sat),
        .dddphi_y = pm3r_wire_from_float(v[3][1], PM3R_WIRE_FB_DDDPHI, &sat),
        .dddphi_z = pm3r_wire_from_float(v[3][2], PM3R_WIRE_FB_DDDPHI, &sat),
    };
    uint8_t buf[PM3R_CAN_SETPOINT_LENGTH];
    (void)pm3r_can_setpoint_pack(buf, &sp, sizeof buf);
    push_frame(port, PM3R_DRIVE_ID_SETPOINT, buf, (uint8_t)sizeof buf);
}

int pm3r_target_main(void)
{
    static pm3r_cortexm_port port_state;
    static pm3r_drive drive;
    pm3r_port port;
    pm3r_cortexm_port_init(&port_state, CPU_HZ, &port);

    pm3r_drive_config config;
    pm3r_drive_config_default(&config);
    /* This image plays the bus itself, with no peer drives on it: group stop off. */
    config.peer_timeout_periods = 0u;
    uint32_t failures = 0u;
    const pm3r_machine_entry *entry = pm3r_machine_by_name("default");
    if (entry == NULL) {
        put("drive_m4f_f32: no built-in machine 'default'\n");
        return 1;
    }
    const int rc = pm3r_drive_init(&drive, &config, &entry->machine, &port);
    if (rc != PM3R_DRIVE_OK) {
        put("drive_m4f_f32: pm3r_drive_init: ");
        put(pm3r_drive_err_str(rc));
        put("\n");
        return 1;
    }
    (void)pm3r_drive_start(&drive);
    push_command(&port_state, config.node, (uint8_t)PM3R_DRIVE_CMD_ENABLE, 7u);
    (void)pm3r_drive_poll(&drive);
    check(drive.state == PM3R_DRIVE_ENABLED, "ENABLE", &failures);

    uint32_t statuses = 0u, decomps = 0u, faults = 0u, heartbeats = 0u, other = 0u;
    uint32_t ns_max = 0u, poll_max = 0u;
    uint64_t ns_sum = 0u, poll_sum = 0u;
    for (uint16_t k = 0u; k < SETPOINTS; ++k) {
        if (k == SETPOINTS / 2u) {
            push_command(&port_state, config.node, (uint8_t)PM3R_DRIVE_CMD_REQUEST_DECOMP, 8u);
        }
        push_setpoint(&port_state, k);
        const uint32_t t0 = port.clock_ns(port.context);
        (void)pm3r_drive_poll(&drive);
        const uint32_t spent = port.clock_ns(port.context) - t0;
        poll_max = spent > poll_max ? spent : poll_max;
        poll_sum += spent;
        pm3r_can_frame f;
        while (pm3r_cortexm_can_next_tx(&port_state, &f)) {
            if (f.id == PM3R_DRIVE_ID_STATUS + config.node) {
                struct pm3r_can_status_1_t st;
                (void)pm3r_can_status_1_unpack(&st, f.data, f.len);
                check(st.seq == k, "status answers its setpoint", &failures);
                check(st.state == (uint8_t)PM3R_DRIVE_ENABLED && st.fault == 0u, "status: ENABLED, no fault",
                      &failures);
                /* The default machine's stroke is 0 to 0.12 m. */
                const float q = pm3r_wire_to_float(st.q, PM3R_WIRE_FB_Q);
                check(q > 0.0f && q < 0.12f, "q inside the stroke", &failures);
                ns_max = st.compute_ns > ns_max ? st.compute_ns : ns_max;
                ns_sum += st.compute_ns;
                ++statuses;
            } else if (f.id == PM3R_DRIVE_ID_DECOMP + config.node) {
                ++decomps;
            } else if (f.id == PM3R_DRIVE_ID_FAULT + config.node) {
                ++faults;
            } else if (f.id == PM3R_DRIVE_ID_HEARTBEAT + config.node) {
                ++heartbeats;
            } else {
                ++other;
            }
        }
    }
    check(statuses == SETPOINTS, "one status per setpoint", &failures);
    check(decomps == 1u, "one decomposition as requested", &failures);
    check(faults == 0u && other == 0u, "no fault frame, no stray frame", &failures);
    check(drive.servo.active == 1u && drive.servo.hold == 0u, "servo following", &failures);

    put("drive_m4f_f32: ");
    put_u32(SETPOINTS);
    put(" setpoints, ");
    put_u32(statuses);
    put(" statuses, ");
    put_u32(decomps);
    put(" decomposition, ");
    put_u32(heartbeats);
    put(" heartbeats; core step of a status (compute_ns): mean ");
    put_u32(statuses > 0u ? (uint32_t)(ns_sum / statuses) : 0u);
    put(" ns, max ");
    put_u32(ns_max);
    put(" ns; one setpoint (unpack, checks, 10 cycles of interpolation and core, status): mean ");
    put_u32((uint32_t)(poll_sum / SETPOINTS));
    put(" ns, max ");
    put_u32(poll_max);
    put(" ns");
    put(failures == 0u ? "; all checks passed\n" : "; CHECKS FAILED\n");
    return failures == 0u ? 0 : 1;
}
