/* test_drive_frames.c: every incoming frame is checked before it can touch the drive. A frame
 * with a bad length, a value out of range, a time stamp that does not advance, an unknown ID:
 * counted in its counter, and the drive otherwise exactly as before (the whole pm3r_drive is
 * compared byte for byte, counters aside), with nothing sent. A sequence gap is counted and
 * flagged in the next status, and that setpoint is used. The limits come from the DBC
 * (firmware/protocol/pm3r.dbc) and host/params/default.json. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_wire.h"
#include "test_main.h"

#define NODE 1u

static pm3r_drive drive;
static fake_port port;
static pm3r_drive snapshot;

static const double kZero[3] = {0.0, 0.0, 0.0};

/* A setpoint at rest (every value 0), sent. */
static void send_still(uint16_t seq, uint32_t t_us)
{
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, kZero, kZero, kZero, kZero), 0);
    fake_send_frame(&drive, &port, &f);
}

/* ENABLEd and streaming: one setpoint at home (seq 0, t 0) accepted. */
static void streaming_drive(void)
{
    assert_int_equal(fake_drive_init(&drive, &port, NODE, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    send_still(0u, 0u);
    assert_int_equal(drive.cnt.setpoints, 1u);
    fake_port_clear_tx(&port);
}

/* Sends f and checks that exactly the counter at offset `which` in pm3r_drive_counters went up
 * by one, nothing was sent, and the rest of the drive is unchanged. */
static void expect_rejected(const pm3r_can_frame *f, size_t which, const char *what)
{
    snapshot = drive;
    const size_t tx = port.tx_count;
    fake_send_frame(&drive, &port, f);
    uint32_t before[8], after[8];
    memcpy(before, &snapshot.cnt, sizeof before);
    memcpy(after, &drive.cnt, sizeof after);
    for (size_t k = 0; k < 8; ++k) {
        const uint32_t want = before[k] + (k == which ? 1u : 0u);
        if (after[k] != want) {
            fail_msg("%s: counter %zu is %u, want %u", what, k, after[k], want);
        }
    }
    if (port.tx_count != tx) {
        fail_msg("%s: %zu frames sent", what, port.tx_count - tx);
    }
    pm3r_drive masked = drive;
    masked.cnt = snapshot.cnt;
    if (memcmp(&masked, &snapshot, sizeof masked) != 0) {
        fail_msg("%s: the drive changed", what);
    }
}

/* A setpoint at rest, rejected as expect_rejected says. */
static void still_rejected(uint16_t seq, uint32_t t_us, size_t which, const char *what)
{
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, kZero, kZero, kZero, kZero), 0);
    expect_rejected(&f, which, what);
}

enum { C_SETPOINTS, C_BAD_LENGTH, C_BAD_RANGE, C_REFUSED, C_UNKNOWN_ID, C_SEQ_GAP, C_UNDERRUN, C_TX_ERROR };

static void test_counter_order(void **s)
{
    (void)s;
    /* expect_rejected indexes pm3r_drive_counters as an array in declaration order. */
    assert_int_equal(offsetof(pm3r_drive_counters, bad_length), C_BAD_LENGTH * sizeof(uint32_t));
    assert_int_equal(offsetof(pm3r_drive_counters, unknown_id), C_UNKNOWN_ID * sizeof(uint32_t));
    assert_int_equal(sizeof(pm3r_drive_counters), 8u * sizeof(uint32_t));
}

static void test_bad_lengths(void **s)
{
    (void)s;
    streaming_drive();
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, 1u, 1000u, kZero, kZero, kZero, kZero), 0);
    pm3r_can_frame g = f;
    g.len = 48u; /* an FD length, but not the setpoint's 64 */
    expect_rejected(&g, C_BAD_LENGTH, "setpoint of 48 bytes");
    g = f;
    g.flags = 0u; /* classic CAN */
    g.len = 8u;
    expect_rejected(&g, C_BAD_LENGTH, "classic setpoint");
    g = f;
    g.flags = PM3R_CAN_FLAG_RTR;
    g.len = 0u;
    expect_rejected(&g, C_BAD_LENGTH, "remote frame at the setpoint's ID");
    g = f;
    g.flags = 0u; /* 64 bytes but not flagged FD */
    expect_rejected(&g, C_BAD_LENGTH, "64 bytes, classic");
    fake_command(&g, NODE, PM3R_DRIVE_CMD_DISABLE, 0u, 0u, 3u);
    g.len = 4u;
    expect_rejected(&g, C_BAD_LENGTH, "command of 4 bytes");
    const double force[3] = {10.0, 0.0, 0.0};
    assert_int_equal(fake_wrench(&g, force, kZero, kZero), 0);
    g.len = 32u;
    expect_rejected(&g, C_BAD_LENGTH, "wrench of 32 bytes");
    /* Then the same setpoint, intact, goes through. */
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.cnt.setpoints, 2u);
}

/* Raw values one LSB past each limit. The DBC's ranges: phi +-0.5 rad (2^30 raw at 2^-31),
 * dphi +-10 rad/s, ddphi +-200 rad/s^2, dddphi +-1e4 rad/s^3; default.json's limits are the
 * same numbers. */
static void test_out_of_range(void **s)
{
    (void)s;
    streaming_drive();
    const int fb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI, PM3R_WIRE_FB_DDDPHI};
    const double limit[4] = {0.5, 10.0, 200.0, 1e4};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            for (int sign = -1; sign <= 1; sign += 2) {
                int32_t raw[4][3];
                memset(raw, 0, sizeof raw);
                /* limit * 2^fb is an integer for every limit above; one LSB more is outside. */
                const double at = ldexp(limit[q], fb[q]);
                raw[q][i] = (int32_t)(sign * (at + 1.0));
                pm3r_can_frame f;
                fake_setpoint_raw(&f, 1u, 1000u, raw);
                expect_rejected(&f, C_BAD_RANGE, "setpoint one LSB past its limit");
            }
        }
    }
    assert_int_equal(drive.cnt.bad_range, 24u);
    /* At the limit exactly: accepted (the core on it may well fault the drive; here only the
     * frame check is judged). As the first setpoint after ENABLE: a step from home to 10 rad/s
     * in 1 ms is one no trajectory within the jerk limit makes (the step check refuses it). */
    assert_int_equal(fake_drive_init(&drive, &port, NODE, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    int32_t raw[4][3];
    memset(raw, 0, sizeof raw);
    raw[1][2] = (int32_t)ldexp(10.0, PM3R_WIRE_FB_DPHI);
    pm3r_can_frame f;
    fake_setpoint_raw(&f, 1u, 1000u, raw);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.cnt.bad_range, 0u);
    assert_int_equal(drive.cnt.setpoints, 1u);

    /* Wrench: force +-5000 N, point +-0.5 m, moment +-500 N*m. */
    streaming_drive();
    const double over_force[3] = {0.0, 5000.0 + ldexp(1.0, -PM3R_WIRE_FB_FORCE), 0.0};
    const double over_point[3] = {0.0, 0.0, -0.5 - ldexp(1.0, -PM3R_WIRE_FB_POINT)};
    const double over_moment[3] = {500.0 + ldexp(1.0, -PM3R_WIRE_FB_MOMENT), 0.0, 0.0};
    assert_int_equal(fake_wrench(&f, over_force, kZero, kZero), 0);
    expect_rejected(&f, C_BAD_RANGE, "force past 5000 N");
    assert_int_equal(fake_wrench(&f, kZero, over_point, kZero), 0);
    expect_rejected(&f, C_BAD_RANGE, "point past 0.5 m");
    assert_int_equal(fake_wrench(&f, kZero, kZero, over_moment), 0);
    expect_rejected(&f, C_BAD_RANGE, "moment past 500 N*m");
    const double at_force[3] = {5000.0, -5000.0, 5000.0};
    assert_int_equal(fake_wrench(&f, at_force, kZero, kZero), 0);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.wrench_active, 1u);
}

/* A machine with tighter limits than the DBC: the frame check uses the machine's. */
static void test_machine_limits(void **s)
{
    (void)s;
    pm3r_port p;
    pm3r_drive_config config;
    fake_port_alone(&port, &p, &config);
    pm3r_machine m = pm3r_machine_by_name("default")->machine;
    m.limits.phi_max = 0.25;
    assert_int_equal(pm3r_drive_init(&drive, &config, &m, &p), 0);
    assert_int_equal(pm3r_drive_start(&drive), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    fake_port_clear_tx(&port);
    const double over[3] = {0.0, 0.26, 0.0};
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, 0u, 0u, over, kZero, kZero, kZero), 0);
    expect_rejected(&f, C_BAD_RANGE, "phi_y 0.26 rad on a machine limited to 0.25");
}

static void test_time_and_sequence(void **s)
{
    (void)s;
    streaming_drive();
    /* The same time again, and a time before it: refused. */
    still_rejected(1u, 0u, C_REFUSED, "setpoint at the newest one's time");
    still_rejected(1u, 0xFFFFFF00u, C_REFUSED, "setpoint 256 us before the newest one");

    /* A gap: seq 0 then seq 3. Counted, flagged in the status it gets, and used (the status
     * answers seq 3 at its time). */
    send_still(3u, 1000u);
    assert_int_equal(drive.cnt.seq_gap, 1u);
    assert_int_equal(drive.cnt.setpoints, 2u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    struct pm3r_can_status_1_t st;
    assert_int_equal(fake_port_status(&port, PM3R_CAN_STATUS_1_FRAME_ID, 0u, &st), 0);
    assert_int_equal(st.seq, 3u);
    assert_int_equal(st.time_us, 1000u);
    assert_int_equal(st.flag_seq_gap, 1u);
    /* The next one in sequence: no flag. */
    send_still(4u, 2000u);
    assert_int_equal(fake_port_status(&port, PM3R_CAN_STATUS_1_FRAME_ID, 1u, &st), 0);
    assert_int_equal(st.flag_seq_gap, 0u);
    assert_int_equal(drive.cnt.seq_gap, 1u);
    /* Sequence wraps from 65535 to 0 without a gap. */
    streaming_drive();
    send_still(65535u, 1000u);
    send_still(0u, 2000u);
    assert_int_equal(drive.cnt.seq_gap, 1u); /* 0 -> 65535 is the one gap */
}

static void test_setpoints_when_not_enabled(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive, &port, NODE, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_port_clear_tx(&port);
    still_rejected(0u, 0u, C_REFUSED, "setpoint in IDLE");
}

static void test_unknown_and_foreign_ids(void **s)
{
    (void)s;
    streaming_drive();
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, 1u, 1000u, kZero, kZero, kZero, kZero), 0);
    const uint32_t unknown[] = {0x000u, 0x014u, 0x083u, 0x124u, 0x104u, 0x134u, 0x700u, 0x7FFu};
    for (size_t k = 0; k < sizeof unknown / sizeof unknown[0]; ++k) {
        pm3r_can_frame g = f;
        g.id = unknown[k];
        expect_rejected(&g, C_UNKNOWN_ID, "an ID not in the DBC");
    }
    pm3r_can_frame g = f;
    g.flags |= PM3R_CAN_FLAG_EXT; /* the setpoint's number, but a 29-bit ID */
    expect_rejected(&g, C_UNKNOWN_ID, "an extended ID");
    g = f;
    g.flags |= PM3R_CAN_FLAG_ERR;
    expect_rejected(&g, C_UNKNOWN_ID, "an error frame");

    /* Another node's command and the other drives' answers: ignored, not counted. */
    const uint32_t foreign[] = {PM3R_CAN_COMMAND_2_FRAME_ID, PM3R_CAN_COMMAND_3_FRAME_ID,
                                PM3R_CAN_STATUS_2_FRAME_ID, PM3R_CAN_HEARTBEAT_3_FRAME_ID,
                                PM3R_CAN_FAULT_2_FRAME_ID, PM3R_CAN_DECOMP_3_FRAME_ID,
                                PM3R_CAN_SERVO_2_FRAME_ID, PM3R_CAN_STATUS_1_FRAME_ID,
                                PM3R_CAN_COMPACT_3_FRAME_ID};
    for (size_t k = 0; k < sizeof foreign / sizeof foreign[0]; ++k) {
        fake_command(&g, NODE, PM3R_DRIVE_CMD_DISABLE, 0u, 0u, 9u);
        g.id = foreign[k];
        snapshot = drive;
        fake_send_frame(&drive, &port, &g);
        assert_memory_equal(&drive, &snapshot, sizeof drive);
    }
    assert_int_equal(port.tx_count, 0u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
}

/* A receive error from the port: pm3r_drive_poll reports it; frames queued after it are taken
 * by the next poll. */
static void test_receive_error(void **s)
{
    (void)s;
    streaming_drive();
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, 1u, 1000u, kZero, kZero, kZero, kZero), 0);
    assert_int_equal(fake_port_inject(&port, &f), 0);
    port.recv_error_pending = 1;
    assert_int_equal(pm3r_drive_poll(&drive), PM3R_PORT_ERR_IO);
    assert_int_equal(drive.cnt.setpoints, 1u);
    assert_int_equal(pm3r_drive_poll(&drive), 1);
    assert_int_equal(drive.cnt.setpoints, 2u);
    assert_int_equal(pm3r_drive_poll(&drive), 0);
}

/* One negative code, one meaning: a port's error handed on by pm3r_drive_poll is never one of
 * the drive's own, and each code has its own text. */
static void test_error_codes_distinct(void **s)
{
    (void)s;
    assert_int_equal(pm3r_drive_poll(NULL), PM3R_DRIVE_ERR_ARG);
    const int codes[] = {PM3R_DRIVE_ERR_ARG, PM3R_DRIVE_ERR_CONFIG, PM3R_DRIVE_ERR_MACHINE,
                         PM3R_DRIVE_ERR_VARIANT, PM3R_DRIVE_ERR_PORT, PM3R_DRIVE_ERR_STATE,
                         PM3R_PORT_ERR_AGAIN, PM3R_PORT_ERR_IO, PM3R_PORT_ERR_DOWN};
    const size_t n = sizeof codes / sizeof codes[0];
    for (size_t i = 0; i < n; ++i) {
        assert_true(codes[i] < 0);
        assert_string_not_equal(pm3r_drive_err_str(codes[i]), "unknown error");
        for (size_t j = 0; j < i; ++j) {
            assert_int_not_equal(codes[i], codes[j]);
            assert_string_not_equal(pm3r_drive_err_str(codes[i]), pm3r_drive_err_str(codes[j]));
        }
    }
    assert_non_null(strstr(pm3r_drive_err_str(PM3R_PORT_ERR_IO), "I/O"));
    assert_non_null(strstr(pm3r_drive_err_str(PM3R_PORT_ERR_AGAIN), "queue full"));
    assert_non_null(strstr(pm3r_drive_err_str(PM3R_DRIVE_ERR_CONFIG), "configuration"));
    assert_string_equal(pm3r_drive_err_str(-100), "unknown error");
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_counter_order),
               cmocka_unit_test(test_error_codes_distinct),
               cmocka_unit_test(test_bad_lengths),
               cmocka_unit_test(test_out_of_range),
               cmocka_unit_test(test_machine_limits),
               cmocka_unit_test(test_time_and_sequence),
               cmocka_unit_test(test_setpoints_when_not_enabled),
               cmocka_unit_test(test_unknown_and_foreign_ids),
               cmocka_unit_test(test_receive_error))
