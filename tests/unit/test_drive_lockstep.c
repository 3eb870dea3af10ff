/* test_drive_lockstep.c: lockstep mode. The same input frames give byte-identical output
 * frames on two fresh drives; a different clock changes nothing but the compute_ns field; the
 * frames for one setpoint come in the documented order; the control cycles run on the cycle
 * grid up to the setpoint's time and the status is the step at exactly that time, i.e. the core
 * evaluated on the setpoint itself (the float core run here directly on the decoded setpoint is
 * the oracle). */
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
#include "pm3r_ref.h"
#include "pm3r_wire.h"
#include "test_main.h"

static pm3r_drive drive_a, drive_b;
static fake_port port_a, port_b;

/* The script: modes, a wrench, ENABLE, 300 setpoints of coning with a sequence gap at 100, a
 * decomposition request at 150, a setpoint of bad length at 200 and one out of range at 250,
 * an unknown ID, and a DISABLE. Heartbeats fall due every 100 ms of drive time. */
static void play(pm3r_drive *d, fake_port *p)
{
    pm3r_can_frame f;
    fake_command(&f, 1u, PM3R_DRIVE_CMD_SET_MODE, PM3R_DRIVE_MODE_FEEDFORWARD, 0u, 1u);
    fake_send_frame(d, p, &f);
    const double force[3] = {0.0, 0.0, -20.0}, point[3] = {0.05, 0.0, 0.0}, moment[3] = {0.0, 0.3, 0.0};
    assert_int_equal(fake_wrench(&f, force, point, moment), 0);
    fake_send_frame(d, p, &f);
    fake_send_command(d, p, PM3R_DRIVE_CMD_ENABLE, 2u);
    uint16_t seq = 0u;
    for (uint32_t k = 0; k < 300u; ++k) {
        double v[4][3];
        fake_coning((double)k * 1e-3, v);
        if (k == 100u) {
            seq = (uint16_t)(seq + 2u);
        }
        if (k == 150u) {
            fake_send_command(d, p, PM3R_DRIVE_CMD_REQUEST_DECOMP, 3u);
        }
        assert_int_equal(fake_setpoint(&f, seq++, 1000u * k, v[0], v[1], v[2], v[3]), 0);
        if (k == 200u) {
            f.len = 48u;
        }
        if (k == 250u) {
            f.data[9] = 0x7F; /* phi_x's top byte: far past 0.5 rad */
        }
        fake_send_frame(d, p, &f);
        if (k == 260u) {
            f.id = 0x555u;
            fake_send_frame(d, p, &f);
        }
    }
    fake_send_command(d, p, PM3R_DRIVE_CMD_DISABLE, 4u);
}

static void start_pair(void)
{
    assert_int_equal(fake_drive_init(&drive_a, &port_a, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    assert_int_equal(fake_drive_init(&drive_b, &port_b, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
}

static void test_byte_identical(void **s)
{
    (void)s;
    start_pair();
    play(&drive_a, &port_a);
    play(&drive_b, &port_b);
    /* The script's answers: 298 accepted setpoints (two rejected), each with a status. */
    assert_int_equal(drive_a.cnt.setpoints, 298u);
    assert_int_equal(fake_port_count_id(&port_a, PM3R_CAN_STATUS_1_FRAME_ID), 298u);
    assert_int_equal(fake_port_count_id(&port_a, PM3R_CAN_DECOMP_1_FRAME_ID), 1u);
    /* Gaps: the jump at 100, and after each rejected setpoint (its number never arrived). */
    assert_int_equal(drive_a.cnt.seq_gap, 3u);
    assert_int_equal(drive_a.cnt.bad_length, 1u);
    assert_int_equal(drive_a.cnt.bad_range, 1u);
    assert_int_equal(drive_a.cnt.unknown_id, 1u);
    /* Byte for byte. */
    assert_int_equal(port_a.tx_count, port_b.tx_count);
    for (size_t i = 0; i < port_a.tx_count; ++i) {
        if (memcmp(&port_a.tx[i], &port_b.tx[i], sizeof port_a.tx[i]) != 0) {
            fail_msg("frame %zu (ID 0x%x) differs between the two runs", i, port_a.tx[i].id);
        }
    }
}

/* Another clock: the status frames differ in compute_ns only, every other frame not at all.
 * With the fake clock stepping by c ns per read and the drive reading it right before and
 * right after the core step, compute_ns is c. */
static void test_clock_only_changes_compute_time(void **s)
{
    (void)s;
    start_pair();
    port_b.clock_step_ns = 1700u;
    play(&drive_a, &port_a);
    play(&drive_b, &port_b);
    assert_int_equal(port_a.tx_count, port_b.tx_count);
    size_t statuses = 0;
    for (size_t i = 0; i < port_a.tx_count; ++i) {
        const pm3r_can_frame *fa = &port_a.tx[i], *fb = &port_b.tx[i];
        assert_int_equal(fa->id, fb->id);
        if (fa->id == PM3R_CAN_STATUS_1_FRAME_ID) {
            struct pm3r_can_status_1_t sa, sb;
            memset(&sa, 0, sizeof sa); /* padding too: the structs are compared whole */
            memset(&sb, 0, sizeof sb);
            assert_int_equal(pm3r_can_status_1_unpack(&sa, fa->data, fa->len), 0);
            assert_int_equal(pm3r_can_status_1_unpack(&sb, fb->data, fb->len), 0);
            assert_int_equal(sa.compute_ns, 1000u);
            assert_int_equal(sb.compute_ns, 1700u);
            sb.compute_ns = sa.compute_ns;
            assert_memory_equal(&sa, &sb, sizeof sa);
            ++statuses;
        } else {
            assert_memory_equal(fa, fb, sizeof *fa);
        }
    }
    assert_int_equal(statuses, 298u);
}

/* One setpoint's frames, in order: Status, Decomp, Heartbeat (the first heartbeat period ends
 * at 100 ms of drive time). */
static void test_frame_order(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive_a, &port_a, 3u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    pm3r_can_frame f;
    fake_command(&f, 3u, PM3R_DRIVE_CMD_SET_MODE, PM3R_DRIVE_MODE_FEEDFORWARD, 1u, 1u);
    fake_send_frame(&drive_a, &port_a, &f);
    fake_send_command(&drive_a, &port_a, PM3R_DRIVE_CMD_ENABLE, 2u);
    for (uint32_t k = 0; k <= 100u; ++k) {
        double v[4][3];
        fake_coning((double)k * 1e-3, v);
        assert_int_equal(fake_setpoint(&f, (uint16_t)k, 1000u * k, v[0], v[1], v[2], v[3]), 0);
        fake_port_clear_tx(&port_a);
        fake_send_frame(&drive_a, &port_a, &f);
        if (k < 100u) {
            assert_int_equal(port_a.tx_count, 2u);
        } else {
            assert_int_equal(port_a.tx_count, 3u);
            assert_int_equal(port_a.tx[2].id, PM3R_CAN_HEARTBEAT_3_FRAME_ID);
            struct pm3r_can_heartbeat_1_t hb;
            assert_int_equal(pm3r_can_heartbeat_1_unpack(&hb, port_a.tx[2].data, port_a.tx[2].len), 0);
            assert_int_equal(hb.time_us, 100000u);
            assert_int_equal(hb.cnt_setpoints, 101u);
        }
        assert_int_equal(port_a.tx[0].id, PM3R_CAN_STATUS_3_FRAME_ID);
        assert_int_equal(port_a.tx[1].id, PM3R_CAN_DECOMP_3_FRAME_ID);
    }
}

/* The cycle grid: cycles every 100 us from the first setpoint's time; a setpoint at t runs the
 * grid cycles before t and one step at t. Spacings 1000 us: 9 + 1 servo writes; 1050 us (off
 * the grid): the 10 grid cycles before it (100..1000) and the step at 1050; then a setpoint at
 * 2000: grid cycles 1100..1900 (9) and the step at 2000, a grid point, run once. */
static void test_cycle_grid(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive_a, &port_a, 1u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive_a, &port_a, PM3R_DRIVE_CMD_ENABLE, 2u);
    const uint32_t times[] = {0u, 1050u, 2000u, 3000u};
    const size_t writes[] = {1u, 11u, 10u, 10u};
    for (size_t k = 0; k < 4; ++k) {
        double v[4][3];
        fake_coning((double)times[k] * 1e-6, v);
        pm3r_can_frame f;
        assert_int_equal(fake_setpoint(&f, (uint16_t)k, times[k], v[0], v[1], v[2], v[3]), 0);
        const size_t before = port_a.servo_writes;
        fake_send_frame(&drive_a, &port_a, &f);
        if (port_a.servo_writes - before != writes[k]) {
            fail_msg("setpoint at %u us: %zu servo writes, want %zu", times[k], port_a.servo_writes - before,
                     writes[k]);
        }
        struct pm3r_can_status_1_t st;
        assert_int_equal(fake_port_status(&port_a, PM3R_CAN_STATUS_1_FRAME_ID, k, &st), 0);
        assert_int_equal(st.time_us, times[k]);
    }
}

/* The status at a setpoint's time is the core on that very setpoint: the float core run here on
 * the setpoint as the drive decodes it (raw * 2^-fb, to float) gives the same q, qd, qdd, tau
 * and power, LSB for LSB. */
static void test_status_is_the_knot(void **s)
{
    (void)s;
    assert_int_equal(fake_drive_init(&drive_a, &port_a, 2u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive_a, &port_a, PM3R_DRIVE_CMD_ENABLE, 2u);
    pm3r_params_f32 params;
    assert_int_equal(pm3r_machine_to_f32(&pm3r_machine_by_name("default")->machine, &params), 0);
    static pm3r_instance_f32 core;
    assert_int_equal(pm3r_init_f32(&core, &params), PM3R_OK);
    const int fb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI, PM3R_WIRE_FB_DDDPHI};
    /* 0.2 s of coning at 4 ms (within the 5 ms watchdog), as a real stream: its steps pass the
     * step check. */
    for (uint32_t k = 0; k < 50u; ++k) {
        double v[4][3];
        fake_coning(0.004 * (double)k, v);
        pm3r_can_frame f;
        assert_int_equal(fake_setpoint(&f, (uint16_t)k, 4000u * k, v[0], v[1], v[2], v[3]), 0);
        fake_send_frame(&drive_a, &port_a, &f);
        struct pm3r_can_setpoint_t sp;
        assert_int_equal(pm3r_can_setpoint_unpack(&sp, f.data, f.len), 0);
        const int32_t raw[4][3] = {{sp.phi_x, sp.phi_y, sp.phi_z}, {sp.dphi_x, sp.dphi_y, sp.dphi_z},
                                   {sp.ddphi_x, sp.ddphi_y, sp.ddphi_z}, {sp.dddphi_x, sp.dddphi_y, sp.dddphi_z}};
        pm3r_setpoint_f32 in;
        float *dst[4] = {in.phi, in.dphi, in.ddphi, in.dddphi};
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                dst[q][i] = (float)ldexp((double)raw[q][i], -fb[q]);
            }
        }
        pm3r_ff_f32 out;
        assert_int_equal(pm3r_ff_step_f32(&core, &in, NULL, &out), PM3R_OK);
        struct pm3r_can_status_1_t st;
        assert_int_equal(fake_port_status(&port_a, PM3R_CAN_STATUS_2_FRAME_ID, k, &st), 0);
        /* Chain 2 (index 1); the wire values rounded to nearest from the float results. */
        assert_int_equal(st.q, (int32_t)lrint(ldexp((double)out.kin.q[1], PM3R_WIRE_FB_Q)));
        assert_int_equal(st.qd, (int32_t)lrint(ldexp((double)out.kin.qd[1], PM3R_WIRE_FB_QD)));
        assert_int_equal(st.qdd, (int32_t)lrint(ldexp((double)out.kin.qdd[1], PM3R_WIRE_FB_QDD)));
        assert_int_equal(st.tau, (int32_t)lrint(ldexp((double)out.tau[1], PM3R_WIRE_FB_TAU)));
        assert_int_equal(st.power, (int32_t)lrint(ldexp((double)out.power[1], PM3R_WIRE_FB_POWER)));
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_byte_identical),
               cmocka_unit_test(test_clock_only_changes_compute_time),
               cmocka_unit_test(test_frame_order),
               cmocka_unit_test(test_cycle_grid),
               cmocka_unit_test(test_status_is_the_knot))
