/* test_drive_power.c: the power stage's fault (pm3r_port_axis.fault, fault POWER_STAGE). A
 * fault reported mid-stream stops the drive in the next control cycle: state FAULT with fault
 * POWER_STAGE, the power stage's code as the Fault frame's detail, zero torque out, and the
 * Status and Heartbeat say so; ENABLE is refused while the power stage still reports it; a
 * real-time drive in IDLE sees it on its own cycles. Also the ports' side: the Linux port's
 * fault() and its torque in the plant bus's unit. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_port_linux.h"
#include "test_main.h"

static pm3r_drive drive;
static fake_port port;

/* A power stage's own code, as a driver chip's fault register might read (any nonzero). */
#define POWER_CODE 0x35

/* A setpoint of the platform at rest, tilted 0.1 rad about x: the axes carry gravity. */
static void tilted_setpoint(uint16_t seq, uint32_t t_us)
{
    static const double phi[3] = {0.1, 0.0, 0.0}, zero[3] = {0.0, 0.0, 0.0};
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, phi, zero, zero, zero), 0);
    fake_send_frame(&drive, &port, &f);
}

static struct pm3r_can_status_1_t last_status(void)
{
    struct pm3r_can_status_1_t st;
    assert_int_equal(fake_port_status(&port, PM3R_CAN_STATUS_1_FRAME_ID, FAKE_LAST, &st), 0);
    return st;
}

/* Lockstep, open loop, both variants: ten setpoints of a tilted platform stream with torque;
 * the power stage faults before the eleventh, whose first cycle stops the drive. */
static void test_mid_stream(void **s)
{
    (void)s;
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_drive_init(&drive, &port, 1u, v ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32,
                                         PM3R_DRIVE_LOCKSTEP),
                         0);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
        for (uint16_t k = 0; k < 10u; ++k) {
            tilted_setpoint(k, 1000u * k);
        }
        /* The premise: a torque was being written, and the power stage was read every cycle. */
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        assert_true(drive.servo.tau_raw != 0);
        const struct pm3r_can_status_1_t before = last_status();
        assert_int_equal(before.fault, PM3R_DRIVE_FAULT_NONE);
        assert_true(before.tau_cmd != 0);
        const size_t reads = port.power_reads;
        assert_true(reads >= 9u * 10u);

        port.power_fault = POWER_CODE;
        fake_port_clear_tx(&port);
        tilted_setpoint(10u, 10000u);
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_POWER_STAGE);
        /* One Fault frame, naming the code, raised at the first cycle after setpoint 9. */
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 1u);
        struct pm3r_can_fault_1_t ft;
        assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID, 0u, &ft), 0);
        assert_int_equal(ft.fault, 7u); /* the DBC's POWER_STAGE */
        assert_int_equal(ft.detail, POWER_CODE);
        assert_int_equal(ft.state_before, PM3R_DRIVE_ENABLED);
        assert_int_equal(ft.time_us, 9100u);
        /* Zero torque out, the safe output (theta held, no speed). */
        assert_int_equal(drive.servo.tau_raw, 0);
        assert_true(drive.servo.tau == 0.0f);
        assert_int_equal(drive.servo.omega_raw, 0);
        assert_int_equal(drive.servo.hold, 1u);
        assert_int_equal(port.servo.tau_raw, 0);
        const struct pm3r_can_status_1_t st = last_status();
        assert_int_equal(st.seq, 10u);
        assert_int_equal(st.state, PM3R_DRIVE_FAULT);
        assert_int_equal(st.fault, 7u);
        assert_int_equal(st.tau_cmd, 0);

        /* CLEAR_FAULT goes to IDLE; ENABLE finds the power stage still faulted and faults
         * again (refused, a new Fault frame) instead of enabling. */
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_CLEAR_FAULT, 2u);
        assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 3u);
        assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
        assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_POWER_STAGE);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID), 2u);
        struct pm3r_can_heartbeat_1_t hb;
        assert_int_equal(fake_port_heartbeat(&port, PM3R_CAN_HEARTBEAT_1_FRAME_ID, FAKE_LAST, &hb), 0);
        assert_int_equal(hb.fault, 7u);
        assert_int_equal(hb.last_result, PM3R_DRIVE_RESULT_REFUSED_STATE);

        /* The power stage back: cleared and enabled as usual. */
        port.power_fault = 0;
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_CLEAR_FAULT, 4u);
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 5u);
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    }
}

/* Real time: an IDLE drive reads the power stage every cycle and faults on its own. */
static void test_idle_realtime(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive, &port, 2u, PM3R_DRIVE_F32, PM3R_DRIVE_REALTIME), 0);
    for (int k = 0; k < 5; ++k) {
        assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    }
    assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
    assert_int_equal(port.power_reads, 5u);
    port.power_fault = -2; /* any nonzero code, negative too */
    assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(fake_port_fault(&port, PM3R_CAN_FAULT_1_FRAME_ID + 1u, 0u, &ft), 0);
    assert_int_equal(ft.fault, 7u);
    assert_int_equal(ft.detail, -2);
    assert_int_equal(ft.state_before, PM3R_DRIVE_IDLE);
    /* In FAULT the power stage is not read again: the fault is raised once. */
    assert_int_equal(pm3r_drive_tick(&drive), PM3R_DRIVE_OK);
    assert_int_equal(port.power_reads, 6u);
    assert_int_equal(fake_port_count_id(&port, PM3R_CAN_FAULT_1_FRAME_ID + 1u), 1u);
}

/* A port without the power stage's fault, or without servo_write, is refused. */
static void test_required(void **s)
{
    (void)s;
    pm3r_port p;
    pm3r_drive_config c;
    fake_port_alone(&port, &p, &c);
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;
    for (int k = 0; k < 2; ++k) {
        pm3r_port missing = p;
        if (k == 0) {
            missing.axis.fault = NULL;
        } else {
            missing.axis.servo_write = NULL;
        }
        assert_int_equal(pm3r_drive_init(&drive, &c, m, &missing), PM3R_DRIVE_ERR_PORT);
    }
    assert_int_equal(pm3r_drive_init(&drive, &c, m, &p), PM3R_DRIVE_OK);
}

/* The Linux port: fault() reads its power_fault; its torque goes to the plant bus in 2^-24
 * N*m, the port's 2^-27 rounded to nearest, halves up: by hand, 8 -> 1, 4 -> 1, 3 -> 0,
 * -4 -> 0, -5 -> -1, 2^31 - 1 -> 2^28. */
static void test_linux_port(void **s)
{
    (void)s;
    static pm3r_linux_can can = {.fd = -1, .plant_fd = -1};
    pm3r_port p;
    pm3r_linux_port(&can, &p);
    assert_non_null(p.axis.fault);
    assert_int_equal(p.axis.fault(p.axis.context), 0);
    can.power_fault = 9;
    assert_int_equal(p.axis.fault(p.axis.context), 9);
    const int32_t in[] = {8, 4, 3, -4, -5, INT32_MAX, 0};
    const int32_t want[] = {1, 1, 0, 0, -1, 268435456, 0};
    for (size_t k = 0; k < sizeof in / sizeof in[0]; ++k) {
        assert_int_equal(pm3r_plant_tau_from_port(in[k]), want[k]);
    }
    assert_int_equal(PM3R_TORQUE_FB, 27);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_mid_stream),
               cmocka_unit_test(test_idle_realtime),
               cmocka_unit_test(test_required),
               cmocka_unit_test(test_linux_port))
