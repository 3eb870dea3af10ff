/* test_drive_state.c: the drive's state machine through the fake port: boot -> idle ->
 * enabled -> fault -> clear -> idle, every command in every state against the table of
 * pm3r_drive.h, the safe output after a core refusal, the output modes, and init refusals that
 * leave the drive untouched. Expected values come from pm3r_drive.h's specification (the
 * transition table is written out below by hand) and, for the core's verdict, from the
 * reference (pm3r_vec_expected). */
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
#include "vectors.h"

static const double kPi = 3.14159265358979323846;

#define NODE 2u /* not node 1, so that the base + node IDs are exercised */
#define ID(first) ((first) - 1u + NODE)

static pm3r_drive drive;
static fake_port port;

static struct pm3r_can_heartbeat_1_t last_heartbeat(void)
{
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(&port, ID(PM3R_CAN_HEARTBEAT_1_FRAME_ID), FAKE_LAST, &hb), 0);
    return hb;
}

static struct pm3r_can_status_1_t last_status(void)
{
    struct pm3r_can_status_1_t st;
    assert_int_equal(fake_port_status(&port, ID(PM3R_CAN_STATUS_1_FRAME_ID), FAKE_LAST, &st), 0);
    return st;
}

static void send_setpoint(uint16_t seq, uint32_t t_us, const double phi[3])
{
    static const double zero[3] = {0.0, 0.0, 0.0};
    pm3r_can_frame f;
    assert_int_equal(fake_setpoint(&f, seq, t_us, phi, zero, zero, zero), 0);
    fake_send_frame(&drive, &port, &f);
}

/* A pose the frame checks accept (|phi| <= 0.5 rad) and the core refuses: yaw 0.45 rad, past
 * the direct singularity the built-in singularity_approach trajectory crosses at 0.42 rad. The
 * code it must give is the reference's verdict there. */
static const double kBadPose[3] = {0.0, 0.0, 0.45};

static int bad_pose_verdict(void)
{
    pm3r_ref_params params;
    assert_int_equal(pm3r_vec_load_params(PM3R_TOP, PM3R_VEC_DEFAULT_PARAMS, &params), 0);
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    memcpy(in.phi, kBadPose, sizeof in.phi);
    pm3r_ref_output out;
    pm3r_vec_margin margin;
    const int verdict = pm3r_vec_expected(&params, &in, &out, &margin);
    assert_true(verdict < 0); /* the premise: the guard refuses this pose */
    return verdict;
}

/* Brings a fresh drive to a state. FAULT: ENABLE, then the bad pose as the first setpoint. */
static void drive_in_state(pm3r_drive_state state)
{
    if (state == PM3R_DRIVE_BOOT) {
        pm3r_port p;
        pm3r_drive_config config;
        fake_port_alone(&port, &p, &config);
        config.node = NODE;
        assert_int_equal(pm3r_drive_init(&drive, &config, &pm3r_machine_by_name("default")->machine, &p),
                         PM3R_DRIVE_OK);
        return;
    }
    assert_int_equal(fake_drive_init(&drive, &port, NODE, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP), 0);
    if (state == PM3R_DRIVE_ENABLED || state == PM3R_DRIVE_FAULT) {
        fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    }
    if (state == PM3R_DRIVE_FAULT) {
        send_setpoint(0u, 0u, kBadPose);
    }
    assert_int_equal(drive.state, state);
}

static void test_boot_to_idle(void **s)
{
    (void)s;
    drive_in_state(PM3R_DRIVE_BOOT);
    assert_int_equal(drive.state, PM3R_DRIVE_BOOT);
    assert_int_equal(port.tx_count, 0u);
    assert_int_equal(pm3r_drive_start(&drive), PM3R_DRIVE_OK);
    assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
    /* The boot heartbeat, from this node, at its ID. */
    assert_int_equal(port.tx_count, 1u);
    assert_int_equal(port.tx[0].id, ID(PM3R_CAN_HEARTBEAT_1_FRAME_ID));
    assert_int_equal(port.tx[0].len, PM3R_CAN_HEARTBEAT_1_LENGTH);
    assert_true((port.tx[0].flags & PM3R_CAN_FLAG_FD) != 0u);
    const struct pm3r_can_heartbeat_1_t hb = last_heartbeat();
    assert_int_equal(hb.state, PM3R_DRIVE_IDLE);
    assert_int_equal(hb.node, NODE);
    assert_int_equal(hb.variant, PM3R_DRIVE_F32);
    assert_int_equal(hb.fault, PM3R_DRIVE_FAULT_NONE);
    /* IDLE: the servo is off. */
    assert_int_equal(port.servo.active, 0);
    /* A second start is refused. */
    assert_int_equal(pm3r_drive_start(&drive), PM3R_DRIVE_ERR_STATE);
    assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
}

static void test_full_cycle(void **s)
{
    (void)s;
    const double home[3] = {0.0, 0.0, 0.0};
    drive_in_state(PM3R_DRIVE_IDLE);

    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 11u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    struct pm3r_can_heartbeat_1_t hb = last_heartbeat();
    assert_int_equal(hb.last_command, PM3R_DRIVE_CMD_ENABLE);
    assert_int_equal(hb.last_result, PM3R_DRIVE_RESULT_OK);
    assert_int_equal(hb.token, 11u);
    assert_int_equal(hb.state, PM3R_DRIVE_ENABLED);

    /* One setpoint at home: a status, the servo following. Home q = 0.30 - sqrt(0.06) m
     * (docs/model.md's hand-derived case), theta = 2 pi q / lead with lead 5 mm. */
    send_setpoint(0u, 0u, home);
    struct pm3r_can_status_1_t st = last_status();
    assert_int_equal(st.state, PM3R_DRIVE_ENABLED);
    assert_int_equal(st.seq, 0u);
    const double q_home = 0.30 - sqrt(0.06);
    assert_true(fabs(ldexp((double)st.q, -PM3R_WIRE_FB_Q) - q_home) < 1e-7);
    const float theta_home = port.servo.theta;
    assert_true(fabs((double)theta_home - 2.0 * kPi * q_home / 0.005) < 1e-4);
    assert_int_equal(port.servo.active, 1);
    assert_int_equal(port.servo.hold, 0);

    /* DISABLE, ENABLE, then a setpoint the core refuses: FAULT with the core's code. */
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_DISABLE, 12u);
    assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
    assert_int_equal(port.servo.active, 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 13u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    fake_port_clear_tx(&port);
    send_setpoint(1u, 1000u, kBadPose);
    const int verdict = bad_pose_verdict();
    assert_int_equal(drive.state, PM3R_DRIVE_FAULT);
    assert_int_equal(drive.fault, PM3R_DRIVE_FAULT_CORE);
    assert_int_equal(drive.core_status, verdict);
    /* Frames: the Fault, then the status answering the setpoint. */
    assert_int_equal(port.tx_count, 2u);
    assert_int_equal(port.tx[0].id, ID(PM3R_CAN_FAULT_1_FRAME_ID));
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(pm3r_can_fault_1_unpack(&ft, port.tx[0].data, port.tx[0].len), 0);
    assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_CORE);
    assert_int_equal(ft.core_status, verdict);
    assert_int_equal(ft.state_before, PM3R_DRIVE_ENABLED);
    assert_int_equal(ft.seq, 1u);
    assert_int_equal(ft.time_us, 1000u);
    assert_int_equal(port.tx[1].id, ID(PM3R_CAN_STATUS_1_FRAME_ID));
    st = last_status();
    assert_int_equal(st.state, PM3R_DRIVE_FAULT);
    assert_int_equal(st.fault, PM3R_DRIVE_FAULT_CORE);
    /* The safe output: theta held at its last valid value, no speed, no torque; the status
     * reports no torque and the held q. */
    assert_int_equal(port.servo.hold, 1);
    assert_int_equal(port.servo.active, 1);
    assert_true(port.servo.tau == 0.0f);
    assert_true(port.servo.omega == 0.0f);
    assert_true(port.servo.theta == theta_home);
    assert_int_equal(st.tau, 0);
    assert_int_equal(st.tau_cmd, 0);
    assert_int_equal(st.omega_cmd, 0);
    assert_true(fabs(ldexp((double)st.q, -PM3R_WIRE_FB_Q) - q_home) < 1e-7);

    /* Setpoints are refused in FAULT: counted, nothing sent. */
    fake_port_clear_tx(&port);
    const uint32_t refused = drive.cnt.refused;
    send_setpoint(2u, 2000u, home);
    assert_int_equal(drive.cnt.refused, refused + 1u);
    assert_int_equal(port.tx_count, 0u);

    /* CLEAR_FAULT: back to IDLE, fault cleared; ENABLE works again. */
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_CLEAR_FAULT, 14u);
    assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
    hb = last_heartbeat();
    assert_int_equal(hb.state, PM3R_DRIVE_IDLE);
    assert_int_equal(hb.fault, PM3R_DRIVE_FAULT_NONE);
    assert_int_equal(hb.core_status, 0);
    assert_int_equal(hb.last_result, PM3R_DRIVE_RESULT_OK);
    assert_int_equal(port.servo.active, 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 15u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    send_setpoint(3u, 3000u, home);
    assert_int_equal(last_status().state, PM3R_DRIVE_ENABLED);
}

/* The table of pm3r_drive.h, by hand: ok[state][command], and the state after an accepted
 * command. States BOOT, IDLE, ENABLED, FAULT; commands PING .. REQUEST_DECOMP. */
static const int kAllowed[4][6] = {
    /*            PING ENABLE DISABLE CLEAR SET_MODE REQ_DECOMP */
    /* BOOT */    {1, 0, 0, 0, 0, 0},
    /* IDLE */    {1, 1, 0, 0, 1, 0},
    /* ENABLED */ {1, 0, 1, 0, 0, 1},
    /* FAULT */   {1, 0, 0, 1, 0, 0},
};
static const pm3r_drive_state kNext[4][6] = {
    {PM3R_DRIVE_BOOT, PM3R_DRIVE_BOOT, PM3R_DRIVE_BOOT, PM3R_DRIVE_BOOT, PM3R_DRIVE_BOOT, PM3R_DRIVE_BOOT},
    {PM3R_DRIVE_IDLE, PM3R_DRIVE_ENABLED, PM3R_DRIVE_IDLE, PM3R_DRIVE_IDLE, PM3R_DRIVE_IDLE, PM3R_DRIVE_IDLE},
    {PM3R_DRIVE_ENABLED, PM3R_DRIVE_ENABLED, PM3R_DRIVE_IDLE, PM3R_DRIVE_ENABLED, PM3R_DRIVE_ENABLED,
     PM3R_DRIVE_ENABLED},
    {PM3R_DRIVE_FAULT, PM3R_DRIVE_FAULT, PM3R_DRIVE_FAULT, PM3R_DRIVE_IDLE, PM3R_DRIVE_FAULT, PM3R_DRIVE_FAULT},
};

static void test_command_table(void **s)
{
    (void)s;
    for (int st = 0; st < 4; ++st) {
        for (unsigned cmd = 0; cmd < 6u; ++cmd) {
            drive_in_state((pm3r_drive_state)st);
            const uint32_t refused = drive.cnt.refused;
            fake_port_clear_tx(&port);
            fake_send_command(&drive, &port, cmd, 40u + cmd);
            const int ok = kAllowed[st][cmd];
            assert_int_equal(drive.state, kNext[st][cmd]);
            assert_int_equal(drive.cnt.refused, refused + (ok ? 0u : 1u));
            /* Every command is acknowledged, with its result and token. */
            assert_int_equal(fake_port_count_id(&port, ID(PM3R_CAN_HEARTBEAT_1_FRAME_ID)), 1u);
            const struct pm3r_can_heartbeat_1_t hb = last_heartbeat();
            assert_int_equal(hb.last_command, cmd);
            assert_int_equal(hb.token, 40u + cmd);
            assert_int_equal(hb.last_result, ok ? PM3R_DRIVE_RESULT_OK : PM3R_DRIVE_RESULT_REFUSED_STATE);
            assert_int_equal(hb.state, kNext[st][cmd]);
            assert_int_equal(hb.cnt_refused, drive.cnt.refused);
        }
    }
}

static void test_invalid_command(void **s)
{
    (void)s;
    drive_in_state(PM3R_DRIVE_IDLE);
    pm3r_can_frame f;
    /* A command value past the table, and an output mode past its range. */
    const unsigned bad[2][2] = {{PM3R_DRIVE_CMD_REQUEST_STATUS + 1u, 0u},
                                {PM3R_DRIVE_CMD_SET_MODE, 2u}};
    for (int k = 0; k < 2; ++k) {
        const pm3r_drive before = drive;
        fake_command(&f, NODE, bad[k][0], bad[k][1], 0u, 77u);
        fake_send_frame(&drive, &port, &f);
        assert_int_equal(drive.state, PM3R_DRIVE_IDLE);
        assert_int_equal(drive.output_mode, before.output_mode);
        assert_int_equal(drive.cnt.bad_range, before.cnt.bad_range + 1u);
        const struct pm3r_can_heartbeat_1_t hb = last_heartbeat();
        assert_int_equal(hb.last_result, PM3R_DRIVE_RESULT_INVALID);
        assert_int_equal(hb.token, 77u);
    }
}

/* POSITION mode: the servo gets no torque, the status still reports the core's. At home the
 * torque is the gravity part alone (docs/model.md invariant 4), which is not zero. */
static void test_position_mode(void **s)
{
    (void)s;
    const double home[3] = {0.0, 0.0, 0.0};
    drive_in_state(PM3R_DRIVE_IDLE);
    pm3r_can_frame f;
    fake_command(&f, NODE, PM3R_DRIVE_CMD_SET_MODE, PM3R_DRIVE_MODE_POSITION, 0u, 5u);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.output_mode, PM3R_DRIVE_MODE_POSITION);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 6u);
    send_setpoint(0u, 0u, home);
    const struct pm3r_can_status_1_t st = last_status();
    assert_int_equal(st.output_mode, PM3R_DRIVE_MODE_POSITION);
    assert_true(st.tau != 0);
    assert_int_equal(st.tau_cmd, 0);
    assert_true(port.servo.tau == 0.0f);
    assert_int_equal(port.servo.active, 1);
}

static void test_init_refusals(void **s)
{
    (void)s;
    pm3r_port p;
    fake_port_init(&port, &p);
    pm3r_drive_config good;
    pm3r_drive_config_default(&good);
    const pm3r_machine *m = &pm3r_machine_by_name("default")->machine;

    static pm3r_drive pattern;
    memset(&pattern, 0xA5, sizeof pattern);
    struct init_case {
        const char *what;
        pm3r_drive_config config;
        int expect;
    } cases[12];
    size_t n = 0;
    pm3r_drive_config c;
    /* Each a good config with one field out of its range. */
#define REFUSED(field, value, what)                                                                \
    (c = good, c.field = (value), cases[n++] = (struct init_case){what, c, PM3R_DRIVE_ERR_CONFIG})
    REFUSED(node, 0u, "node 0");
    REFUSED(node, 4u, "node 4");
    REFUSED(cycle_period_us, 5u, "cycle 5 us");
    REFUSED(watchdog_us, 150u, "watchdog under two cycles");
    REFUSED(heartbeat_period_us, 50u, "heartbeat under a cycle");
    REFUSED(output_mode, (pm3r_drive_output_mode)2, "output mode 2");
    REFUSED(peer_timeout_periods, PM3R_DRIVE_PEER_PERIODS_MAX + 1u, "peer timeout 101 periods");
    REFUSED(peer_heartbeat_periods, 0u, "peer heartbeat 0 periods");
    REFUSED(peer_period_us, 10000001u, "peer period over 10 s");
    REFUSED(variant, (pm3r_drive_variant)7, "variant 7");
#undef REFUSED
    c = good;
    c.variant = PM3R_DRIVE_Q31;
    cases[n++] = (struct init_case){"q31", c,
                                    pm3r_drive_variant_built(PM3R_DRIVE_Q31) ? PM3R_DRIVE_OK : PM3R_DRIVE_ERR_VARIANT};
    for (size_t k = 0; k < n; ++k) {
        drive = pattern;
        const int rc = pm3r_drive_init(&drive, &cases[k].config, m, &p);
        if (rc != cases[k].expect) {
            fail_msg("%s: got %d, want %d", cases[k].what, rc, cases[k].expect);
        }
        if (rc != PM3R_DRIVE_OK && memcmp(&drive, &pattern, sizeof drive) != 0) {
            fail_msg("%s: refused but the drive was written", cases[k].what);
        }
    }

    /* Machines the core refuses, or a float cannot hold. */
    pm3r_machine bad = *m;
    bad.chain[1].strut_length = -0.25;
    drive = pattern;
    assert_int_equal(pm3r_drive_init(&drive, &good, &bad, &p), PM3R_DRIVE_ERR_MACHINE);
    assert_memory_equal(&drive, &pattern, sizeof drive);
    bad = *m;
    bad.chain[0].lead = 0.0;
    assert_int_equal(pm3r_drive_init(&drive, &good, &bad, &p), PM3R_DRIVE_ERR_MACHINE);
    bad = *m;
    bad.h[2] = nan("");
    assert_int_equal(pm3r_drive_init(&drive, &good, &bad, &p), PM3R_DRIVE_ERR_MACHINE);
    bad = *m;
    bad.platform_inertia[0][0] = 1e300;
    assert_int_equal(pm3r_drive_init(&drive, &good, &bad, &p), PM3R_DRIVE_ERR_MACHINE);
    assert_memory_equal(&drive, &pattern, sizeof drive);

    /* A port without its CAN functions, and NULL arguments. */
    pm3r_port no_send = p;
    no_send.bus.send = NULL;
    assert_int_equal(pm3r_drive_init(&drive, &good, m, &no_send), PM3R_DRIVE_ERR_PORT);
    pm3r_port no_recv = p;
    no_recv.bus.recv = NULL;
    assert_int_equal(pm3r_drive_init(&drive, &good, m, &no_recv), PM3R_DRIVE_ERR_PORT);
    assert_int_equal(pm3r_drive_init(NULL, &good, m, &p), PM3R_DRIVE_ERR_ARG);
    assert_int_equal(pm3r_drive_init(&drive, NULL, m, &p), PM3R_DRIVE_ERR_ARG);
    assert_int_equal(pm3r_drive_init(&drive, &good, NULL, &p), PM3R_DRIVE_ERR_ARG);
    assert_int_equal(pm3r_drive_init(&drive, &good, m, NULL), PM3R_DRIVE_ERR_ARG);
    assert_memory_equal(&drive, &pattern, sizeof drive);
    assert_int_equal(port.tx_count, 0u);
}

/* A port whose sends fail: counted, and the drive goes on. */
static void test_send_failures_counted(void **s)
{
    (void)s;
    pm3r_port p;
    fake_port_init(&port, &p);
    port.fail_send_from = 0u;
    port.fail_send_count = 2u;
    pm3r_drive_config config;
    pm3r_drive_config_alone(&config);
    config.node = NODE;
    assert_int_equal(pm3r_drive_init(&drive, &config, &pm3r_machine_by_name("default")->machine, &p), 0);
    assert_int_equal(pm3r_drive_start(&drive), 0);          /* boot heartbeat: send 0 fails */
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u); /* its ack: send 1 fails */
    assert_int_equal(drive.cnt.tx_error, 2u);
    assert_int_equal(port.tx_count, 0u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_PING, 2u);
    assert_int_equal(port.tx_count, 1u);
    assert_int_equal(last_heartbeat().cnt_tx_error, 2u);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_boot_to_idle),
               cmocka_unit_test(test_full_cycle),
               cmocka_unit_test(test_command_table),
               cmocka_unit_test(test_invalid_command),
               cmocka_unit_test(test_position_mode),
               cmocka_unit_test(test_init_refusals),
               cmocka_unit_test(test_send_failures_counted))
