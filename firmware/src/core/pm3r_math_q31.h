/* pm3r_math_q31.h: the fixed-point arithmetic of the q31 core: exact 64-bit products, shifts
 * that round or truncate, checked narrowing, and (in pm3r_math_q31.c) sin/cos, square root and
 * reciprocal. Integer only: no float, no double, no libm.
 *
 * Conventions. A Qn raw value x stands for x * 2^-n. A product of Qa and Qb raw values is exact
 * in int64 as Q(a+b); shifting it right by s gives Q(a+b-s). Right shifts of negative values
 * are arithmetic (floor), as GCC and Clang do on every target this code runs on.
 * Checked narrowing sets *ovf when a value does not fit its format; the caller then refuses
 * the whole step with PM3R_ERR_OVERFLOW, so such a value is never output. int32 negations are
 * done in int64 (a narrowed value may be INT32_MIN).
 * Sums of products: a product of two int32 is at most 2^62 in magnitude, so a cross-product
 * component (a difference of two) always fits int64; a dot product of three needs one factor
 * bounded by 2^30 in each component (unit vectors, and lengths within the 1 m envelope) or
 * the _wide variant, which drops two bits of every product first. */
#ifndef PM3R_MATH_Q31_H
#define PM3R_MATH_Q31_H

#include <stdint.h>

#include "pm3r/pm3r_compiler.h"
#include "pm3r/pm3r_core_q31.h"

/* A positive factor as mantissa and exponent: value = m * 2^-e, m in [2^30, 2^31]. Init's
 * reciprocals and ratios, whose size depends on the machine, keep 30 significant bits so. */
typedef struct pm3r_scale_q31 {
    uint32_t m;
    int32_t e;
} pm3r_scale_q31;

/* Helpers of the hot path are always inlined, so that their shifts are constants (a variable
 * 64-bit shift costs eight instructions on the M3, a constant one two or three): PM3R_INLINE
 * of pm3r/pm3r_compiler.h. */

/* PM3R_UNROLL3 goes before the loops over vector components and the dynamics' loops over
 * chains, PM3R_UNROLL_CHAINS before the kinematics' small loops over chains. -Os keeps loops
 * rolled, and the loop counters, branches and indexed addressing cost about a tenth of the
 * M3's full path (measured: the component loops 7,618 -> 7,105 instructions for 900 bytes of
 * flash, the small chain loops and the tables' loops another 412 for 2,000 bytes). On the M0+,
 * where the products are calls, the components' unrolled gave 30,122 -> 29,144 for 1.4 KB,
 * the dynamics' chains 26,294 -> 26,072 for 950 bytes, the kinematics' chains only 70 for
 * 1.2 KB: those stay rolled there. The chain loop of the rates stays rolled everywhere
 * (2.4 KB). */
#define PM3R_UNROLL3 _Pragma("GCC unroll 3")
#if defined(__ARM_ARCH_6M__)
#define PM3R_UNROLL_CHAINS
#else
#define PM3R_UNROLL_CHAINS _Pragma("GCC unroll 3")
#endif
/* the full path's output loops over causes (4) and bodies (6), unrolled everywhere (on the M0+:
 * full path 27,986 -> 27,761 instructions for 330 bytes) */
#define PM3R_UNROLL6 _Pragma("GCC unroll 6")

/* Folds a check into the flags where it is made. Without it GCC sinks every OR to the flags'
 * last use, the end of the step, and keeps the high words it tests alive until then: on the
 * M3 and the M0+ they spill, a store and a load per check (measured: 368 instructions of the
 * M3's full path, 97 of the M0+'s). The empty asm takes and gives back the flags
 * in a register, so each OR happens in place. */
#if defined(__GNUC__) && defined(__arm__)
#define PM3R_OVF_HERE(o) __asm__("" : "+r"(o))
#else
#define PM3R_OVF_HERE(o) ((void)0)
#endif

/* Exact signed 32 x 32 -> 64 product. ARMv6-M (Cortex-M0/M0+) has no long multiply and libgcc's
 * __aeabi_lmul multiplies 64 x 64; four 16 x 16 -> 32 MULS are cheaper there. */
static inline int64_t pm3r_mul64_portable(int32_t a, int32_t b)
{
    /* a = ah 2^16 + al with 0 <= al < 2^16 (ah signed); likewise b. Each partial product fits
     * int32; the sum is assembled in int64 by multiplications, never by shifting a negative. */
    const int32_t ah = a >> 16, bh = b >> 16;
    const int32_t al = (int32_t)((uint32_t)a & 0xFFFFu), bl = (int32_t)((uint32_t)b & 0xFFFFu);
    const int64_t hh = (int64_t)(ah * bh) * 4294967296LL;
    const int64_t mid = ((int64_t)(ah * bl) + (int64_t)(al * bh)) * 65536LL;
    return hh + mid + (int64_t)((uint32_t)al * (uint32_t)bl);
}

#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
/* The instructions of pm3r_mul64_v6m (SHR "asrs", the halves signed) and pm3r_umul64_v6m
 * ("lsrs", unsigned) on named operands: X and Y in (X scratch, Y the high word out), LO the
 * low word out, T and U scratch; pm3r_math_q31.c's two-product helpers run it twice. */
#define PM3R_MUL64_V6M_STEPS(SHR, X, Y, LO, T, U)                        \
    "uxth  %[" LO "], %[" X "]\n\t"       /* lo = al */                  \
    SHR "  %[" X "], %[" X "], #16\n\t"   /* x = ah */                   \
    "uxth  %[" T "], %[" Y "]\n\t"        /* t = bl */                   \
    SHR "  %[" Y "], %[" Y "], #16\n\t"   /* y = bh */                   \
    "movs  %[" U "], %[" LO "]\n\t"       /* u = al */                   \
    "muls  %[" LO "], %[" T "]\n\t"       /* lo = al bl */               \
    "muls  %[" T "], %[" X "]\n\t"        /* t = ah bl */                \
    "muls  %[" U "], %[" Y "]\n\t"        /* u = al bh */                \
    "muls  %[" Y "], %[" X "]\n\t"        /* y = ah bh: the high word */ \
    "lsls  %[" X "], %[" T "], #16\n\t"                                  \
    SHR "  %[" T "], %[" T "], #16\n\t"                                  \
    "adds  %[" LO "], %[" X "]\n\t"                                      \
    "adcs  %[" Y "], %[" T "]\n\t"                                       \
    "lsls  %[" X "], %[" U "], #16\n\t"                                  \
    SHR "  %[" U "], %[" U "], #16\n\t"                                  \
    "adds  %[" LO "], %[" X "]\n\t"                                      \
    "adcs  %[" Y "], %[" U "]"

/* The same split in Thumb-1 assembly, inlined: 18 instructions in five low registers, against
 * 38 plus a call for gcc's rendering of pm3r_mul64_portable (it kept it out of line, with a
 * frame) or a call of __aeabi_lmul. Exact, as above: al bl < 2^32 (unsigned), each cross
 * product |ah bl|, |al bh| < 2^31 and |ah bh| <= 2^30 fit their words; a cross product x is
 * added as x 2^16 = (x << 16) + 2^32 (x >> 16, arithmetic) with the carry. Unified syntax
 * whatever the build's -masm-syntax-unified (gcc brackets inline asm with .syntax divided
 * without it and restores its own syntax after). */
PM3R_INLINE int64_t pm3r_mul64_v6m(int32_t a, int32_t b)
{
    uint32_t x = (uint32_t)a, y = (uint32_t)b, lo, t, u;
    __asm__(".syntax unified\n\t" PM3R_MUL64_V6M_STEPS("asrs", "x", "y", "lo", "t", "u")
            : [x] "+l"(x), [y] "+l"(y), [lo] "=&l"(lo), [t] "=&l"(t), [u] "=&l"(u)
            :
            : "cc");
    return (int64_t)(((uint64_t)y << 32) | lo);
}

/* Unsigned 32 x 32 -> 64 in the same way (for the square root and reciprocal): each cross
 * product is below 2^32 but their sum may not be, so each is added on its own; every partial
 * sum is at most the product, below 2^64, so the high word never wraps. */
PM3R_INLINE uint64_t pm3r_umul64_v6m(uint32_t a, uint32_t b)
{
    uint32_t x = a, y = b, lo, t, u;
    __asm__(".syntax unified\n\t" PM3R_MUL64_V6M_STEPS("lsrs", "x", "y", "lo", "t", "u")
            : [x] "+l"(x), [y] "+l"(y), [lo] "=&l"(lo), [t] "=&l"(t), [u] "=&l"(u)
            :
            : "cc");
    return ((uint64_t)y << 32) | lo;
}
#endif

#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
/* pm3r_mul64_v6m out of line (pm3r_math_q31.c): inlined at each of the core's products it
 * took the M0+ core from 15.5 to 26.5 KiB of flash and past 2 KiB of stack; called, it costs
 * a call, a push and a pop more per product (measured in firmware/README.md). */
int64_t pm3r_mul64_v6m_call(int32_t a, int32_t b);
#endif

PM3R_INLINE int64_t pm3r_mul64(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_mul64_v6m_call(a, b);
#elif defined(__ARM_ARCH_6M__)
    return pm3r_mul64_portable(a, b);
#else
    return (int64_t)a * b;
#endif
}

/* Unsigned exact 32 x 32 -> 64 product. */
PM3R_INLINE uint64_t pm3r_umul64(uint32_t a, uint32_t b)
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_umul64_v6m(a, b);
#else
    return (uint64_t)a * b;
#endif
}

/* The same product inlined on ARMv6-M too, for the few functions with few live values (sin/cos,
 * the solve's rows, the strut's forces: measured, the M0+ full path 25,076 -> 24,899 for
 * 800 bytes), where a call, push and pop per product cost more than the registers the inlined
 * one takes. */
PM3R_INLINE int64_t pm3r_mul64_leaf(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_mul64_v6m(a, b);
#else
    return pm3r_mul64(a, b);
#endif
}

/* floor(v / 2^sh), 0 <= sh <= 63. */
PM3R_INLINE int64_t pm3r_asr64(int64_t v, unsigned sh)
{
    return v >> sh;
}

/* v / 2^sh rounded to nearest (halves up), 1 <= sh <= 62, for |v| <= 2^62 (every use: sums
 * of at most four products of int32 cut by at least one bit, or single products). */
PM3R_INLINE int64_t pm3r_rnd64(int64_t v, unsigned sh)
{
    return (v + ((int64_t)1 << (sh - 1u))) >> sh;
}

/* v narrowed to int32; *ovf gets a nonzero bit when v does not fit (the value returned is then
 * v's low word, meaningless, and the step is refused). Two instructions on the M3: the high
 * word must equal the sign of the low one. Values never wrap silently: every narrowing whose
 * range the envelope does not guarantee goes through here. */
PM3R_INLINE int32_t pm3r_narrow32(int64_t v, uint32_t *ovf)
{
    const int32_t lo = (int32_t)v;
    *ovf |= (uint32_t)((int32_t)(v >> 32) ^ (lo >> 31));
    PM3R_OVF_HERE(*ovf);
    return lo;
}

/* v narrowed to [-2^30, 2^30): for values that later enter dot products as the bounded factor. */
PM3R_INLINE int32_t pm3r_narrow_half(int64_t v, uint32_t *ovf)
{
    /* v + 2^30 in [0, 2^31) iff its high word and its low word's top bit are both zero:
     * OR both into *ovf (no compare, no flag to materialise) */
    const uint64_t t = (uint64_t)v + ((uint64_t)1 << 30);
    *ovf |= (uint32_t)(t >> 32) | ((uint32_t)t >> 31);
    PM3R_OVF_HERE(*ovf);
    return (int32_t)v;
}

#if !defined(__ARM_ARCH_6M__)
/* The low word of floor(v / 2^sh), 1 <= sh <= 31, with the verdict of its high word hi alone
 * (the low word of v only adds [0, 2^32) to v): in range iff hi is in [-2^b, 2^b), i.e. iff
 * (uint32)(hi + 2^b) < 2^(b+1), one add and one shifted OR into *ovf. b = sh - 1 for int32
 * (pm3r_shr_chk), sh - 2 for [-2^30, 2^30) (pm3r_shr_chk_half). */
PM3R_INLINE int32_t pm3r_shr_chk_hi(int64_t v, unsigned sh, unsigned b, uint32_t *ovf)
{
    const uint32_t hi = (uint32_t)((uint64_t)v >> 32);
    *ovf |= (hi + (1u << b)) >> (b + 1u);
    PM3R_OVF_HERE(*ovf);
    return (int32_t)(uint32_t)((uint64_t)v >> sh);
}
#endif

/* floor(v / 2^sh) narrowed to int32, checked, 1 <= sh <= 63: the same value and verdict as
 * pm3r_narrow32(pm3r_asr64(v, sh), ovf) in fewer instructions; for 32 <= sh <= 63 the
 * quotient always fits (|v| < 2^63) and is the high word shifted. Otherwise it fits int32 iff
 * v is in [-2^(31+sh), 2^(31+sh)), i.e. iff the high word hi is in [-2^(sh-1), 2^(sh-1))
 * (the low word only adds [0, 2^32) to v), i.e. iff (uint32)(hi + 2^(sh-1)) < 2^sh: one add
 * and one shifted OR into *ovf, instead of forming and comparing the quotient's high word. */
PM3R_INLINE int32_t pm3r_shr_chk(int64_t v, unsigned sh, uint32_t *ovf)
{
    if (sh >= 32u) {
        return (int32_t)(v >> sh);
    }
#if defined(__ARM_ARCH_6M__)
    /* ARMv6-M has no shifted operands: the plain form is shorter there (measured) */
    return pm3r_narrow32(pm3r_asr64(v, sh), ovf);
#else
    return pm3r_shr_chk_hi(v, sh, sh - 1u, ovf);
#endif
}

/* floor(v / 2^sh) narrowed to [-2^30, 2^30), checked, 2 <= sh <= 31: for values that later
 * enter dot products as the bounded factor (pm3r_narrow_half's verdict; as above, the
 * quotient is in range iff hi is in [-2^(sh-2), 2^(sh-2))). */
PM3R_INLINE int32_t pm3r_shr_chk_half(int64_t v, unsigned sh, uint32_t *ovf)
{
#if defined(__ARM_ARCH_6M__)
    return pm3r_narrow_half(pm3r_asr64(v, sh), ovf);
#else
    return pm3r_shr_chk_hi(v, sh, sh - 2u, ovf);
#endif
}

/* v / 2^sh rounded to nearest (halves up) and narrowed, checked, 1 <= sh <= 31, for
 * v + 2^(sh-1) < 2^63 (every use: |v| <= 3 2^61):
 * pm3r_narrow32(pm3r_rnd64(v, sh), ovf) as above. */
PM3R_INLINE int32_t pm3r_rnd_chk(int64_t v, unsigned sh, uint32_t *ovf)
{
    return pm3r_shr_chk(v + ((int64_t)1 << (sh - 1u)), sh, ovf);
}


/* a * b / 2^sh truncated, for results known to fit (the caller states why). */
PM3R_INLINE int32_t pm3r_mulq(int32_t a, int32_t b, unsigned sh)
{
    return (int32_t)pm3r_asr64(pm3r_mul64(a, b), sh);
}

/* pm3r_mulq with pm3r_mul64_leaf's product */
PM3R_INLINE int32_t pm3r_mulq_leaf(int32_t a, int32_t b, unsigned sh)
{
    return (int32_t)pm3r_asr64(pm3r_mul64_leaf(a, b), sh);
}

/* a * b / 2^sh truncated, checked. */
PM3R_INLINE int32_t pm3r_mulq_chk(int32_t a, int32_t b, unsigned sh, uint32_t *ovf)
{
    return pm3r_narrow32(pm3r_asr64(pm3r_mul64(a, b), sh), ovf);
}

#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
/* a b - c d and a b + c d in one call each on ARMv6-M (pm3r_math_q31.c), for the cross
 * products and the sums of products. */
int64_t pm3r_mul64_diff_v6m_call(int32_t a, int32_t b, int32_t c, int32_t d);
int64_t pm3r_mul64_sum_v6m_call(int32_t a, int32_t b, int32_t c, int32_t d);
#endif

/* a b - c d exact (each product at most 2^62, so the difference fits int64). */
PM3R_INLINE int64_t pm3r_mul64_diff(int32_t a, int32_t b, int32_t c, int32_t d)
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_mul64_diff_v6m_call(a, b, c, d);
#else
    return pm3r_mul64(a, b) - pm3r_mul64(c, d);
#endif
}

/* a b + c d exact (as above). */
PM3R_INLINE int64_t pm3r_mul64_sum(int32_t a, int32_t b, int32_t c, int32_t d)
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_mul64_sum_v6m_call(a, b, c, d);
#else
    return pm3r_mul64(a, b) + pm3r_mul64(c, d);
#endif
}

#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
/* pm3r_dot3_64 on ARMv6-M (pm3r_math_q31.c): the three products of pm3r_mul64_v6m and their
 * sum in one call, its operands loaded there (a call per product cost their loads, moves and
 * the sum's adds at each of the core's 85 dot products: measured, the M0+ full path
 * 27,761 -> 27,206 instructions and 1.5 KB less flash). */
int64_t pm3r_dot3_v6m_call(const int32_t a[3], const int32_t b[3]);
#endif

/* a . b exact in int64; one factor bounded by 2^30 per component (see above). */
PM3R_INLINE int64_t pm3r_dot3_64(const int32_t a[3], const int32_t b[3])
{
#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
    return pm3r_dot3_v6m_call(a, b);
#else
    return pm3r_mul64(a[0], b[0]) + pm3r_mul64(a[1], b[1]) + pm3r_mul64(a[2], b[2]);
#endif
}

/* (a . b) / 4 for any int32 vectors: each product is truncated by 2 bits first. */
PM3R_INLINE int64_t pm3r_dot3_64_wide(const int32_t a[3], const int32_t b[3])
{
    return (pm3r_mul64(a[0], b[0]) >> 2) + (pm3r_mul64(a[1], b[1]) >> 2) +
           (pm3r_mul64(a[2], b[2]) >> 2);
}

/* a x b / 2^sh, truncated and checked per component (any int32 vectors: a component is a
 * difference of two products, each at most 2^62, so it fits int64). */
PM3R_INLINE void pm3r_cross_chk(const int32_t a[3], const int32_t b[3], unsigned sh,
                                int32_t out[3], uint32_t *ovf)
{
    const int64_t x = pm3r_mul64_diff(a[1], b[2], a[2], b[1]);
    const int64_t y = pm3r_mul64_diff(a[2], b[0], a[0], b[2]);
    const int64_t z = pm3r_mul64_diff(a[0], b[1], a[1], b[0]);
    out[0] = pm3r_shr_chk(x, sh, ovf);
    out[1] = pm3r_shr_chk(y, sh, ovf);
    out[2] = pm3r_shr_chk(z, sh, ovf);
}

/* a x b / 2^sh, truncated, each component checked into [-2^30, 2^30) (2 <= sh <= 31): a
 * result that later enters dot products as the bounded factor. */
PM3R_INLINE void pm3r_cross_chk_half(const int32_t a[3], const int32_t b[3], unsigned sh,
                                     int32_t out[3], uint32_t *ovf)
{
    const int64_t x = pm3r_mul64_diff(a[1], b[2], a[2], b[1]);
    const int64_t y = pm3r_mul64_diff(a[2], b[0], a[0], b[2]);
    const int64_t z = pm3r_mul64_diff(a[0], b[1], a[1], b[0]);
    out[0] = pm3r_shr_chk_half(x, sh, ovf);
    out[1] = pm3r_shr_chk_half(y, sh, ovf);
    out[2] = pm3r_shr_chk_half(z, sh, ovf);
}

/* x * s, with x a Qqin raw value and s a physical scale (m * 2^-e), as a Qqout raw value,
 * rounded and checked: round(x m / 2^(e + qin - qout)). For init (variable shifts). */
static inline int32_t pm3r_mul_scale(int32_t x, unsigned qin, pm3r_scale_q31 s, unsigned qout,
                                     uint32_t *ovf)
{
    const int64_t p = (int64_t)x * (int64_t)s.m; /* |p| <= 2^31 * 2^31 = 2^62 */
    const int32_t sh = s.e + (int32_t)qin - (int32_t)qout;
    if (sh >= 63) {
        return 0; /* |p| <= 2^62 < 2^(sh-1): rounds to 0 */
    }
    if (sh >= 1) {
        return pm3r_narrow32(pm3r_rnd64(p, (unsigned)sh), ovf);
    }
    if (sh <= -31 || p > ((int64_t)INT32_MAX >> (unsigned)-sh) ||
        p < -((int64_t)INT32_MAX >> (unsigned)-sh)) {
        *ovf |= (uint32_t)(p != 0);
        return 0;
    }
    return (int32_t)(p * ((int64_t)1 << (unsigned)-sh));
}

/* sin and cos of an angle, Q2.29 rad in, Q1.30 out. The whole int32 range (+-4 rad) is
 * accepted. Error at most 3 LSB of Q1.30 (2.8e-9), tested against libm over the range. */
void pm3r_sincos_q31(pm3r_q_angle x, pm3r_q_unit *s, pm3r_q_unit *c);

/* floor(sqrt(n)) for any n: exact (tested over edge and random values). */
uint32_t pm3r_isqrt_u64(uint64_t n);
/* sqrt(n) within 4 units of the floor (tested), without the exact walk: the step's version. */
uint32_t pm3r_isqrt_u64_est(uint64_t n);

/* 1/x for x > 0 as a scale: 1/x = m * 2^-e in raw integer units, m = floor(2^e / x) with m in
 * [2^30, 2^31] and e in [31, 62] (exact floor, tested). The caller shifts e by the Q format
 * of x to get a physical scale. */
pm3r_scale_q31 pm3r_recip_u32(uint32_t x);
/* The step's estimate of it: m within 4 of the floor (tested), e the same.
 * Two ways: with a hardware divider (ARMv7-M, hosts) and without (ARMv6-M);
 * pm3r_recip_u32_est is the one the target has. */
pm3r_scale_q31 pm3r_recip_u32_div(uint32_t x);
pm3r_scale_q31 pm3r_recip_u32_newton(uint32_t x);
/* inline, so that a step's reciprocal is one call deep, not two */
PM3R_INLINE pm3r_scale_q31 pm3r_recip_u32_est(uint32_t x)
{
#if defined(__ARM_FEATURE_IDIV) || !defined(__arm__)
    return pm3r_recip_u32_div(x);
#else
    return pm3r_recip_u32_newton(x);
#endif
}

/* a * b as a scale (relative error below 2^-29). */
pm3r_scale_q31 pm3r_scale_mul(pm3r_scale_q31 a, pm3r_scale_q31 b);


/* 1/x in a fixed Q format: round(2^(qx + qout) / x) for a Qqx raw value x > 0, as a Qqout raw
 * value (at most 2^62), for the caller to narrow; within 3 LSB (the estimate's 4 units shifted
 * down at least once, and the rounding; tested). */
uint64_t pm3r_recip_q(uint32_t x, unsigned qx, unsigned qout);

/* 1/x narrowed to int32 (checked) */
PM3R_INLINE int32_t pm3r_recip_q_chk(uint32_t x, unsigned qx, unsigned qout, uint32_t *ovf)
{
    const pm3r_scale_q31 r = pm3r_recip_u32_est(x);
    /* 2^(qx + qout) / x = m 2^(qx + qout - e), rounded; m <= 2^31 */
    const int32_t s = r.e - (int32_t)(qx + qout);
    if (s >= 1 && s <= 31) {
        const uint32_t v = (r.m + (1u << (s - 1))) >> s; /* m + 2^30 < 2^32 */
        *ovf |= v >> 31;
        return (int32_t)v;
    }
    /* pm3r_recip_q's value from the same estimate, without calling it (which would compute
     * the estimate again, one call deeper on the stack): for s >= 32 the rounded quotient of
     * m <= 2^31 is 1 when s = 32 and m = 2^31, else 0; for s <= 0 it is m 2^-s, above
     * INT32_MAX but for s = 0 and m < 2^31 */
    if (s >= 32) {
        return (int32_t)(s == 32 && r.m >= 0x80000000u);
    }
    *ovf |= (uint32_t)(s < 0 || r.m > (uint32_t)INT32_MAX);
    return (int32_t)r.m;
}

#endif
