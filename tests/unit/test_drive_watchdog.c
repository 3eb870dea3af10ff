/* test_drive_watchdog.c: real-time mode and the watchdog, through the fake port with the test
 * as the cycle timer (pm3r_drive_tick). Default config: cycle 100 us, watchdog 5000 us.
 * Expected times follow from pm3r_drive.h's rules, worked out in each test's comment; the safe
 * output is the one documented there (servo on and holding theta, omega 0, tau 0). */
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

static pm3r_drive drive, other;
static fake_port port, other_port;

static void inject_setpoint(pm3r_drive *d, fake_port *p, uint16_t seq, uint32_t t_us)
{
    double v[4][3];
    fake_coning((double)t_us * 1e-6, v);
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, v[0], v[1], v[2], v[3]), 0);
    fake_send_frame(d, p, &f);
}

static void realtime_enabled(void)
{
    assert_int_equal(fake_drive_init(&drive, &port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    fake_port_clear_tx(&port);
}

static struct pm3r_can_status_1_t status_at(size_t index)
{
    struct pm3r_can_status_1_t st;
    assert_int_equal(fake_port_status(&port, PM3R_CAN_STATUS_1_FRAME_ID, index, &st), 0);
    return st;
}

/* The first Fault frame: a watchdog fault at time_us (drive time), detail us past the newest
 * setpoint. */
static struct pm3r_can_fault_1_t watchdog_fault(uint32_t time_us, int32_t detail)
{
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
    assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(ft.time_us, time_us);
    assert_int_equal(ft.detail, detail);
    return ft;
}

/* Five setpoints streamed ahead (t = 0 .. 4000 us), then silence. The cycles run at 0, 100, ...:
 * each setpoint is reported by the cycle at its time (its own values, on the grid). From 4100 on
 * no setpoint lies at or after the cycle: each such cycle holds the newest one (an underrun)
 * until the drive clock is more than 5000 us past it: at 9100 us, 5100 us past, the fault. So
 * 51 underrun cycles (4100 .. 9100), a Fault frame at 9100 with detail 5100, and the servo
 * holding the angle of the last valid step (the cycle at 9000, which held the setpoint at 4000). */
static void test_stream_stops(void **s)
{
    (void)s;
    realtime_enabled();
    for (uint16_t k = 0; k < 5u; ++k) {
        inject_setpoint(&drive, &port, k, 1000u * k);
    }
    float theta_last_valid = 0.0f;
    for (int n = 0; n <= 200; ++n) {
        if (drive.state == PM3R_DRIVE_ENABLED) {
            theta_last_valid = port.servo.theta;
        }
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
        if (n < 91) {
            assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        }
    }
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(drive.cnt.underrun, 51u);
    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 5u);
    for (size_t k = 0; k < 5u; ++k) {
        const struct pm3r_can_status_1_t st = status_at(k);
        assert_int_equal(st.seq, k);
        assert_int_equal(st.time_us, 1000u * k);
        assert_int_equal(st.state, PM3R_DRIVE_ENABLED);
    }
    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 1u);
    const struct pm3r_can_fault_1_t ft = watchdog_fault(9100u, 5100);
    assert_int_equal(ft.seq, 4u);
    assert_int_equal(ft.state_before, PM3R_DRIVE_ENABLED);
    assert_int_equal(ft.core_status, 0);
    /* The safe output, written at once and at every cycle after. */
    assert_int_equal(port.servo.hold, 1);
    assert_int_equal(port.servo.active, 1);
    assert_true(port.servo.tau == 0.0f);
    assert_true(port.servo.omega == 0.0f);
    assert_true(port.servo.theta == theta_last_valid);
    /* Heartbeats go on in FAULT, every 100 ms of drive time, saying so. */
    for (int n = 0; n < 1000; ++n) {
        (void)pm3r_drive_tick(&drive);
    }
    const size_t hbs = fake_port_count_id(&port, PM3R_CAN_HEARTBEAT_1_FRAME_ID);
    assert_true(hbs >= 1u);
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(&port, PM3R_CAN_HEARTBEAT_1_FRAME_ID, hbs - 1u, &hb), 0);
    assert_int_equal(hb.state, PM3R_DRIVE_FAULT);
    assert_int_equal(hb.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(hb.cnt_underrun, 51u);
    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 5u);
}

/* ENABLE and no setpoint: the drive clock ran 0, 100, 200 in IDLE (three ticks), ENABLE came
 * at drive time 200; the cycles from 300 on give the safe output, and the one at 5300 (5100 us
 * after the ENABLE) faults. */
static void test_no_first_setpoint(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive, &port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME), 0);
    for (int n = 0; n < 3; ++n) {
        (void)pm3r_drive_tick(&drive);
        assert_int_equal(port.servo.active, 0);
    }
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    for (int n = 0; n < 50; ++n) {
        (void)pm3r_drive_tick(&drive);
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        assert_int_equal(port.servo.hold, 1);
        assert_true(port.servo.tau == 0.0f);
    }
    (void)pm3r_drive_tick(&drive);
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    (void)watchdog_fault(5300u, 5100);
}

/* A late setpoint: two setpoints (0, 1000), cycles to 1500 (five underruns, 1100 .. 1500), then
 * the setpoint at 2000 arrives: the stream goes on, and its status (at the cycle at 2000)
 * carries the underrun flag; the next one does not. */
static void test_underrun_flag(void **s)
{
    (void)s;
    realtime_enabled();
    inject_setpoint(&drive, &port, 0u, 0u);
    inject_setpoint(&drive, &port, 1u, 1000u);
    for (int n = 0; n <= 15; ++n) {
        (void)pm3r_drive_tick(&drive);
    }
    assert_int_equal(drive.cnt.underrun, 5u);
    inject_setpoint(&drive, &port, 2u, 2000u);
    inject_setpoint(&drive, &port, 3u, 3000u);
    for (int n = 16; n <= 30; ++n) {
        (void)pm3r_drive_tick(&drive);
    }
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 4u);
    assert_int_equal(status_at(1).flag_underrun, 0u);
    assert_int_equal(status_at(2).seq, 2u);
    assert_int_equal(status_at(2).flag_underrun, 1u);
    assert_int_equal(status_at(3).flag_underrun, 0u);
    assert_int_equal(drive.cnt.underrun, 5u);
}

/* The same stream in both modes: the real-time drive, fed three setpoints ahead, reports at
 * each setpoint's time the same status frames as the lockstep drive (both step on the
 * setpoint itself there, and both read the clock twice around that core call). */
static void test_realtime_matches_lockstep(void **s)
{
    (void)s;
    realtime_enabled();
    assert_int_equal(fake_drive_init(&other, &other_port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&other, &other_port, PM3R_DRIVE_CMD_ENABLE, 1u);
    fake_port_clear_tx(&other_port);
    const uint16_t n_setpoints = 60u;
    uint16_t sent = 0u;
    for (uint32_t n = 0; n < 10u * (n_setpoints - 3u); ++n) {
        /* Keep three setpoints ahead of the drive clock. */
        while (sent < n_setpoints && 1000u * sent <= drive.next_cycle_us + 3000u) {
            inject_setpoint(&drive, &port, sent, 1000u * sent);
            inject_setpoint(&other, &other_port, sent, 1000u * sent);
            ++sent;
        }
        (void)pm3r_drive_tick(&drive);
    }
    assert_int_equal(drive.cnt.underrun, 0u);
    const size_t reported = fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID);
    assert_int_equal(reported, n_setpoints - 3u);
    for (size_t k = 0; k < reported; ++k) {
        const pm3r_can_frame *a = fake_port_find_id(&port, PM3R_CAN_STATUS_1_FRAME_ID, k);
        const pm3r_can_frame *b = fake_port_find_id(&other_port, PM3R_CAN_STATUS_1_FRAME_ID, k);
        assert_non_null(b);
        assert_memory_equal(a->data, b->data, a->len);
    }
}

/* The buffer holds PM3R_DRIVE_KNOTS setpoints: one more ahead of the clock is refused. */
static void test_buffer_full(void **s)
{
    (void)s;
    realtime_enabled();
    for (uint16_t k = 0; k < PM3R_DRIVE_KNOTS; ++k) {
        inject_setpoint(&drive, &port, k, 1000u * k);
    }
    assert_int_equal(drive.cnt.refused, 0u);
    inject_setpoint(&drive, &port, PM3R_DRIVE_KNOTS, 1000u * PM3R_DRIVE_KNOTS);
    assert_int_equal(drive.cnt.refused, 1u);
    assert_int_equal(drive.cnt.setpoints, PM3R_DRIVE_KNOTS);
}

/* Lockstep: a setpoint more than the watchdog after the previous one is a hole in the stream:
 * WATCHDOG fault, detail the step (6000 us), and the status answering it says FAULT. */
static void test_lockstep_hole(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive, &port, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    inject_setpoint(&drive, &port, 0u, 0u);
    inject_setpoint(&drive, &port, 1u, 5000u); /* exactly the watchdog: allowed */
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    fake_port_clear_tx(&port);
    inject_setpoint(&drive, &port, 2u, 11000u);
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    assert_int_equal(port.tx_count, 2u);
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(pm3r_can_fault_1_unpack(&ft, port.tx[0].data, port.tx[0].len), 0);
    assert_int_equal(port.tx[0].id, PM3R_CAN_FAULT_1_FRAME_ID);
    assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(ft.detail, 6000);
    const struct pm3r_can_status_1_t st = status_at(0);
    assert_int_equal(st.seq, 2u);
    assert_int_equal(st.state, PM3R_DRIVE_FAULT);
    assert_int_equal(st.fault, PM3R_DRIVE_FAULT_WATCHDOG);
    assert_int_equal(st.tau_cmd, 0);
    /* Ticks are for real-time mode only. */
    assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_ERR_STATE);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_stream_stops),
               cmocka_unit_test(test_no_first_setpoint),
               cmocka_unit_test(test_underrun_flag),
               cmocka_unit_test(test_realtime_matches_lockstep),
               cmocka_unit_test(test_buffer_full),
               cmocka_unit_test(test_lockstep_hole))
