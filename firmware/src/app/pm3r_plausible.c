/* pm3r_plausible.c: a setpoint checked against the one before it (pm3r_plausible.h). In
 * integers on the wire values: the q31 images' frame path has no floating point. */
#include "pm3r_plausible.h"

#include "pm3r_wire.h"

/* x h 2^-32, x in some unit per second and h a time step in 2^-32 s: x times that step,
 * truncated towards zero. By 32-bit halves, so that no product overflows and no division is
 * needed (a Cortex-M0+ divides 64-bit numbers in software, some 2,000 instructions each): for
 * |x| <= 2^58 and h < 2^37 (a step below 32 s) every partial product is below 2^63 and so is the
 * result (at most 2^58 x 2^5). */
static int64_t per_s(int64_t x, uint64_t h)
{
    const uint64_t ux = x < 0 ? (uint64_t)(-x) : (uint64_t)x;
    const uint64_t xh = ux >> 32, xl = ux & UINT64_C(0xFFFFFFFF);
    const uint64_t hh = h >> 32, hl = h & UINT64_C(0xFFFFFFFF);
    const uint64_t y = ((xh * hh) << 32) + xh * hl + xl * hh + ((xl * hl) >> 32);
    return x < 0 ? -(int64_t)y : (int64_t)y;
}

static int64_t abs64(int64_t x)
{
    return x < 0 ? -x : x;
}

int pm3r_setpoint_plausible(const pm3r_drive_knot *prev, const pm3r_drive_knot *next,
                            uint32_t dt_us, int32_t jerk_raw)
{
    if (dt_us == 0u || dt_us > PM3R_PLAUSIBLE_DT_MAX_US || jerk_raw < 0) {
        return 0;
    }
    /* Wire LSBs: phi 2^-31 rad, dphi 2^-27 rad/s, ddphi 2^-23 rad/s^2, dddphi 2^-17 rad/s^3
     * (pm3r_wire.h); each conversion below is a shift of the difference of those. */
    enum {
        DPHI_TO_PHI = PM3R_WIRE_FB_PHI - PM3R_WIRE_FB_DPHI,       /* 4 */
        DDPHI_TO_PHI = PM3R_WIRE_FB_PHI - PM3R_WIRE_FB_DDPHI,     /* 8 */
        DDPHI_TO_DPHI = PM3R_WIRE_FB_DPHI - PM3R_WIRE_FB_DDPHI,   /* 4 */
        J_TO_PHI = PM3R_WIRE_FB_PHI - PM3R_WIRE_FB_DDDPHI,        /* 14 */
        J_TO_DPHI = PM3R_WIRE_FB_DPHI - PM3R_WIRE_FB_DDDPHI,      /* 10 */
        J_TO_DDPHI = PM3R_WIRE_FB_DDPHI - PM3R_WIRE_FB_DDDPHI     /* 6 */
    };
    const int64_t j = jerk_raw;
    /* The step in 2^-32 s, rounded to nearest (dt_us < 2^24: no overflow): its relative error,
     * below 2^-33, is far inside the rounding allowance below. The one division here. */
    const uint64_t h = (((uint64_t)dt_us << 32) + 500000u) / 1000000u;
    /* Twice the Taylor remainders: 2 J dt^3 / 6 in 2^-31 rad (|.| < 2^58), 2 J dt^2 / 2 in
     * 2^-27 rad/s, 2 J dt in 2^-23 rad/s^2. */
    const int64_t bound_phi = per_s(per_s(per_s(j * (INT64_C(1) << J_TO_PHI), h), h), h) / 3;
    const int64_t bound_dphi = per_s(per_s(j * (INT64_C(1) << J_TO_DPHI), h), h);
    const int64_t bound_ddphi = per_s(2 * j * (INT64_C(1) << J_TO_DDPHI), h);
    /* Rounding: a value is taken as precise to one LSB of the coarser setpoint frame
     * (SetpointCompact: phi 2^-23 rad, dphi 2^-11 rad/s, ddphi 2^-7 rad/s^2) whichever frame
     * it came in (a host may round a Setpoint's values that far too), counted twice: the two
     * values compared, dphi0 over dt, ddphi0 over dt^2 / 2; and 16 LSBs for per_s's
     * truncations and the step's rounding. In Setpoint units: */
    const int64_t lsb_phi = INT64_C(1) << (PM3R_WIRE_FB_PHI - PM3R_WIRE_FB_C_PHI);       /* 2^8 */
    const int64_t lsb_dphi = INT64_C(1) << (PM3R_WIRE_FB_DPHI - PM3R_WIRE_FB_C_DPHI);    /* 2^16 */
    const int64_t lsb_ddphi = INT64_C(1) << (PM3R_WIRE_FB_DDPHI - PM3R_WIRE_FB_C_DDPHI); /* 2^16 */
    const int64_t slack_phi = 16 + 4 * lsb_phi + per_s(2 * lsb_dphi * (INT64_C(1) << DPHI_TO_PHI), h) +
                              per_s(per_s(lsb_ddphi * (INT64_C(1) << DDPHI_TO_PHI), h), h);
    const int64_t slack_dphi = 16 + 4 * lsb_dphi + per_s(2 * lsb_ddphi * (INT64_C(1) << DDPHI_TO_DPHI), h);
    const int64_t slack_ddphi = 16 + 4 * lsb_ddphi;
    for (int i = 0; i < 3; ++i) {
        const int64_t phi0 = prev->raw[PM3R_DRIVE_PHI][i], phi1 = next->raw[PM3R_DRIVE_PHI][i];
        const int64_t v0 = prev->raw[PM3R_DRIVE_DPHI][i], v1 = next->raw[PM3R_DRIVE_DPHI][i];
        const int64_t a0 = prev->raw[PM3R_DRIVE_DDPHI][i], a1 = next->raw[PM3R_DRIVE_DDPHI][i];
        /* dphi0 dt in 2^-31 rad: |dphi0 2^4| <= 2^35; ddphi0 dt^2 / 2: |ddphi0 2^7| <= 2^38. */
        const int64_t phi_pred = phi0 + per_s(v0 * (INT64_C(1) << DPHI_TO_PHI), h) +
                                 per_s(per_s(a0 * (INT64_C(1) << (DDPHI_TO_PHI - 1)), h), h);
        const int64_t dphi_pred = v0 + per_s(a0 * (INT64_C(1) << DDPHI_TO_DPHI), h);
        if (abs64(phi1 - phi_pred) > bound_phi + slack_phi ||
            abs64(v1 - dphi_pred) > bound_dphi + slack_dphi ||
            abs64(a1 - a0) > bound_ddphi + slack_ddphi) {
            return 0;
        }
    }
    return 1;
}
