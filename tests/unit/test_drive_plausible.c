/* test_drive_plausible.c: the plausibility check of each setpoint against the newest one
 * (pm3r_plausible.h), through the drive on the fake port, both core variants (SetpointCompact,
 * decoded into the same setpoint first: test_drive_profile.c). The rule: per component, the step from the newest setpoint (dt later) may differ
 * from its Taylor prediction by at most twice the remainder a jerk of the machine's limit J
 * gives (phi: 2 J dt^3 / 6, dphi: 2 J dt^2 / 2, ddphi: 2 J dt), plus the wire's rounding;
 * else the setpoint is refused and counted in bad range, and nothing else changes.
 * Hand-derived cases: a cubic phi = c J t^3 / 6 from rest has exactly the remainders c J dt^3 / 6,
 * c J dt^2 / 2, c J dt at the step from t = 0, so c = 1.9 must pass and c = 2.1 must not: its
 * excess in ddphi, 0.1 J dt, is 0.1 rad/s^2 at 100 us, above the rounding allowance of
 * SetpointCompact's LSBs (4 x 2^-7 rad/s^2 = 0.031). Each quantity on its own takes a larger
 * excess (c = 4: phi's 2 J dt^3 / 6 at 1 ms is 7158 LSBs of 2^-31 rad against an allowance of
 * about 3142). The coning motion (jerk 0.15 (2 pi)^3 = 37 rad/s^3, far below J = 1e4) passes at
 * every rate; a bit flip in range (phi_x bit 25, 1/64 rad) is refused, and the next setpoint is
 * taken with a gap. */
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
#include "pm3r_plausible.h"
#include "pm3r_wire.h"
#include "test_main.h"

#define NODE 1u
#define J_MAX 10000.0 /* rad/s^3: host/params/default.json's dddphi_max */

static pm3r_drive drive;
static fake_port port;

static const pm3r_drive_variant kVariants[2] = {PM3R_DRIVE_F32, PM3R_DRIVE_Q31};

static void enabled(pm3r_drive_variant variant)
{
    assert_int_equal(fake_drive_init(&drive, &port, NODE, variant, PM3R_DRIVE_LOCKSTEP), 0);
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    fake_port_clear_tx(&port);
}

/* The raw wire values of v[phi..dddphi][x, y, z] (SI), each rounded to nearest. */
static void to_raw(const double v[4][3], int32_t raw[4][3])
{
    const int fb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI, PM3R_WIRE_FB_DDDPHI};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_int_equal(fake_to_raw(v[q][i], fb[q], &raw[q][i]), 0);
        }
    }
}

static void send_raw(uint16_t seq, uint32_t t_us, const int32_t raw[4][3])
{
    pm3r_can_frame f;
    fake_setpoint_raw(&f, seq, t_us, raw);
    fake_send_frame(&drive, &port, &f);
}

/* The cubic phi_i = c_i J t^3 / 6 on every axis at t, with dddphi at c_i J clamped to the limit
 * (the frame's own jerk field stays in range; only the step is implausible). */
static void cubic(double t, const double c[3], int32_t raw[4][3])
{
    double v[4][3];
    for (int i = 0; i < 3; ++i) {
        const double j = c[i] * J_MAX;
        v[0][i] = j * t * t * t / 6.0;
        v[1][i] = j * t * t / 2.0;
        v[2][i] = j * t;
        v[3][i] = fmax(-J_MAX, fmin(J_MAX, j));
    }
    to_raw(v, raw);
}

static void coning_raw(uint32_t t_us, int32_t raw[4][3])
{
    double v[4][3];
    fake_coning(1e-6 * (double)t_us, v);
    to_raw(v, raw);
}

/* One step dt_us from rest at t = 0 along the cubic of factors c: taken or refused. */
static void expect_step(pm3r_drive_variant variant, uint32_t dt_us, const double c[3], int taken)
{
    enabled(variant);
    int32_t raw[4][3];
    cubic(0.0, c, raw);
    send_raw(0u, 0u, raw);
    assert_int_equal(drive.cnt.setpoints, 1u);
    cubic(1e-6 * (double)dt_us, c, raw);
    const pm3r_drive before = drive;
    send_raw(1u, dt_us, raw);
    if (taken) {
        assert_int_equal(drive.cnt.setpoints, 2u);
        assert_int_equal(drive.cnt.bad_range, 0u);
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 2u);
    } else {
        assert_int_equal(drive.cnt.setpoints, 1u);
        assert_int_equal(drive.cnt.bad_range, 1u);
        /* Nothing else changed: no status, the state, the knots, the servo. */
        assert_int_equal(fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID), 1u);
        pm3r_drive masked = drive;
        masked.cnt = before.cnt;
        assert_memory_equal(&masked, &before, sizeof masked);
    }
    if (drive.state != PM3R_DRIVE_ENABLED) {
        fail_msg("dt %u us, c (%g, %g, %g): state %d, fault %d, core status %d", (unsigned)dt_us, c[0],
                 c[1], c[2], (int)drive.state, (int)drive.fault, (int)drive.core_status);
    }
}

/* On the rule's own terms (the knots alone): 1.9 J is within twice the limit, at every step
 * length and either sign. Through a drive such a step would go on to the core, whose
 * interpolated jerk (from the knots' jerk fields, at most J) it may refuse on its own. */
static void test_a_step_within_twice_the_jerk_limit_is_plausible(void **s)
{
    (void)s;
    const uint32_t steps[4] = {100u, 400u, 1000u, 4000u};
    const int32_t j = (int32_t)(J_MAX * 131072.0);
    for (int k = 0; k < 4; ++k) {
        const double c[4][3] = {{1.9, -1.9, 1.0}, {-1.9, 0.5, -1.9}, {1.99, 0.0, 0.0}, {2.1, 0.0, 0.0}};
        for (int m = 0; m < 4; ++m) {
            pm3r_drive_knot a, b;
            memset(&a, 0, sizeof a);
            memset(&b, 0, sizeof b);
            cubic(0.0, c[m], a.raw);
            cubic(1e-6 * (double)steps[k], c[m], b.raw);
            /* 2.1 J is past the bound at every step length: at 100 us its excesses in phi and
             * dphi are inside the rounding allowance, that in ddphi (0.1 J dt) is not. */
            const int want = m < 3;
            if (pm3r_setpoint_plausible(&a, &b, steps[k], j) != want) {
                fail_msg("dt %u us, case %d: plausible %d, want %d", (unsigned)steps[k], m, !want, want);
            }
        }
    }
}

/* Each case's step at 0.4, 1 and 4 ms, through a drive of each variant. */
static void expect_steps(const double c[][3], size_t n, int taken)
{
    const uint32_t steps[3] = {1000u, 400u, 4000u};
    for (int v = 0; v < 2; ++v) {
        for (int k = 0; k < 3; ++k) {
            for (size_t m = 0; m < n; ++m) {
                expect_step(kVariants[v], steps[k], c[m], taken);
            }
        }
    }
}

/* Through the drive: a step along the limit itself (jerk J, as its frame says) is taken and
 * answered. */
static void test_a_step_at_the_jerk_limit_is_taken(void **s)
{
    (void)s;
    const double c[2][3] = {{1.0, -1.0, 0.5}, {-1.0, 0.5, -1.0}};
    expect_steps(c, 2u, 1);
}

/* One axis past twice the limit is enough, either sign, any axis. */
static void test_a_step_past_twice_the_jerk_limit_is_refused(void **s)
{
    (void)s;
    const double c[3][3] = {{2.1, 0.0, 0.0}, {0.0, -2.1, 0.0}, {1.0, 1.0, 2.2}};
    expect_steps(c, 3u, 0);
}

/* Each derivative on its own: the cubic of J with one quantity (phi, dphi or ddphi) replaced by
 * that of 4 J, so that only that one's step is past its bound (by 2 J's remainder). */
static void test_each_derivative_is_checked(void **s)
{
    (void)s;
    const double one[3] = {1.0, 1.0, 1.0}, far[3] = {4.0, 4.0, 4.0};
    for (int v = 0; v < 2; ++v) {
        for (int q = 0; q < 3; ++q) {
            enabled(kVariants[v]);
            int32_t raw[4][3], bad[4][3];
            cubic(0.0, one, raw);
            send_raw(0u, 0u, raw);
            cubic(1e-3, one, raw);
            cubic(1e-3, far, bad);
            for (int i = 0; i < 3; ++i) {
                raw[q][i] = bad[q][i];
            }
            send_raw(1u, 1000u, raw);
            assert_int_equal(drive.cnt.bad_range, 1u);
            assert_int_equal(drive.cnt.setpoints, 1u);
        }
    }
}

static void test_coning_is_taken_at_every_rate(void **s)
{
    (void)s;
    const uint32_t steps[4] = {100u, 400u, 1000u, 4000u};
    for (int v = 0; v < 2; ++v) {
        for (int k = 0; k < 4; ++k) {
            enabled(kVariants[v]);
            const unsigned n = 1000u;
            for (unsigned i = 0; i < n; ++i) {
                int32_t raw[4][3];
                coning_raw(i * steps[k], raw);
                send_raw((uint16_t)i, i * steps[k], raw);
            }
            assert_int_equal(drive.cnt.bad_range, 0u);
            assert_int_equal(drive.cnt.setpoints, n);
        }
    }
}

/* The fault scenario flip_in_range of make faults: phi_x bit 25 of setpoint 10 flipped (in
 * range, within the machine's limits). Refused and counted; 11 is taken from 9 with a gap, and
 * its status is that of a stream without 10 (a second drive fed 0..9, 11). */
static void test_an_in_range_bit_flip_is_refused(void **s)
{
    (void)s;
    static pm3r_drive ref;
    static fake_port ref_port;
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_drive_init(&ref, &ref_port, NODE, kVariants[v], PM3R_DRIVE_LOCKSTEP), 0);
        fake_send_command(&ref, &ref_port, PM3R_DRIVE_CMD_ENABLE, 1u);
        enabled(kVariants[v]);
        for (unsigned k = 0; k < 20u; ++k) {
            int32_t raw[4][3];
            coning_raw(k * 1000u, raw);
            pm3r_can_frame f;
            fake_setpoint_raw(&f, (uint16_t)k, k * 1000u, raw);
            if (k == 10u) {
                raw[0][0] ^= INT32_C(1) << 25;
                send_raw((uint16_t)k, k * 1000u, raw);
                continue;
            }
            fake_send_frame(&ref, &ref_port, &f);
            fake_send_frame(&drive, &port, &f);
        }
        assert_int_equal(drive.cnt.bad_range, 1u);
        assert_int_equal(drive.cnt.setpoints, 19u);
        assert_int_equal(drive.cnt.seq_gap, 1u);
        assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
        const size_t n = fake_port_count_id(&port, PM3R_CAN_STATUS_1_FRAME_ID);
        assert_int_equal(n, 19u);
        assert_int_equal(fake_port_count_id(&ref_port, PM3R_CAN_STATUS_1_FRAME_ID), n);
        for (size_t k = 0; k < n; ++k) {
            const pm3r_can_frame *a = fake_port_find_id(&port, PM3R_CAN_STATUS_1_FRAME_ID, k);
            const pm3r_can_frame *b = fake_port_find_id(&ref_port, PM3R_CAN_STATUS_1_FRAME_ID, k);
            struct pm3r_can_status_1_t sa, sb;
            assert_int_equal(pm3r_can_status_1_unpack(&sa, a->data, a->len), 0);
            assert_int_equal(pm3r_can_status_1_unpack(&sb, b->data, b->len), 0);
            assert_int_equal(sa.seq, sb.seq);
            assert_int_equal(sa.q, sb.q);
            assert_int_equal(sa.qd, sb.qd);
            assert_int_equal(sa.tau_cmd, sb.tau_cmd);
        }
    }
}

/* The rule's own edges, on knots directly: no time step, one past the longest step checked, a
 * negative jerk limit: never plausible; a standing knot is plausible at any step up to it. */
static void test_the_edges_of_the_rule(void **s)
{
    (void)s;
    pm3r_drive_knot a, b;
    memset(&a, 0, sizeof a);
    memset(&b, 0, sizeof b);
    const int32_t j = (int32_t)(J_MAX * 131072.0);
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, 0u, j), 0);
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, PM3R_PLAUSIBLE_DT_MAX_US + 1u, j), 0);
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, 1000u, -1), 0);
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, 1u, j), 1);
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, PM3R_PLAUSIBLE_DT_MAX_US, j), 1);
    /* The widest values the wire has, at the longest step and the largest jerk limit (2^14
     * rad/s^3): no overflow (the san build's UBSan would stop here), and plausible, since
     * 2 J dt^3 / 6 over 16 s is far above the 2 rad of phi between the extremes (and likewise
     * J dt^2 above 32 rad/s of dphi, 2 J dt above 512 rad/s^2 of ddphi). */
    for (int i = 0; i < 3; ++i) {
        a.raw[PM3R_DRIVE_PHI][i] = INT32_MIN;
        b.raw[PM3R_DRIVE_PHI][i] = INT32_MAX;
        a.raw[PM3R_DRIVE_DPHI][i] = INT32_MIN;
        b.raw[PM3R_DRIVE_DPHI][i] = INT32_MAX;
        a.raw[PM3R_DRIVE_DDPHI][i] = INT32_MIN;
        b.raw[PM3R_DRIVE_DDPHI][i] = INT32_MAX;
    }
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, PM3R_PLAUSIBLE_DT_MAX_US, INT32_MAX), 1);
    /* The same jump in 1 ms at the default machine's limit: refused. */
    assert_int_equal(pm3r_setpoint_plausible(&a, &b, 1000u, j), 0);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_a_step_within_twice_the_jerk_limit_is_plausible),
               cmocka_unit_test(test_a_step_at_the_jerk_limit_is_taken),
               cmocka_unit_test(test_a_step_past_twice_the_jerk_limit_is_refused),
               cmocka_unit_test(test_each_derivative_is_checked),
               cmocka_unit_test(test_coning_is_taken_at_every_rate),
               cmocka_unit_test(test_an_in_range_bit_flip_is_refused),
               cmocka_unit_test(test_the_edges_of_the_rule))
