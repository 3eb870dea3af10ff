/* pm3r_wire.h: the drive's conversions between the DBC's raw integers and the cores' values.
 *
 * Every scale of firmware/protocol/pm3r.dbc is a power of two, 2^-fb ("fraction bits" fb,
 * listed below; tests/unit/test_protocol_frames.c checks them against the generated
 * _decode functions, so the DBC stays the one definition). Hence:
 *   raw -> float: (float)raw * 2^-fb, one rounding (to float's 24 bits), no other error;
 *   float -> raw: x * 2^fb is exact, then rounded to nearest: within half an LSB, clamped to
 *                 the int32 range (the caller flags a clamp; cantools' _encode would cast out
 *                 of range values with undefined behaviour instead);
 *   raw <-> q31:  shifts between the wire's and the Q format's fraction bits, rounded to
 *                 nearest going right, clamped going left. */
#ifndef PM3R_WIRE_H
#define PM3R_WIRE_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "pm3r/pm3r_compiler.h"

/* Setpoint */
#define PM3R_WIRE_FB_PHI 31
#define PM3R_WIRE_FB_DPHI 27
#define PM3R_WIRE_FB_DDPHI 23
#define PM3R_WIRE_FB_DDDPHI 17
/* Wrench */
#define PM3R_WIRE_FB_FORCE 18
#define PM3R_WIRE_FB_POINT 31
#define PM3R_WIRE_FB_MOMENT 22
/* Status and Decomp */
#define PM3R_WIRE_FB_Q 31
#define PM3R_WIRE_FB_QD 28
#define PM3R_WIRE_FB_QDD 24
#define PM3R_WIRE_FB_TAU 27
#define PM3R_WIRE_FB_POWER 20
#define PM3R_WIRE_FB_THETA 20
#define PM3R_WIRE_FB_OMEGA 17
/* Servo */
#define PM3R_WIRE_FB_FOLLOWING 28
/* SetpointCompact: phi, dphi, ddphi (Setpoint's raw = these x 2^(Setpoint's fb - these)) */
#define PM3R_WIRE_FB_C_PHI 23
#define PM3R_WIRE_FB_C_DPHI 11
#define PM3R_WIRE_FB_C_DDPHI 7
/* Compact: tau, omega_cmd, following_error (theta_cmd is PM3R_WIRE_FB_THETA, wrapping) */
#define PM3R_WIRE_FB_C_TAU 19
#define PM3R_WIRE_FB_C_OMEGA 7
#define PM3R_WIRE_FB_C_FOLLOWING 11

/* 2^fb as a float, built from its bits (exponent 127 + fb, mantissa 0): exact for
 * 0 <= fb <= 127, and no int-to-float conversion where fb is not a constant. */
static inline float pm3r_wire_pow2f(int fb)
{
    const uint32_t bits = (uint32_t)(127 + fb) << 23;
    float f;
    memcpy(&f, &bits, sizeof f);
    return f;
}

/* 2^-fb as a float, built from its bits (exponent 127 - fb, mantissa 0): exact for
 * 0 <= fb <= 126, and a multiply instead of a divide where fb is not a constant. */
static inline float pm3r_wire_pow2f_neg(int fb)
{
    const uint32_t bits = (uint32_t)(127 - fb) << 23;
    float f;
    memcpy(&f, &bits, sizeof f);
    return f;
}

static inline float pm3r_wire_to_float(int32_t raw, int fb)
{
    return (float)raw * pm3r_wire_pow2f_neg(fb);
}

/* y (|y| < 2^31) rounded to nearest, ties to even, as lrintf in the default rounding mode but
 * inline (newlib's lrintf is a library call of some 27 instructions on the M4F, called eight
 * times a control cycle): below 2^23 in magnitude, adding 2^23 of y's sign puts the sum where
 * float's LSB is 1, so that addition rounds y to an integer and taking 2^23 away again is
 * exact; from 2^23 up every float is an integer already. */
PM3R_INLINE int32_t pm3r_wire_round_f(float y)
{
#if defined(__GNUC__) && defined(__ARM_FP) && (__ARM_FP & 4) && !defined(__aarch64__)
    /* An FPU (Cortex-M4F/M7): vcvtr rounds by FPSCR's mode, to nearest ties to even as the
     * reset leaves it, in one instruction (the same integer as below for |y| < 2^31). */
    int32_t out;
    float t = y;
    __asm__("vcvtr.s32.f32 %1, %1\n\tvmov %0, %1" : "=r"(out), "+t"(t));
    return out;
#else
    const float two23 = 8388608.0f;
    float r = y;
    if (y >= 0.0f) {
        if (y < two23) {
            r = (y + two23) - two23;
        }
    } else if (y > -two23) {
        r = (y - two23) + two23;
    }
    return (int32_t)r;
#endif
}

/* x in units of 2^-fb, rounded to nearest (ties to even), clamped to int32; *saturated is set
 * to 1 on a clamp (NaN clamps to 0), left alone otherwise. Forced inline: called with a
 * constant fb eight times a control cycle, where a call costs more than the conversion. */
PM3R_INLINE int32_t pm3r_wire_from_float(float x, int fb, uint8_t *saturated)
{
    const float y = x * pm3r_wire_pow2f(fb);
    /* 2147483648.0f is 2^31 exactly; the largest float below it is 2^31 - 128. The in-range
     * test first, once (NaN fails it), the clamps after. */
    if (y < 2147483648.0f && y >= -2147483648.0f) {
        return pm3r_wire_round_f(y);
    }
    *saturated = 1u;
    if (y >= 2147483648.0f) {
        return INT32_MAX;
    }
    return y < 0.0f ? INT32_MIN : 0;
}

/* A Q-format value with q_fb fraction bits in units of 2^-wire_fb (wire_fb >= q_fb), clamped. */
static inline int32_t pm3r_wire_from_q(int32_t q, int q_fb, int wire_fb, uint8_t *saturated)
{
    const int64_t y = (int64_t)q * (int64_t)(INT64_C(1) << (wire_fb - q_fb));
    if (y > INT32_MAX) {
        *saturated = 1u;
        return INT32_MAX;
    }
    if (y < INT32_MIN) {
        *saturated = 1u;
        return INT32_MIN;
    }
    return (int32_t)y;
}

/* A wire value in a Q format with q_fb fraction bits (q_fb <= wire_fb), rounded to nearest
 * (ties up). Never overflows: the shift only shrinks the value. Right shifts of negative
 * values are arithmetic on every compiler this project uses (GCC documents it). */
static inline int32_t pm3r_wire_to_q(int32_t raw, int wire_fb, int q_fb)
{
    const int shift = wire_fb - q_fb;
    if (shift == 0) {
        return raw;
    }
    return (int32_t)(((int64_t)raw + (INT64_C(1) << (shift - 1))) >> shift);
}

/* A float in a Q format with q_fb fraction bits, rounded to nearest, clamped to int32 (the
 * core then refuses the value as beyond its limits). */
static inline int32_t pm3r_wire_float_to_q(float x, int q_fb)
{
    uint8_t ignored = 0u;
    return pm3r_wire_from_float(x, q_fb, &ignored);
}

#endif
