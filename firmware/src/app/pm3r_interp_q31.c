/* pm3r_interp_q31.c: the drive's interpolation between two setpoints in integers only
 * (pm3r_drive.h, "Interpolation" and pm3r_drive_segment_q31), the twin of pm3r_interp_f32.c:
 * the same quintic and cubic Hermite interpolants (their coefficients are derived there), for a
 * q31 drive on a core with no FPU. Nothing here is float: the identifiers are poisoned.
 *
 * Setup works in int64 in "wide" units, 2^-(F_q + G) of quantity q's unit (F_q the wire's
 * fraction bits, G = 4 guard bits), then stores each coefficient set as int32 with a block
 * exponent. The step h enters as h_s = h_us * 1e-6, with 1e-6 s as M 2^-51 (M = 2251799814,
 * relative error 1.4e-10) and the product normalised to a 32-bit mantissa (truncated: relative
 * error below 2^-31), so h y' and h^2 y'' are one 32 x 32 -> 64-bit product and a rounding
 * shift each. Every wide value is held within +-2^56 (saturated beyond), which no segment of
 * h < 2^24 us (16.7 s, beyond the longest watchdog) reaches with wire-range knots, so that the
 * sums of the Hermite weights (at most 54 times that) cannot overflow int64. */
#include "pm3r/pm3r_compiler.h"
#include "pm3r_interp.h"

#include <string.h>

#include "pm3r_wire.h"

PM3R_POISON_FLOAT

#define GUARD 4
/* 1e-6 in Q51: round(2^51 / 10^6). */
#define US_Q51 UINT64_C(2251799814)
#define WIDE_MAX (INT64_C(1) << 56)
/* Stored coefficients stay within +-2^28 (pm3r_drive.h). */
#define COEF_MAX (INT64_C(1) << 28)

static const int kFb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI,
                           PM3R_WIRE_FB_DDDPHI};

static int64_t clamp_wide(int64_t x)
{
    return x > WIDE_MAX ? WIDE_MAX : x < -WIDE_MAX ? -WIDE_MAX : x;
}

/* x 2^sh, rounded to nearest (ties up) for sh < 0, saturated to +-2^56 for sh > 0. */
static int64_t shift_wide(int64_t x, int sh)
{
    if (sh < 0) {
        if (sh <= -63) {
            return 0;
        }
        /* |x| < 2^63: a shift by 7 or more lands within 2^56 without a clamp. */
        const int64_t r = (x + (INT64_C(1) << (-sh - 1))) >> -sh;
        return sh <= -7 ? r : clamp_wide(r);
    }
    if (sh > 56) {
        return x > 0 ? WIDE_MAX : x < 0 ? -WIDE_MAX : 0;
    }
    const int64_t lim = WIDE_MAX >> sh;
    return x > lim ? WIDE_MAX : x < -lim ? -WIDE_MAX : x * (INT64_C(1) << sh);
}

/* A positive duration as m 2^e (m < 2^32). */
typedef struct {
    uint32_t m;
    int e;
} mant;

static mant normalise(uint64_t x, int e)
{
    const int bits = x == 0u ? 0 : 64 - __builtin_clzll(x);
    const int sh = bits > 32 ? bits - 32 : 0;
    return (mant){(uint32_t)(x >> sh), e + sh};
}

/* raw 2^-fb_raw times the duration d, in wide units of the quantity with fb_out (its wire
 * fraction bits), halved when half is 1. |raw| < 2^31 and m < 2^32: the product is exact. */
PM3R_INLINE int64_t scale(int32_t raw, int fb_raw, mant d, int fb_out, int half)
{
    const int64_t p = (int64_t)raw * (int64_t)d.m;
    return shift_wide(p, d.e - fb_raw + fb_out + GUARD - half);
}

/* x / h_us rounded to nearest, as x rs_q63 2^-63 with rs_q63 = floor(2^63 / h_us): a 64 x 64
 * -> 128-bit product from 32-bit halves (|x| < 2^53, rs_q63 <= 2^63), so no division runs per
 * segment but the one of rs_q63. rs_q63 falls short of 2^63 / h_us by less than 1, which moves
 * the quotient by less than |x| 2^-63 < 2^-10. */
static int64_t div_h(int64_t x, uint64_t rs_q63)
{
    const uint64_t a = x < 0 ? (uint64_t)(-x) : (uint64_t)x;
    const uint64_t ah = a >> 32, al = a & 0xFFFFFFFFu;
    const uint64_t rh = rs_q63 >> 32, rl = rs_q63 & 0xFFFFFFFFu;
    /* a r = ah rh 2^64 + (ah rl + al rh) 2^32 + al rl, with ah < 2^21, rh <= 2^31: the middle
     * sum stays below 2^64. */
    const uint64_t mid = ah * rl + al * rh + ((al * rl) >> 32) + (UINT64_C(1) << 30);
    const uint64_t q = 2u * ah * rh + (mid >> 31);
    return x < 0 ? -(int64_t)q : (int64_t)q;
}

/* knot 1 minus knot 0 of quantity q, axis i, in wide units (exact). */
static int64_t step_wide(const pm3r_drive_knot *k0, const pm3r_drive_knot *k1, int q, int i)
{
    return ((int64_t)k1->raw[q][i] - (int64_t)k0->raw[q][i]) * (INT64_C(1) << GUARD);
}

/* Stores n wide coefficients as int32 with the least block exponent that keeps each within
 * +-2^28 after rounding. */
static uint8_t store(const int64_t *c, int n, int32_t *out)
{
    int64_t m = 0;
    for (int k = 0; k < n; ++k) {
        const int64_t a = c[k] < 0 ? -c[k] : c[k];
        m = a > m ? a : m;
    }
    /* The bit length of m less 28 brings m below 2^28 (its rounding at most to 2^28); one
     * less may still round to within 2^28. */
    int sh = m > COEF_MAX ? 64 - __builtin_clzll((uint64_t)m) - 28 : 0;
    if (sh > 0 && ((m + ((INT64_C(1) << (sh - 1)) >> 1)) >> (sh - 1)) <= COEF_MAX) {
        --sh;
    }
    for (int k = 0; k < n; ++k) {
        out[k] = sh == 0 ? (int32_t)c[k]
                         : (int32_t)((c[k] + (INT64_C(1) << (sh - 1))) >> sh);
    }
    return (uint8_t)sh;
}

/* The quintic of quantity q (value from q, derivatives from q + 1 and q + 2), axis i. */
static uint8_t quintic(const pm3r_drive_knot *k0, const pm3r_drive_knot *k1, int q, int i,
                       mant h, mant h2, int32_t out[5])
{
    const int fb = kFb[q];
    const int64_t c1 = scale(k0->raw[q + 1][i], kFb[q + 1], h, fb, 0);
    const int64_t c2x2 = scale(k0->raw[q + 2][i], kFb[q + 2], h2, fb, 0);
    const int64_t c2 = scale(k0->raw[q + 2][i], kFb[q + 2], h2, fb, 1);
    const int64_t d1h = scale(k1->raw[q + 1][i], kFb[q + 1], h, fb, 0);
    const int64_t dd1h2 = scale(k1->raw[q + 2][i], kFb[q + 2], h2, fb, 0);
    const int64_t P = step_wide(k0, k1, q, i) - c1 - c2;
    const int64_t V = d1h - c1 - c2x2;
    const int64_t A = dd1h2 - c2x2;
    /* A / 2 rounded (ties up): half a wide LSB. */
    const int64_t half_a = (A + 1) >> 1;
    const int64_t c[5] = {c1, c2, 10 * P - 4 * V + half_a, -15 * P + 7 * V - A,
                          6 * P - 3 * V + half_a};
    return store(c, 5, out);
}

void pm3r_drive_segment_setup_q31(pm3r_drive_segment_q31 *seg, const pm3r_drive_knot *k0,
                                  const pm3r_drive_knot *k1)
{
    seg->k0 = *k0;
    seg->k1 = *k1;
    seg->h_us = k1->t_us - k0->t_us;
    if (seg->h_us == 0u) {
        seg->rs_q63 = 0u;
        memset(seg->phi, 0, sizeof seg->phi);
        memset(seg->dphi, 0, sizeof seg->dphi);
        memset(seg->ddphi, 0, sizeof seg->ddphi);
        memset(seg->dddphi, 0, sizeof seg->dddphi);
        memset(seg->shift, 0, sizeof seg->shift);
        return;
    }
    seg->rs_q63 = (UINT64_C(1) << 63) / seg->h_us;
    /* h in seconds, then h^2, each as a 32-bit mantissa: h_s = h_us * US_Q51 * 2^-51. */
    const mant h = normalise((uint64_t)seg->h_us * US_Q51, -51);
    const mant h2 = normalise((uint64_t)h.m * (uint64_t)h.m, 2 * h.e);
    for (int i = 0; i < 3; ++i) {
        seg->shift[PM3R_DRIVE_PHI][i] = quintic(k0, k1, PM3R_DRIVE_PHI, i, h, h2, seg->phi[i]);
        seg->shift[PM3R_DRIVE_DPHI][i] = quintic(k0, k1, PM3R_DRIVE_DPHI, i, h, h2, seg->dphi[i]);
        /* The cubic of ddphi from ddphi and dddphi: c1 = h y0', A = step - c1, B = h y1' - c1,
         * c2 = 3 A - B, c3 = B - 2 A; its time derivative less y0' is s (d1 + d2 s) with
         * d1 = 2 c2 / h = 6 step / h - 4 y0' - 2 y1' and d2 = 3 c3 / h = 3 (y0' + y1') -
         * 6 step / h, in the jerk's wide units. */
        const int fb = kFb[PM3R_DRIVE_DDPHI];
        const int64_t step = step_wide(k0, k1, PM3R_DRIVE_DDPHI, i);
        const int64_t c1 = scale(k0->raw[PM3R_DRIVE_DDDPHI][i], kFb[PM3R_DRIVE_DDDPHI], h, fb, 0);
        const int64_t d1h = scale(k1->raw[PM3R_DRIVE_DDDPHI][i], kFb[PM3R_DRIVE_DDDPHI], h, fb, 0);
        const int64_t A = step - c1;
        const int64_t B = d1h - c1;
        const int64_t cubic[3] = {c1, 3 * A - B, B - 2 * A};
        seg->shift[PM3R_DRIVE_DDPHI][i] = store(cubic, 3, seg->ddphi[i]);
        /* 6 step / h in the jerk's wide units: a raw step of ddphi is 2^-23 rad/s^2, the
         * jerk's wide unit 2^-(17 + G) rad/s^3, so 6 step 2^-23 10^6 / h_us 2^21 =
         * step 1.5e6 / h_us (|step| 1.5e6 < 2^53: exact in int64), through the reciprocal. */
        const int64_t six_step_h = div_h(((int64_t)k1->raw[PM3R_DRIVE_DDPHI][i] -
                                          (int64_t)k0->raw[PM3R_DRIVE_DDPHI][i]) * INT64_C(1500000),
                                         seg->rs_q63);
        const int64_t j0 = (int64_t)k0->raw[PM3R_DRIVE_DDDPHI][i] * (INT64_C(1) << GUARD);
        const int64_t j1 = (int64_t)k1->raw[PM3R_DRIVE_DDDPHI][i] * (INT64_C(1) << GUARD);
        const int64_t jerk[2] = {clamp_wide(six_step_h - 4 * j0 - 2 * j1),
                                 clamp_wide(3 * (j0 + j1) - six_step_h)};
        seg->shift[PM3R_DRIVE_DDDPHI][i] = store(jerk, 2, seg->dddphi[i]);
    }
}

static const int kQf[4] = {PM3R_QF_ANGLE, PM3R_QF_RATE, PM3R_QF_ANGACC, PM3R_QF_ANGJERK};

/* a s, s in Q0.31 (below 2^31, so a signed int32: one 32 x 32 -> 64-bit signed multiply),
 * rounded to nearest (ties up); |result| <= |a|. */
static int32_t mul_s(int32_t a, int32_t s)
{
    return (int32_t)(((int64_t)a * s + (INT64_C(1) << 30)) >> 31);
}

/* Knot raw value plus an increment of inc wide units (|inc| <= 2^62), in the core's Q format
 * with qf fraction bits: one rounding (ties up), saturated to int32. */
PM3R_INLINE int32_t core_from_wide(int32_t raw, int fb, int64_t inc, int qf)
{
    const int sh = fb + GUARD - qf;
    const int64_t wide = (int64_t)raw * (INT64_C(1) << GUARD) + inc;
    const int64_t v = (wide + (INT64_C(1) << (sh - 1))) >> sh;
    return v > INT32_MAX ? INT32_MAX : v < INT32_MIN ? INT32_MIN : (int32_t)v;
}

/* Knot raw value plus an increment of delta 2^shift wide units, in the core's Q format with
 * qf fraction bits: one rounding (ties up), saturated to int32. */
PM3R_INLINE int32_t to_core(int32_t raw, int fb, int32_t delta, int shift, int qf)
{
    /* delta 2^shift exactly while that stays within 2^62, else saturated there (beyond any
     * format the core takes). */
    const int64_t lim = shift >= 62 ? 0 : INT64_C(1) << (62 - shift);
    const int64_t inc = delta == 0      ? 0
                        : delta >= lim  ? INT64_C(1) << 62
                        : delta <= -lim ? -(INT64_C(1) << 62)
                                        : (int64_t)delta * (INT64_C(1) << shift);
    return core_from_wide(raw, fb, inc, qf);
}

void pm3r_drive_knot_to_q31(const pm3r_drive_knot *k, pm3r_setpoint_q31 *out)
{
    for (int i = 0; i < 3; ++i) {
        out->phi[i] = pm3r_wire_to_q(k->raw[PM3R_DRIVE_PHI][i], PM3R_WIRE_FB_PHI, PM3R_QF_ANGLE);
        out->dphi[i] = pm3r_wire_to_q(k->raw[PM3R_DRIVE_DPHI][i], PM3R_WIRE_FB_DPHI, PM3R_QF_RATE);
        out->ddphi[i] = pm3r_wire_to_q(k->raw[PM3R_DRIVE_DDPHI][i], PM3R_WIRE_FB_DDPHI, PM3R_QF_ANGACC);
        out->dddphi[i] =
            pm3r_wire_to_q(k->raw[PM3R_DRIVE_DDDPHI][i], PM3R_WIRE_FB_DDDPHI, PM3R_QF_ANGJERK);
    }
}

void pm3r_drive_knot_extrapolate_q31(const pm3r_drive_knot *k, uint32_t dt_us,
                                     pm3r_setpoint_q31 *out)
{
    /* dt, dt^2 / 2 (by scale's halving) and dt^3 / 6 in seconds as 32-bit mantissas, as the
     * segment's h and h^2: dt_s = dt_us * US_Q51 * 2^-51. dt^3 / 6 takes its 1/6 as one
     * integer division of the 64-bit product (exact to its last bit). */
    const mant t1 = normalise((uint64_t)dt_us * US_Q51, -51);
    const mant t2 = normalise((uint64_t)t1.m * (uint64_t)t1.m, 2 * t1.e);
    const mant t3_6 = normalise((uint64_t)t2.m * (uint64_t)t1.m / 6u, t2.e + t1.e);
    int32_t *dst[4] = {out->phi, out->dphi, out->ddphi, out->dddphi};
    for (int i = 0; i < 3; ++i) {
        const int32_t v = k->raw[PM3R_DRIVE_DPHI][i];
        const int32_t a = k->raw[PM3R_DRIVE_DDPHI][i];
        const int32_t j = k->raw[PM3R_DRIVE_DDDPHI][i];
        /* Increments in each quantity's wide units; each term within +-2^56 (scale), so
         * the sums stay far inside int64. */
        int64_t inc[4];
        inc[PM3R_DRIVE_PHI] = scale(v, kFb[PM3R_DRIVE_DPHI], t1, kFb[PM3R_DRIVE_PHI], 0) +
                              scale(a, kFb[PM3R_DRIVE_DDPHI], t2, kFb[PM3R_DRIVE_PHI], 1) +
                              scale(j, kFb[PM3R_DRIVE_DDDPHI], t3_6, kFb[PM3R_DRIVE_PHI], 0);
        inc[PM3R_DRIVE_DPHI] = scale(a, kFb[PM3R_DRIVE_DDPHI], t1, kFb[PM3R_DRIVE_DPHI], 0) +
                               scale(j, kFb[PM3R_DRIVE_DDDPHI], t2, kFb[PM3R_DRIVE_DPHI], 1);
        inc[PM3R_DRIVE_DDPHI] = scale(j, kFb[PM3R_DRIVE_DDDPHI], t1, kFb[PM3R_DRIVE_DDPHI], 0);
        inc[PM3R_DRIVE_DDDPHI] = 0;
        for (int q = 0; q < 4; ++q) {
            dst[q][i] = core_from_wide(k->raw[q][i], kFb[q], inc[q], kQf[q]);
        }
    }
}

void pm3r_drive_segment_eval_q31(const pm3r_drive_segment_q31 *seg, uint32_t t_us,
                                 pm3r_setpoint_q31 *out)
{
    const uint32_t dt = t_us - seg->k0.t_us;
    if (dt == 0u && seg->h_us != 0u) {
        pm3r_drive_knot_to_q31(&seg->k0, out);
        return;
    }
    /* At t1, or past it (held at t1 rather than extrapolated). */
    if (dt >= seg->h_us) {
        pm3r_drive_knot_to_q31(&seg->k1, out);
        return;
    }
    /* dt < h_us: dt rs_q63 < 2^63, and s < 2^31. */
    const int32_t s = (int32_t)(((uint64_t)dt * seg->rs_q63) >> 32);
    for (int i = 0; i < 3; ++i) {
        const int32_t *p = seg->phi[i];
        const int32_t *v = seg->dphi[i];
        const int32_t *a = seg->ddphi[i];
        const int32_t *j = seg->dddphi[i];
        int32_t delta[4];
        delta[PM3R_DRIVE_PHI] = mul_s(p[0] + mul_s(p[1] + mul_s(p[2] + mul_s(p[3] + mul_s(p[4], s), s), s), s), s);
        delta[PM3R_DRIVE_DPHI] = mul_s(v[0] + mul_s(v[1] + mul_s(v[2] + mul_s(v[3] + mul_s(v[4], s), s), s), s), s);
        delta[PM3R_DRIVE_DDPHI] = mul_s(a[0] + mul_s(a[1] + mul_s(a[2], s), s), s);
        delta[PM3R_DRIVE_DDDPHI] = mul_s(j[0] + mul_s(j[1], s), s);
        /* one call per quantity, so that each one's formats are constants */
        out->phi[i] = to_core(seg->k0.raw[PM3R_DRIVE_PHI][i], PM3R_WIRE_FB_PHI,
                              delta[PM3R_DRIVE_PHI], seg->shift[PM3R_DRIVE_PHI][i], PM3R_QF_ANGLE);
        out->dphi[i] = to_core(seg->k0.raw[PM3R_DRIVE_DPHI][i], PM3R_WIRE_FB_DPHI,
                               delta[PM3R_DRIVE_DPHI], seg->shift[PM3R_DRIVE_DPHI][i], PM3R_QF_RATE);
        out->ddphi[i] = to_core(seg->k0.raw[PM3R_DRIVE_DDPHI][i], PM3R_WIRE_FB_DDPHI,
                                delta[PM3R_DRIVE_DDPHI], seg->shift[PM3R_DRIVE_DDPHI][i],
                                PM3R_QF_ANGACC);
        out->dddphi[i] = to_core(seg->k0.raw[PM3R_DRIVE_DDDPHI][i], PM3R_WIRE_FB_DDDPHI,
                                 delta[PM3R_DRIVE_DDDPHI], seg->shift[PM3R_DRIVE_DDDPHI][i],
                                 PM3R_QF_ANGJERK);
    }
}
