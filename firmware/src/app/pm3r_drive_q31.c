/* pm3r_drive_q31.c: the q31 drive's servo setpoints in integers (pm3r_drive_q31.h). The
 * control cycle's part is integer only; only pm3r_drive_rev_per_m_q31, called once by
 * pm3r_drive_init, uses double. */
#include "pm3r_drive_q31.h"

#include <math.h>

#include "pm3r_wire.h"

#if PM3R_DRIVE_HAVE_Q31
int pm3r_drive_rev_per_m_q31(double lead, int32_t *rev_per_m_q, uint8_t *fb)
{
    const double r = 6.283185307179586 / lead;
    if (!(r > 0.0) || !(r < 1073741824.0)) {
        return -1;
    }
    /* r = m 2^e, m in [0.5, 1): r 2^(30 - e) in [2^29, 2^30); fb = 30 - e lies in 0..61 for
     * r in [2^-31, 2^30), and a smaller r is no lead screw. */
    int e = 0;
    (void)frexp(r, &e);
    const int f = 30 - e;
    if (f < 0 || f > 61) {
        return -1;
    }
    const double y = nearbyint(ldexp(r, f));
    *rev_per_m_q = y >= 1073741824.0 ? (int32_t)1073741823 : (int32_t)y;
    *fb = (uint8_t)f;
    return 0;
}

/* round(x 2^-sh), ties up, for 0 <= sh <= 62, saturated to int32 with bit set in *sat. */
static int32_t narrow(int64_t x, int sh, uint8_t bit, uint8_t *sat)
{
    int64_t v = x;
    if (sh > 0) {
        v = (x >> sh) + ((x >> (sh - 1)) & 1);
    } else if (sh < 0) {
        const int64_t lim = INT64_MAX >> -sh;
        v = x > lim ? INT64_MAX : x < -lim ? INT64_MIN : x * (INT64_C(1) << -sh);
    }
    if (v > INT32_MAX) {
        *sat |= bit;
        return INT32_MAX;
    }
    if (v < INT32_MIN) {
        *sat |= bit;
        return INT32_MIN;
    }
    return (int32_t)v;
}

void pm3r_drive_servo_from_q31(int32_t rev_per_m_q, uint8_t fb, pm3r_q_len q, pm3r_q_vel qd,
                               pm3r_q_torque tau, int with_tau, pm3r_servo_cmd *cmd)
{
    uint8_t sat = 0u;
    /* q 2^-28 m times rev_per_m_q 2^-fb rad/m, in 2^-20 rad: |product| < 2^62. */
    cmd->theta_raw = narrow((int64_t)q * rev_per_m_q, PM3R_QF_LEN + (int)fb - PM3R_WIRE_FB_THETA, 1u, &sat);
    /* qd 2^-25 m/s, in 2^-17 rad/s. */
    cmd->omega_raw = narrow((int64_t)qd * rev_per_m_q, PM3R_QF_VEL + (int)fb - PM3R_WIRE_FB_OMEGA, 2u, &sat);
    uint8_t tau_sat = 0u;
    cmd->tau_raw = with_tau ? pm3r_wire_from_q(tau, PM3R_QF_TORQUE, PM3R_WIRE_FB_TAU, &tau_sat) : 0;
    sat |= tau_sat != 0u ? 4u : 0u;
    cmd->saturated = sat;
}
#endif
