/* test_drive_q31.c: the q31 drive's integer servo setpoints (firmware/src/app/
 * pm3r_drive_q31.c): theta = 2 pi q / lead and omega = 2 pi qd / lead in the Status frame's
 * units (2^-20 rad, 2^-17 rad/s), the torque shifted into 2^-27 N*m, clamps flagged per field.
 * Expected values are computed here in double from the definitions. */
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
#include "pm3r_drive_q31.h"
#include "pm3r_wire.h"
#include "test_main.h"

#if PM3R_DRIVE_HAVE_Q31
static const double kTwoPi = 6.283185307179586;

/* Leads across the core's envelope (0.8 mm to 0.78 m per rev) and a few positions and speeds:
 * each output within the rounding of the product (half an LSB) plus rad_per_m's own rounding
 * (in [2^29, 2^30): relative 2^-30) times the value, of the exact product. */
static void test_theta_omega_match_definition(void **s)
{
    (void)s;
    const double leads[] = {0.0008, 0.005, 0.0123, 0.1, 0.78};
    const double qs[] = {0.0, 1e-6, 0.05, 0.12, -0.07};
    const double qds[] = {0.0, 1e-5, 0.3, -2.3, 0.05};
    for (size_t l = 0; l < sizeof leads / sizeof leads[0]; ++l) {
        int32_t rpm = 0;
        uint8_t fb = 0u;
        assert_int_equal(pm3r_drive_rad_per_m_q31(leads[l], &rpm, &fb), 0);
        assert_true(rpm >= (1 << 29) && rpm < (1 << 30));
        assert_true(fabs(ldexp((double)rpm, -(int)fb) - kTwoPi / leads[l]) <= ldexp(1.0, -(int)fb));
        for (size_t k = 0; k < sizeof qs / sizeof qs[0]; ++k) {
            const int32_t q = (int32_t)lrint(ldexp(qs[k], PM3R_QF_LEN));
            const int32_t qd = (int32_t)lrint(ldexp(qds[k], PM3R_QF_VEL));
            const double theta = kTwoPi / leads[l] * ldexp((double)q, -PM3R_QF_LEN);
            const double omega = kTwoPi / leads[l] * ldexp((double)qd, -PM3R_QF_VEL);
            pm3r_servo_cmd cmd;
            memset(&cmd, 0, sizeof cmd);
            pm3r_drive_servo_from_q31(rpm, fb, q, qd, 0, 1, &cmd);
            if (fabs(theta) < 2040.0 && fabs(omega) < 16380.0) {
                assert_int_equal(cmd.saturated, 0);
                assert_true(fabs(ldexp((double)cmd.theta_raw, -20) - theta) <=
                            ldexp(0.5, -20) + fabs(theta) * ldexp(1.0, -30) * 1.0001);
                assert_true(fabs(ldexp((double)cmd.omega_raw, -17) - omega) <=
                            ldexp(0.5, -17) + fabs(omega) * ldexp(1.0, -30) * 1.0001);
            }
        }
    }
}

/* Clamps: a 0.8 mm lead and q = 0.5 m give theta = 3,927 rad, beyond the 2^11 rad of 2^-20 in
 * int32: INT32_MAX with bit 0, omega and tau untouched; a torque of 20 N*m is beyond 2^4 N*m of
 * 2^-27 in int32: bit 2; with_tau 0 gives tau_raw 0 (POSITION mode). */
static void test_clamps_are_flagged(void **s)
{
    (void)s;
    int32_t rpm = 0;
    uint8_t fb = 0u;
    assert_int_equal(pm3r_drive_rad_per_m_q31(0.0008, &rpm, &fb), 0);
    pm3r_servo_cmd cmd;
    memset(&cmd, 0, sizeof cmd);
    pm3r_drive_servo_from_q31(rpm, fb, (int32_t)ldexp(0.5, PM3R_QF_LEN), 0, (int32_t)ldexp(1.5, PM3R_QF_TORQUE), 1,
                              &cmd);
    assert_int_equal(cmd.theta_raw, INT32_MAX);
    assert_int_equal(cmd.saturated, 1);
    assert_int_equal(cmd.omega_raw, 0);
    assert_int_equal(cmd.tau_raw, (int32_t)ldexp(1.5, 27));
    pm3r_drive_servo_from_q31(rpm, fb, -(int32_t)ldexp(0.5, PM3R_QF_LEN), 0, 0, 1, &cmd);
    assert_int_equal(cmd.theta_raw, INT32_MIN);
    assert_int_equal(cmd.saturated, 1);
    pm3r_drive_servo_from_q31(rpm, fb, 0, 0, (int32_t)ldexp(20.0, PM3R_QF_TORQUE), 1, &cmd);
    assert_int_equal(cmd.tau_raw, INT32_MAX);
    assert_int_equal(cmd.saturated, 4);
    pm3r_drive_servo_from_q31(rpm, fb, 0, 0, (int32_t)ldexp(20.0, PM3R_QF_TORQUE), 0, &cmd);
    assert_int_equal(cmd.tau_raw, 0);
    assert_int_equal(cmd.saturated, 0);
}

/* Through the drive (fake port, default machine, coning setpoints): the port gets the fixed
 * point setpoints, which are the status frame's commands; the q31 drive leaves the floats 0
 * (nothing float in its cycle), the float drive fills both, the integers being its floats
 * rounded at the wire's LSB. On a fault both drives hold theta and zero omega and tau. */
static void test_drive_hands_fixed_point(void **s)
{
    (void)s;
    static pm3r_drive d;
    static fake_port f;
    const pm3r_drive_variant variants[2] = {PM3R_DRIVE_F32, PM3R_DRIVE_Q31};
    for (int v = 0; v < 2; ++v) {
        assert_int_equal(fake_drive_init(&d, &f, 1u, variants[v], PM3R_DRIVE_LOCKSTEP), 0);
        fake_send_command(&d, &f, PM3R_DRIVE_CMD_ENABLE, 1u);
        for (uint16_t k = 0; k < 5u; ++k) {
            double c[4][3];
            fake_coning(k * 1e-3, c);
            pm3r_can_frame fr;
            assert_int_equal(fake_setpoint(&fr, k, k * 1000u, c[0], c[1], c[2], c[3]), 0);
            fake_port_clear_tx(&f);
            fake_send_frame(&d, &f, &fr);
            struct pm3r_can_status_1_t st;
            assert_int_equal(fake_port_status(&f, PM3R_DRIVE_ID_STATUS + 1u, FAKE_LAST, &st), 0);
            assert_int_equal(st.state, PM3R_DRIVE_ENABLED);
            assert_int_equal(f.servo.theta_raw, st.theta_cmd);
            assert_int_equal(f.servo.omega_raw, st.omega_cmd);
            assert_int_equal(f.servo.tau_raw, st.tau_cmd);
            assert_true(f.servo.theta_raw > 0); /* the slider is inside its stroke */
            if (variants[v] == PM3R_DRIVE_Q31) {
                assert_true(f.servo.theta == 0.0f && f.servo.omega == 0.0f && f.servo.tau == 0.0f);
            } else {
                uint8_t sat = 0u;
                assert_int_equal(f.servo.theta_raw, pm3r_wire_from_float(f.servo.theta, 20, &sat));
                assert_int_equal(f.servo.omega_raw, pm3r_wire_from_float(f.servo.omega, 17, &sat));
                assert_int_equal(f.servo.tau_raw, pm3r_wire_from_float(f.servo.tau, 27, &sat));
            }
        }
        /* A hole in the stream beyond the watchdog: FAULT, the safe output. */
        const int32_t theta = f.servo.theta_raw;
        double c[4][3];
        fake_coning(0.5, c);
        pm3r_can_frame fr;
        assert_int_equal(fake_setpoint(&fr, 5u, 500000u, c[0], c[1], c[2], c[3]), 0);
        fake_send_frame(&d, &f, &fr);
        assert_int_equal(d.state, PM3R_DRIVE_FAULT);
        assert_int_equal(f.servo.hold, 1);
        assert_int_equal(f.servo.theta_raw, theta);
        assert_int_equal(f.servo.omega_raw, 0);
        assert_int_equal(f.servo.tau_raw, 0);
    }
}

static void test_bad_leads_refused(void **s)
{
    (void)s;
    int32_t rpm = 7;
    uint8_t fb = 3u;
    const double bad[] = {0.0, -0.005, nan(""), HUGE_VAL, 1e-12};
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; ++k) {
        assert_int_equal(pm3r_drive_rad_per_m_q31(bad[k], &rpm, &fb), -1);
        assert_int_equal(rpm, 7); /* unchanged */
        assert_int_equal(fb, 3u);
    }
}
#endif

#if PM3R_DRIVE_HAVE_Q31
PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_theta_omega_match_definition),
               cmocka_unit_test(test_clamps_are_flagged),
               cmocka_unit_test(test_bad_leads_refused),
               cmocka_unit_test(test_drive_hands_fixed_point))
#else
int main(void)
{
    return 0;
}
#endif
