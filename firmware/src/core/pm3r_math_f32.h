/* pm3r_math_f32.h: internal helpers of the float core: 3-vector algebra and a sine/cosine of
 * the three orientation angles that needs no libm.
 *
 * Everything is static inline so that the float core links on any target without libm: the only
 * non-trivial operation it needs from the compiler is __builtin_sqrtf, which the Cortex-M4F/M7
 * builds (-fno-math-errno) turn into one vsqrt.f32 and the host into sqrtss. */
#ifndef PM3R_MATH_F32_H
#define PM3R_MATH_F32_H

#include <stdint.h>

#include "pm3r/pm3r_compiler.h"

/* 2 pi in float (nearest to 6.283185307...). */
#define PM3R_TWO_PI_F32 6.28318530717958647692f

/* Largest |phi| the sine/cosine below is accurate for: its range reduction k PIO4_1 is exact for
 * |k| < 2^16 and k PIO4_2 for |k| < 2^12, and the argument error grows as |k| ulp(PIO4_3);
 * 64 rad keeps |k| <= 82 and the reduced argument within 1e-12 rad of exact (test_core_f32.c
 * measures the whole range). pm3r_init_f32 refuses a larger limits.phi_max. */
#define PM3R_PHI_RANGE_F32 64.0f

/* Helpers are forced inline where the compiler allows it (PM3R_INLINE, pm3r/pm3r_compiler.h):
 * the step functions are straight-line code per chain, and a call per 3-vector operation would
 * cost more than the operation. */

/* a*b + c as one fused instruction where the FPU has one (Cortex-M4F/M7: vfma.f32, signalled by
 * __FP_FAST_FMAF), else as a multiply and an add. The build's -std=c11 sets -ffp-contract=off,
 * so the compiler would not fuse them on its own; fusing changes results by at most one
 * rounding per operation, which the accuracy budget of the float core allows for. */
#if defined(__FP_FAST_FMAF)
#define PM3R_FMA_F32(a, b, c) __builtin_fmaf((a), (b), (c))
#else
#define PM3R_FMA_F32(a, b, c) ((a) * (b) + (c))
#endif

PM3R_INLINE float pm3r_dot3_f32(const float a[3], const float b[3])
{
    return PM3R_FMA_F32(a[2], b[2], PM3R_FMA_F32(a[1], b[1], a[0] * b[0]));
}

/* a . b + c */
PM3R_INLINE float pm3r_dot3_add_f32(const float a[3], const float b[3], float c)
{
    return PM3R_FMA_F32(a[2], b[2], PM3R_FMA_F32(a[1], b[1], PM3R_FMA_F32(a[0], b[0], c)));
}

/* y += a x b; y may not alias a or b. */
PM3R_INLINE void pm3r_cross_add3_f32(float y[3], const float a[3], const float b[3])
{
    y[0] = PM3R_FMA_F32(a[1], b[2], PM3R_FMA_F32(-a[2], b[1], y[0]));
    y[1] = PM3R_FMA_F32(a[2], b[0], PM3R_FMA_F32(-a[0], b[2], y[1]));
    y[2] = PM3R_FMA_F32(a[0], b[1], PM3R_FMA_F32(-a[1], b[0], y[2]));
}

/* out = a x b; out may not alias a or b. */
PM3R_INLINE void pm3r_cross3_f32(float out[3], const float a[3], const float b[3])
{
    out[0] = PM3R_FMA_F32(a[1], b[2], -(a[2] * b[1]));
    out[1] = PM3R_FMA_F32(a[2], b[0], -(a[0] * b[2]));
    out[2] = PM3R_FMA_F32(a[0], b[1], -(a[1] * b[0]));
}

/* y += s x */
PM3R_INLINE void pm3r_axpy3_f32(float y[3], float s, const float x[3])
{
    y[0] = PM3R_FMA_F32(s, x[0], y[0]);
    y[1] = PM3R_FMA_F32(s, x[1], y[1]);
    y[2] = PM3R_FMA_F32(s, x[2], y[2]);
}

/* out = y + s x; out may alias y. */
PM3R_INLINE void pm3r_madd3_f32(float out[3], const float y[3], float s, const float x[3])
{
    out[0] = PM3R_FMA_F32(s, x[0], y[0]);
    out[1] = PM3R_FMA_F32(s, x[1], y[1]);
    out[2] = PM3R_FMA_F32(s, x[2], y[2]);
}

/* out = s x */
PM3R_INLINE void pm3r_scale3_f32(float out[3], float s, const float x[3])
{
    out[0] = s * x[0];
    out[1] = s * x[1];
    out[2] = s * x[2];
}

/* y += x */
PM3R_INLINE void pm3r_add3_f32(float y[3], const float x[3])
{
    y[0] += x[0];
    y[1] += x[1];
    y[2] += x[2];
}

/* out = A x */
PM3R_INLINE void pm3r_mat3_mul_f32(float out[3], const float A[3][3], const float x[3])
{
    out[0] = pm3r_dot3_f32(A[0], x);
    out[1] = pm3r_dot3_f32(A[1], x);
    out[2] = pm3r_dot3_f32(A[2], x);
}

/* y += A x */
PM3R_INLINE void pm3r_mat3_mul_add_f32(float y[3], const float A[3][3], const float x[3])
{
    y[0] = pm3r_dot3_add_f32(A[0], x, y[0]);
    y[1] = pm3r_dot3_add_f32(A[1], x, y[1]);
    y[2] = pm3r_dot3_add_f32(A[2], x, y[2]);
}

/* out = A^T x */
PM3R_INLINE void pm3r_mat3t_mul_f32(float out[3], const float A[3][3], const float x[3])
{
    out[0] = PM3R_FMA_F32(A[2][0], x[2], PM3R_FMA_F32(A[1][0], x[1], A[0][0] * x[0]));
    out[1] = PM3R_FMA_F32(A[2][1], x[2], PM3R_FMA_F32(A[1][1], x[1], A[0][1] * x[0]));
    out[2] = PM3R_FMA_F32(A[2][2], x[2], PM3R_FMA_F32(A[1][2], x[1], A[0][2] * x[0]));
}

/* The bits of |x|: for a finite limit L >= 0, |x| <= L exactly when
 * pm3r_abs_bits_f32(x) <= pm3r_abs_bits_f32(L), and a NaN or an infinity is above every such L
 * (IEEE 754 orders non-negative floats like their bit patterns). */
PM3R_INLINE uint32_t pm3r_abs_bits_f32(float x)
{
    union { float f; uint32_t u; } v;
    v.f = x;
    return v.u & 0x7fffffffu;
}

/* The bits of x. */
PM3R_INLINE uint32_t pm3r_bits_f32(float x)
{
    union { float f; uint32_t u; } v;
    v.f = x;
    return v.u;
}

/* The sign bit of x, as 0 or 0x80000000 (set for -0.0 too). */
PM3R_INLINE uint32_t pm3r_sign_bit_f32(float x)
{
    union { float f; uint32_t u; } v;
    v.f = x;
    return v.u & 0x80000000u;
}

/* sin and cos of x[k] (rad), k = 0..2, each |x[k]| <= PM3R_PHI_RANGE_F32.
 *
 * Range reduction to an octant: k = nearest integer to x 4/pi, found by adding 1.5 2^23 (the
 * sum's last mantissa bits are then k itself, in two's complement), and r = x - k pi/4 with
 * pi/4 split in three (Cody and Waite; PIO4_1 has 8 significant bits, so k PIO4_1 is exact,
 * PIO4_2 and PIO4_3 carry the rest), |r| <= pi/8 (+1 ulp). Then minimax polynomials on
 * [-pi/8, pi/8] (fitted for this core: relative error 2.8e-8 for sin r = r + r^3 (S1 + S2 r^2),
 * 3e-10 for cos r = 1 - r^2/2 + r^4 (C1 + C2 r^2)), one r^2 shared by both, and the octant
 * k mod 8 turns them by k pi/4:
 *   sin x = sin r cos(k pi/4) + cos r sin(k pi/4),  cos x = cos r cos(k pi/4) - sin r sin(k pi/4),
 * with cos and sin of k pi/4 in {0, +-1, +-sqrt(1/2)} from a table: no branch. Measured on
 * |x| <= 64 rad against the C library in double (test_core_f32.c, host build, where a*b + c is
 * rounded twice): absolute error <= 1.25e-7, and relative error <= 1.82e-7 (1.5 ulp) on
 * |x| <= pi/4; with fused multiply-adds (emulated) 1.25e-7 and 1.52e-7. The three angles are
 * written as three lanes of one straight-line block, so that the three dependency chains
 * interleave. Needs the default rounding mode (to nearest). */
typedef struct pm3r_sincos_lane_f32 {
    float r, z;    /* reduced argument (rad) and its square */
    uint32_t oct;  /* k mod 8 */
} pm3r_sincos_lane_f32;

PM3R_INLINE void pm3r_sincos_reduce_f32(float x, pm3r_sincos_lane_f32 *lane)
{
    const float four_over_pi = 1.27323954473516268615f;
    const float round_magic = 12582912.0f;            /* 1.5 2^23 */
    const float pio4_1 = 0.78515625f;                 /* 201/256, exact */
    const float pio4_2 = 2.4187564849853515625e-4f;   /* 12 significant bits: exact in float */
    const float pio4_3 = 3.77489497744594108e-8f;     /* the rest */
    union { float f; uint32_t u; } y;
    y.f = PM3R_FMA_F32(x, four_over_pi, round_magic); /* 1.5 2^23 + k: |k| < 2^22 */
    const float kf = y.f - round_magic;               /* exact */
    lane->oct = y.u & 7u;                             /* the low bits of k */
    lane->r = PM3R_FMA_F32(-kf, pio4_3, PM3R_FMA_F32(-kf, pio4_2, PM3R_FMA_F32(-kf, pio4_1, x)));
    lane->z = lane->r * lane->r;
}

PM3R_INLINE void pm3r_sincos_poly_f32(const pm3r_sincos_lane_f32 *lane, float *s, float *c)
{
    const float r = lane->r, z = lane->z;
    const float ps = PM3R_FMA_F32(PM3R_FMA_F32(8.29085e-3f, z, -1.6666464e-1f) * z, r, r);
    const float pc = PM3R_FMA_F32(PM3R_FMA_F32(-1.38292e-3f, z, 4.166632e-2f) * z, z,
                                  PM3R_FMA_F32(-0.5f, z, 1.0f));
    /* cos and sin of k pi/4 */
    static const float octant[8][2] = {
        { 1.0f, 0.0f },                   { 0.70710678f, 0.70710678f },
        { 0.0f, 1.0f },                   { -0.70710678f, 0.70710678f },
        { -1.0f, 0.0f },                  { -0.70710678f, -0.70710678f },
        { 0.0f, -1.0f },                  { 0.70710678f, -0.70710678f },
    };
    const float ck = octant[lane->oct][0], sk = octant[lane->oct][1];
    *s = PM3R_FMA_F32(pc, sk, ps * ck);
    *c = PM3R_FMA_F32(-ps, sk, pc * ck);
}

PM3R_INLINE void pm3r_sincos3_f32(const float x[3], float s[3], float c[3])
{
    pm3r_sincos_lane_f32 l0, l1, l2;
    pm3r_sincos_reduce_f32(x[0], &l0);
    pm3r_sincos_reduce_f32(x[1], &l1);
    pm3r_sincos_reduce_f32(x[2], &l2);
    pm3r_sincos_poly_f32(&l0, &s[0], &c[0]);
    pm3r_sincos_poly_f32(&l1, &s[1], &c[1]);
    pm3r_sincos_poly_f32(&l2, &s[2], &c[2]);
}

#endif
