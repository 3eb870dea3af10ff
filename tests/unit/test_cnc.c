/* test_cnc.c: the LinuxCNC component's logic (linuxcnc/pm3r_cnc.c) on the host, without HAL or
 * a bus: frames in by hand (packed by the generated protocol C), frames out unpacked by it.
 * Expected values are hand-derived: the central differences of a quadratic are exact; the
 * enable and fault sequences are the ones docs/linuxcnc.md states; the feedback is checked
 * against the orientation the reference's inverse kinematics started from. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "../../linuxcnc/pm3r_cnc.c" /* the component's logic is built into the module only */
#include "pm3r_ref.h"
#include "test_main.h"

static const double kDeg = 57.295779513082320876798154814105;

static pm3r_cnc_config config(void)
{
    pm3r_cnc_config cfg = {PM3R_CNC_FULL, 1000u, 4u, 5u, 9000u, 500000u};
    return cfg;
}

static void init(pm3r_cnc *c)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    assert_non_null(e);
    char err[256];
    const pm3r_cnc_config cfg = config();
    assert_int_equal(pm3r_cnc_init(c, &e->machine, &cfg, err, sizeof err), 0);
}

/* Hands the controller a CAN FD frame `id` of len bytes (a drive's, from the bus). */
static void rx_fd(pm3r_cnc *c, uint32_t id, const uint8_t *data, uint8_t len)
{
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = len;
    f.flags = PM3R_CAN_FLAG_FD;
    memcpy(f.data, data, len);
    pm3r_cnc_rx(c, &f);
}

static void heartbeat(pm3r_cnc *c, int node, int state, int fault)
{
    struct pm3r_can_heartbeat_1_t h;
    memset(&h, 0, sizeof h);
    h.state = (uint8_t)state;
    h.fault = (uint8_t)fault;
    h.node = (uint8_t)node;
    uint8_t data[PM3R_CAN_HEARTBEAT_1_LENGTH];
    assert_true(pm3r_can_heartbeat_1_pack(data, &h, sizeof data) >= 0);
    rx_fd(c, PM3R_DRIVE_ID_HEARTBEAT + (uint32_t)node, data, sizeof data);
}

/* All three drives heard IDLE (their heartbeats), as before amp-enable. */
static void all_idle(pm3r_cnc *c)
{
    for (int n = 1; n <= 3; ++n) {
        heartbeat(c, n, PM3R_DRIVE_IDLE, 0);
    }
}

/* amp-enable on every joint for two periods at position p: the edge, then the first setpoint
 * with ENABLE (the drives were IDLE). */
static void enable(pm3r_cnc *c, const double p[3], pm3r_can_frame *tx)
{
    const int on[3] = {1, 1, 1};
    (void)pm3r_cnc_period(c, p, on, 0, 1, tx);
    (void)pm3r_cnc_period(c, p, on, 0, 1, tx);
}

/* The group at home with amp-enable on every joint. */
static const double kHome[3] = {0.0, 0.0, 0.0};
static const int kOn[3] = {1, 1, 1};

/* A controller whose three drives reported IDLE, enabled at home (enable). */
static void enabled_at_home(pm3r_cnc *c, pm3r_can_frame *tx)
{
    init(c);
    all_idle(c);
    enable(c, kHome, tx);
}

static void status(pm3r_cnc *c, int node, int state, double theta)
{
    struct pm3r_can_status_1_t s;
    memset(&s, 0, sizeof s);
    s.state = (uint8_t)state;
    s.theta_cmd = pm3r_can_status_1_theta_cmd_encode(theta);
    uint8_t data[PM3R_CAN_STATUS_1_LENGTH];
    assert_true(pm3r_can_status_1_pack(data, &s, sizeof data) >= 0);
    rx_fd(c, PM3R_DRIVE_ID_STATUS + (uint32_t)node, data, sizeof data);
}

static size_t count_id(const pm3r_can_frame *tx, size_t n, uint32_t id)
{
    size_t k = 0;
    for (size_t i = 0; i < n; ++i) {
        k += tx[i].id == id;
    }
    return k;
}

static const pm3r_can_frame *find_id(const pm3r_can_frame *tx, size_t n, uint32_t id)
{
    for (size_t i = 0; i < n; ++i) {
        if (tx[i].id == id) {
            return &tx[i];
        }
    }
    return NULL;
}

/* The Command frame to drive `node` among the n frames sent, unpacked (fails when none). */
static struct pm3r_can_command_1_t command_to(const pm3r_can_frame *tx, size_t n, uint32_t node)
{
    const pm3r_can_frame *f = find_id(tx, n, PM3R_DRIVE_ID_COMMAND + node);
    assert_non_null(f);
    struct pm3r_can_command_1_t m;
    assert_int_equal(pm3r_can_command_1_unpack(&m, f->data, f->len), 0);
    return m;
}

/* Drives IDLE, amp-enable rises: SET_MODE (the timing, the profile) and ENABLE to each, the
 * first setpoint right behind them; the stream's time and seq step by one period. */
static void test_enable_and_stream(void **state)
{
    (void)state;
    pm3r_cnc c;
    init(&c);
    all_idle(&c);
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    const double p0[3] = {1.0, -2.0, 3.0};
    const int off[3] = {0, 0, 0}, on[3] = {1, 1, 1};
    assert_int_equal(pm3r_cnc_period(&c, p0, off, 0, 1, tx), 0); /* nothing while off */
    size_t n = pm3r_cnc_period(&c, p0, on, 0, 1, tx);             /* the edge */
    assert_int_equal(count_id(tx, n, PM3R_DRIVE_ID_SETPOINT), 0);
    n = pm3r_cnc_period(&c, p0, on, 0, 1, tx); /* the drives were IDLE: start */
    for (uint32_t node = 1; node <= 3; ++node) {
        const struct pm3r_can_command_1_t m = command_to(tx, n, node);
        assert_int_equal(m.command, PM3R_DRIVE_CMD_SET_MODE);
        assert_int_equal(m.watchdog_ms, 5);
        assert_int_equal(m.lead_ms, 1); /* 4 ms in the wire's 4 ms steps */
        assert_int_equal(m.profile, PM3R_DRIVE_PROFILE_VERIFICATION);
        assert_int_equal(count_id(tx, n, PM3R_DRIVE_ID_COMMAND + node), 3); /* + ENABLE, SET_FF */
    }
    assert_int_equal(count_id(tx, n, PM3R_DRIVE_ID_SETPOINT), 1);
    assert_int_equal(tx[n - 1].id, PM3R_DRIVE_ID_SETPOINT); /* behind the commands */
    struct pm3r_can_setpoint_t sp;
    assert_int_equal(pm3r_can_setpoint_unpack(&sp, tx[n - 1].data, tx[n - 1].len), 0);
    assert_int_equal(sp.seq, 0);
    assert_int_equal(sp.time_us, 0);
    assert_true(fabs(pm3r_can_setpoint_phi_y_decode(sp.phi_y) - p0[1] / kDeg) < 1e-9);
    assert_int_equal(sp.dphi_x, 0);
    n = pm3r_cnc_period(&c, p0, on, 0, 1, tx);
    assert_int_equal(n, 1);
    assert_int_equal(pm3r_can_setpoint_unpack(&sp, tx[0].data, tx[0].len), 0);
    assert_int_equal(sp.seq, 1);
    assert_int_equal(sp.time_us, 1000);
}

/* The setpoint of period k is p at t_{k-1} with the central differences: exact for a
 * quadratic, here p(t) = p0 + v t + a t^2 / 2 on each axis (degrees, s). */
static void test_derivatives_of_a_quadratic(void **state)
{
    (void)state;
    pm3r_cnc c;
    init(&c);
    all_idle(&c);
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    const int on[3] = {1, 1, 1};
    const double p0[3] = {0.5, -1.0, 2.0}, v[3] = {10.0, -20.0, 5.0}, a[3] = {50.0, 30.0, -80.0};
    const double T = 1e-3;
    double p[3];
    for (int k = 0; k < 40; ++k) {
        const double t = k * T;
        for (int i = 0; i < 3; ++i) {
            p[i] = p0[i] + v[i] * t + 0.5 * a[i] * t * t;
        }
        const size_t n = pm3r_cnc_period(&c, p, on, 0, 1, tx);
        const pm3r_can_frame *f = find_id(tx, n, PM3R_DRIVE_ID_SETPOINT);
        if (k < 5 || f == NULL) {
            continue; /* the first setpoints start from the held position */
        }
        struct pm3r_can_setpoint_t sp;
        assert_int_equal(pm3r_can_setpoint_unpack(&sp, f->data, f->len), 0);
        const double tk = t - T; /* the setpoint's own time */
        const int32_t ph[3] = {sp.phi_x, sp.phi_y, sp.phi_z};
        const int32_t dp[3] = {sp.dphi_x, sp.dphi_y, sp.dphi_z};
        const int32_t ddp[3] = {sp.ddphi_x, sp.ddphi_y, sp.ddphi_z};
        for (int i = 0; i < 3; ++i) {
            const double want = (p0[i] + v[i] * tk + 0.5 * a[i] * tk * tk) / kDeg;
            const double dwant = (v[i] + a[i] * tk) / kDeg, ddwant = a[i] / kDeg;
            assert_true(fabs(pm3r_can_setpoint_phi_x_decode(ph[i]) - want) < 1e-9);
            assert_true(fabs(pm3r_can_setpoint_dphi_x_decode(dp[i]) - dwant) < 1e-7);
            assert_true(fabs(pm3r_can_setpoint_ddphi_x_decode(ddp[i]) - ddwant) < 1e-5);
        }
        if (k > 8) {
            assert_true(fabs(pm3r_can_setpoint_dddphi_x_decode(sp.dddphi_x)) < 1e-3);
        }
    }
}

/* A drive's FAULT raises that joint's amp-fault (only while enabled); E-stop DISABLEs all
 * three in the same period and stops the stream. */
static void test_fault_and_estop(void **state)
{
    (void)state;
    pm3r_cnc c;
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    enabled_at_home(&c, tx);
    for (int n = 1; n <= 3; ++n) {
        status(&c, n, PM3R_DRIVE_ENABLED, 0.0);
    }
    (void)pm3r_cnc_period(&c, kHome, kOn, 0, 1, tx);
    for (int i = 0; i < 3; ++i) {
        assert_false(pm3r_cnc_amp_fault(&c, i));
    }
    heartbeat(&c, 2, PM3R_DRIVE_FAULT, PM3R_DRIVE_FAULT_FOLLOWING_ERROR);
    size_t n = pm3r_cnc_period(&c, kHome, kOn, 0, 1, tx);
    assert_false(pm3r_cnc_amp_fault(&c, 0));
    assert_true(pm3r_cnc_amp_fault(&c, 1));
    assert_int_equal(c.drive[1].why, PM3R_CNC_DRIVE_FAULT);
    /* a fault stops the stream at once */
    assert_int_equal(count_id(tx, n, PM3R_DRIVE_ID_SETPOINT), 0);

    pm3r_cnc d;
    init(&d);
    all_idle(&d);
    enable(&d, kHome, tx);
    n = pm3r_cnc_period(&d, kHome, kOn, 1, 1, tx); /* E-stop */
    assert_int_equal(n, 3);
    for (uint32_t node = 1; node <= 3; ++node) {
        const struct pm3r_can_command_1_t m = command_to(tx, n, node);
        assert_int_equal(m.command, PM3R_DRIVE_CMD_DISABLE);
    }
    assert_int_equal(pm3r_cnc_period(&d, kHome, kOn, 1, 1, tx), 0);
}

/* A drive that answered and then stops for more than silent_us (9 ms) raises its amp-fault. */
static void test_silent_drive(void **state)
{
    (void)state;
    pm3r_cnc c;
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    enabled_at_home(&c, tx);
    int raised_at = -1;
    for (int k = 0; k < 30; ++k) {
        status(&c, 1, PM3R_DRIVE_ENABLED, 0.0);
        status(&c, 2, PM3R_DRIVE_ENABLED, 0.0);
        if (k < 5) {
            status(&c, 3, PM3R_DRIVE_ENABLED, 0.0);
        }
        (void)pm3r_cnc_period(&c, kHome, kOn, 0, 1, tx);
        if (raised_at < 0 && pm3r_cnc_amp_fault(&c, 2)) {
            raised_at = k;
        }
    }
    /* last status in period 4; silent once more than 9 periods passed: period 14 */
    assert_int_equal(raised_at, 14);
    assert_int_equal(c.drive[2].why, PM3R_CNC_SILENT);
    assert_false(pm3r_cnc_amp_fault(&c, 0));
}

/* Configurations the protocol cannot carry are refused with a message. */
static void test_bad_configuration(void **state)
{
    (void)state;
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    pm3r_cnc c;
    char err[256];
    pm3r_cnc_config cfg = config();
    cfg.lead_ms = 6;
    assert_int_equal(pm3r_cnc_init(&c, &e->machine, &cfg, err, sizeof err), -1);
    assert_non_null(strstr(err, "steps of 4"));
    /* the drives buffer PM3R_DRIVE_KNOTS setpoints: the lead may be KNOTS - 2 periods; the
     * next multiple of 4 ms above that, at 1 ms, is refused, the one below taken */
    cfg = config();
    cfg.lead_ms = 4u * ((PM3R_DRIVE_KNOTS - 2u) / 4u + 1u);
    assert_int_equal(pm3r_cnc_init(&c, &e->machine, &cfg, err, sizeof err), -1);
    char want[64];
    snprintf(want, sizeof want, "at most %u periods", PM3R_DRIVE_KNOTS - 2u);
    assert_non_null(strstr(err, want));
    cfg.lead_ms -= 4u;
    assert_int_equal(pm3r_cnc_init(&c, &e->machine, &cfg, err, sizeof err), 0);
    cfg = config();
    cfg.profile = PM3R_CNC_COMPACT;
    cfg.period_us = 40000u; /* beyond the compact time's 32767 us */
    cfg.lead_ms = 80u;
    assert_int_equal(pm3r_cnc_init(&c, &e->machine, &cfg, err, sizeof err), -1);
    assert_non_null(strstr(err, "compact"));
    cfg = config();
    cfg.watchdog_ms = 0;
    assert_int_equal(pm3r_cnc_init(&c, &e->machine, &cfg, err, sizeof err), -1);
    pm3r_machine bad = e->machine;
    bad.chain[1].lead = -1.0;
    cfg = config();
    assert_int_equal(pm3r_cnc_init(&c, &bad, &cfg, err, sizeof err), -1);
    assert_non_null(strstr(err, "machine"));
}

/* The feedback: motor angles from the reference's inverse kinematics at a known orientation
 * give that orientation back (degrees), through the core's forward kinematics. */
static void test_feedback(void **state)
{
    (void)state;
    pm3r_cnc c;
    init(&c);
    char path[1024], err[256];
    snprintf(path, sizeof path, "%s/host/params/default.json", PM3R_TOP);
    pm3r_ref_params ref;
    assert_int_equal(pm3r_ref_params_load(path, &ref, err, sizeof err), 0);
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    const double phi_deg[3] = {4.0, -3.0, 10.0};
    for (int i = 0; i < 3; ++i) {
        in.phi[i] = phi_deg[i] / kDeg;
    }
    pm3r_ref_output out;
    assert_int_equal(pm3r_ref_evaluate(&ref, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
    all_idle(&c);
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    const int on[3] = {1, 1, 1};
    const double cmd[3] = {3.9, -3.1, 10.2}; /* near, not equal: the start of Newton */
    enable(&c, cmd, tx);
    double fb[3];
    assert_int_equal(pm3r_cnc_feedback(&c, cmd, fb), PM3R_FK_OK);
    for (int i = 0; i < 3; ++i) {
        assert_true(fb[i] == cmd[i]); /* no answer yet: the command */
    }
    for (int n = 1; n <= 3; ++n) {
        status(&c, n, PM3R_DRIVE_ENABLED, out.theta[n - 1]);
    }
    (void)pm3r_cnc_period(&c, cmd, on, 0, 1, tx);
    assert_int_equal(pm3r_cnc_feedback(&c, cmd, fb), PM3R_FK_OK);
    for (int i = 0; i < 3; ++i) {
        if (fabs(fb[i] - phi_deg[i]) > 2e-4) { /* 2e-4 deg: 3.5e-6 rad, the FK's tolerance */
            fail_msg("axis %d: feedback %.8f deg, orientation %.8f deg", i, fb[i], phi_deg[i]);
        }
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_enable_and_stream),
               cmocka_unit_test(test_derivatives_of_a_quadratic),
               cmocka_unit_test(test_fault_and_estop),
               cmocka_unit_test(test_silent_drive),
               cmocka_unit_test(test_bad_configuration),
               cmocka_unit_test(test_feedback))
