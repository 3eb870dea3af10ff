/* pm3r_math_q31.c: sin/cos, square root and reciprocal in integers (see pm3r_math_q31.h). */
#include "pm3r_math_q31.h"

/* Any float in this file would be a compile error, not a soft-float call on the M0+/M3. */
PM3R_POISON_FLOAT

#if defined(__ARM_ARCH_6M__) && defined(__GNUC__)
__attribute__((noinline)) int64_t pm3r_mul64_v6m_call(int32_t a, int32_t b)
{
    return pm3r_mul64_v6m(a, b);
}

/* One product of pm3r_mul64_v6m's, of the words at offset OFF of a (in A) and of b (its
 * address in the high register PB), into lo:hi; x, y, t, u are scratch. */
#define PM3R_DOT_PRODUCT(OFF, LO, HI)                                                     \
    "mov   %[x], %[pb]\n\t"                                                              \
    "ldr   %[y], [%[x], #" OFF "]\n\t"                                                   \
    "ldr   %[x], [%[pa], #" OFF "]\n\t"                                                  \
    "uxth  %[" LO "], %[x]\n\t"                                                          \
    "asrs  %[x], %[x], #16\n\t"                                                          \
    "uxth  %[t], %[y]\n\t"                                                               \
    "asrs  %[" HI "], %[y], #16\n\t"                                                     \
    "movs  %[u], %[" LO "]\n\t"                                                          \
    "muls  %[" LO "], %[t]\n\t"                                                          \
    "muls  %[t], %[x]\n\t"                                                               \
    "muls  %[u], %[" HI "]\n\t"                                                          \
    "muls  %[" HI "], %[x]\n\t"                                                          \
    "lsls  %[x], %[t], #16\n\t"                                                          \
    "asrs  %[t], %[t], #16\n\t"                                                          \
    "adds  %[" LO "], %[x]\n\t"                                                          \
    "adcs  %[" HI "], %[t]\n\t"                                                          \
    "lsls  %[x], %[u], #16\n\t"                                                          \
    "asrs  %[u], %[u], #16\n\t"                                                          \
    "adds  %[" LO "], %[x]\n\t"                                                          \
    "adcs  %[" HI "], %[u]\n\t"

/* a b -/+ c d: the first product into lo:y, the second into x:w (x free by then), then the
 * 64-bit subtraction or sum (LO_OP, HI_OP: subs/sbcs or adds/adcs). One body for both. */
#define PM3R_MUL64_PAIR(NAME, LO_OP, HI_OP)                                                    \
    __attribute__((noinline)) int64_t NAME(int32_t a, int32_t b, int32_t c, int32_t d)         \
    {                                                                                          \
        uint32_t x = (uint32_t)a, y = (uint32_t)b, v = (uint32_t)c, w = (uint32_t)d, lo, t, u; \
        __asm__(".syntax unified\n\t"                                                          \
                PM3R_MUL64_V6M_STEPS("asrs", "x", "y", "lo", "t", "u") "\n\t"                  \
                PM3R_MUL64_V6M_STEPS("asrs", "v", "w", "x", "t", "u") "\n\t"                  \
                LO_OP "  %[lo], %[x]\n\t"                                                      \
                HI_OP "  %[y], %[w]"                                                           \
                : [x] "+l"(x), [y] "+l"(y), [v] "+l"(v), [w] "+l"(w), [lo] "=&l"(lo),          \
                  [t] "=&l"(t), [u] "=&l"(u)                                                   \
                :                                                                              \
                : "cc");                                                                       \
        return (int64_t)(((uint64_t)y << 32) | lo);                                            \
    }
PM3R_MUL64_PAIR(pm3r_mul64_diff_v6m_call, "subs", "sbcs")
PM3R_MUL64_PAIR(pm3r_mul64_sum_v6m_call, "adds", "adcs")
#undef PM3R_MUL64_PAIR

/* a . b: the first product into the sum, the others into lo:y and added (exact: the sum of
 * three products of int32 fits int64, see pm3r_dot3_64). */
__attribute__((noinline)) int64_t pm3r_dot3_v6m_call(const int32_t a[3], const int32_t b[3])
{
    uint32_t sl, sh, lo, y, x, t, u;
    __asm__(".syntax unified\n\t"
            PM3R_DOT_PRODUCT("0", "sl", "sh")
            PM3R_DOT_PRODUCT("4", "lo", "y")
            "adds  %[sl], %[lo]\n\t"
            "adcs  %[sh], %[y]\n\t"
            PM3R_DOT_PRODUCT("8", "lo", "y")
            "adds  %[sl], %[lo]\n\t"
            "adcs  %[sh], %[y]"
            : [sl] "=&l"(sl), [sh] "=&l"(sh), [lo] "=&l"(lo), [y] "=&l"(y), [x] "=&l"(x),
              [t] "=&l"(t), [u] "=&l"(u)
            : [pa] "l"(a), [pb] "h"(b)
            : "cc", "memory");
    return (int64_t)(((uint64_t)sh << 32) | sl);
}
#undef PM3R_DOT_PRODUCT
#endif

/* Number of leading zero bits of x != 0. */
static inline unsigned clz32(uint32_t x)
{
    return (unsigned)__builtin_clz(x);
}

static inline unsigned clz64(uint64_t x)
{
    const uint32_t hi = (uint32_t)(x >> 32);
    return hi != 0u ? clz32(hi) : 32u + clz32((uint32_t)x);
}

/* sin and cos. x (Q2.29 rad) = k pi/2 + r with k = round(x 2/pi) in [-3, 3] and |r| <= pi/4
 * (a hair more where k rounds the other way); r is held in Q1.31. On |r| <= 0.8 the Taylor
 * series cut after r^11 (sin) and r^12 (cos) are within 1e-11, far below the Q1.30 LSB, so the
 * error is that of the arithmetic: coefficient rounding and truncated products in Q1.31
 * (below 1 LSB of Q1.31 each), then one rounding to Q1.30. */
void pm3r_sincos_q31(pm3r_q_angle x, pm3r_q_unit *s, pm3r_q_unit *c)
{
    const int32_t two_over_pi_q30 = 683565276;          /* 2/pi, Q30 */
    const uint32_t half_pi_q31 = 3373259426u;           /* pi/2, Q31 */
    /* x 2/pi in Q59; |x| < 4 rad gives |k| <= 3 */
    const int64_t t = pm3r_mul64_leaf(x, two_over_pi_q30);
    const int32_t k = (int32_t)pm3r_rnd64(t, 59);
    /* r = x - k pi/2 in Q31: 4x is x in Q31, exact; |r| < 2^31, so the sum mod 2^32 is it */
    const int32_t r = (int32_t)((uint32_t)x * 4u - (uint32_t)k * half_pi_q31);
    const int32_t z = (int32_t)pm3r_asr64(pm3r_mul64_leaf(r, r), 31); /* r^2, Q31, < 0.65 */

    /* The first steps of each tail hold small coefficients, so their products are formed in
     * 32 bits from z cut by a few bits (0 <= z < 0.65 2^31 < 2^31; each product below 2^32 as
     * stated); they differ from the exact floor(z c / 2^31) by at most 1, far below the LSB of
     * the terms they scale (z^3 and z^2 times smaller than the result's), and save a 64-bit
     * product each (a call on the M0+). Every Horner step is non-negative (each coefficient is
     * far above z times the next), so floor(z p / 2^31) is the high word of the unsigned
     * product (2 z) p: one UMULL on the M3 instead of a product, a shift and an OR. The
     * steps read z as z2 = 2 z (exact: z < 2^31), z >> n as z2 >> (n + 1). */
    const uint32_t z2u = (uint32_t)z << 1;
    /* sin r = r - r z (1/6 - z/120 + z^2/5040 - z^3/362880 + z^4/39916800), tail in Q31:
     * (z >> 5) 54 < 2^26 54 < 2^32, (z >> 11) 5918 < 2^20 5918 < 2^32 */
    uint32_t pu = 5918u - (((z2u >> 6) * 54u) >> 26);
    pu = 426088u - (((z2u >> 12) * pu) >> 20);
    pu = 17895697u - (uint32_t)(pm3r_umul64(z2u, pu) >> 32);
    const int32_t p = 357913941 - (int32_t)(pm3r_umul64(z2u, pu) >> 32);
    const int32_t rz = pm3r_mulq_leaf(r, z, 31);
    const int64_t sin31 = (int64_t)r - pm3r_asr64(pm3r_mul64_leaf(rz, p), 31);

    /* cos r = 1 - z/2 + z^2 (1/24 - z/720 + z^2/40320 - z^3/3628800 + z^4/479001600) */
    /* z 4 / 2^31 = z >> 29 exactly; (z >> 8) 592 < 2^23 592 < 2^32 */
    uint32_t qu = 592u - (z2u >> 30);
    qu = 53261u - (((z2u >> 9) * qu) >> 23);
    qu = 2982616u - (uint32_t)(pm3r_umul64(z2u, qu) >> 32);
    const int32_t q = 89478485 - (int32_t)(pm3r_umul64(z2u, qu) >> 32);
    const int32_t zz = (int32_t)(pm3r_umul64(z2u, z2u >> 1) >> 32); /* z^2, Q31 */
    const int64_t cos31 =
        ((int64_t)1 << 31) - (int32_t)(z2u >> 2) + pm3r_asr64(pm3r_mul64_leaf(zz, q), 31);

    const int32_t sr = (int32_t)pm3r_rnd64(sin31, 1); /* Q30 */
    const int32_t cr = (int32_t)pm3r_rnd64(cos31, 1);
    /* rotate by k quarter turns: sin(r + k pi/2), cos(r + k pi/2) */
    switch ((uint32_t)k & 3u) { /* k mod 4 in [0, 3] (two's complement) */
    case 0:
        *s = sr;
        *c = cr;
        break;
    case 1:
        *s = cr;
        *c = -sr;
        break;
    case 2:
        *s = -sr;
        *c = -cr;
        break;
    default:
        *s = -cr;
        *c = sr;
        break;
    }
}

/* 1/sqrt(x) for x = (idx + 1/2)/32, idx = 8..31, in Q30: the starting guess of the Newton
 * iteration below, good to 1/(4 idx) <= 3.2 %. */
static const uint32_t rsqrt_seed_q30[24] = {
    2083365155u, 1970666148u, 1874477404u, 1791125178u, 1717986918u, 1653133683u,
    1595110809u, 1542797797u, 1495315679u, 1451963954u, 1412176548u, 1375490368u,
    1341522400u, 1309952745u, 1280511845u, 1252970736u, 1227133513u, 1202831433u,
    1179918260u, 1158266544u, 1137764631u, 1118314230u, 1099828424u, 1082230034u,
};

/* sqrt(n) to within a few units (see pm3r_math_q31.h). n is scaled by an even power of two
 * into [2^62, 2^64); its top word x (as a fraction in [1/4, 1)) gets y ~ 1/sqrt(x) from the
 * table and three Newton steps y <- y (3 - x y^2) / 2 in 32-bit words (error 3.2e-2 -> 1.5e-3
 * -> 3.6e-6 -> 2e-11, then the Q30 truncations, a few 2^-30; the first step on 16-bit halves);
 * sqrt = x y, scaled back. */
uint32_t pm3r_isqrt_u64_est(uint64_t n)
{
    if (n == 0u) {
        return 0u;
    }
    const unsigned sh = clz64(n) & ~1u;
    /* x = the top word of n << sh (a Q32 fraction in [1/4, 1)), from the words: a variable
     * 64-bit shift is a call on ARMv6-M */
    const uint32_t n_hi = (uint32_t)(n >> 32), n_lo = (uint32_t)n;
    const uint32_t x = sh >= 32u ? n_lo << (sh - 32u)
                       : sh == 0u ? n_hi : (n_hi << sh) | (n_lo >> (32u - sh));
    uint32_t y = rsqrt_seed_q30[(x >> 27) - 8u]; /* Q30, in (1, 2] */
    {
        /* The first step in 32-bit products of the top 16 bits (enough from a 3.2 % guess:
         * it leaves 1.5e-3, and the cuts add below 1e-4), which are words on the M0+:
         * (x >> 16)(y >> 15) < 2^32 is x y in Q31; (xy >> 15)(y >> 15) <= 1.04 2^31 is x y^2
         * in Q30; (y >> 16)(f >> 15) <= 2.1 2^30 is y f in Q29, i.e. y f / 2 in Q30. */
        const uint32_t xy = ((x >> 16) * (y >> 15)) >> 1;
        const uint32_t f = 3u * (1u << 30) - (xy >> 15) * (y >> 15);
        y = (y >> 16) * (f >> 15);
    }
    PM3R_UNROLL3
    for (int it = 0; it < 2; ++it) {
        const uint32_t xy = (uint32_t)(pm3r_umul64(x, y) >> 32);   /* ~ sqrt(x) <= 1, Q30 */
        const uint32_t xy2 = (uint32_t)(pm3r_umul64(xy, y) >> 30); /* ~ x y^2 ~ 1, Q30 */
        const uint32_t f = 3u * (1u << 30) - xy2;                   /* ~ 2, Q30 */
        y = (uint32_t)(pm3r_umul64(y, f) >> 31);
    }
    /* sqrt(n 2^sh) = 2^32 sqrt(x) = 2^32 x y = (x * y) / 2^30 in raw units; then undo sh:
     * (x y) / 2^t, t = 30 + sh/2, from the words, saturated to 32 bits */
    const uint64_t p = pm3r_umul64(x, y);
    const uint32_t p_hi = (uint32_t)(p >> 32), p_lo = (uint32_t)p;
    const unsigned t = 30u + sh / 2u;
    if (t >= 32u) {
        return p_hi >> (t - 32u);
    }
    if ((p_hi >> t) != 0u) {
        return 0xFFFFFFFFu;
    }
    return (p_hi << (32u - t)) | (p_lo >> t);
}

/* floor(sqrt(n)): the estimate, then a bounded walk of exact integer squares. */
uint32_t pm3r_isqrt_u64(uint64_t n)
{
    uint64_t r = pm3r_isqrt_u64_est(n);
    for (int it = 0; it < 8 && r * r > n; ++it) {
        --r;
    }
    for (int it = 0; it < 8 && r < 0xFFFFFFFFu && (r + 1u) * (r + 1u) <= n; ++it) {
        ++r;
    }
    return (uint32_t)r;
}

/* The exact reciprocal's last step: y (an estimate of floor(2^62 / xn) from below, within a
 * few units) walked to the exact floor. */
static uint32_t recip_floor(uint32_t y, uint32_t xn)
{
    const uint64_t one = (uint64_t)1 << 62;
    for (int it = 0; it < 8 && ((uint64_t)y + 1u) * xn <= one; ++it) {
        ++y;
    }
    for (int it = 0; it < 8 && (uint64_t)y * xn > one; ++it) {
        --y;
    }
    return y;
}

/* One Newton step y <- y (2 - d y) for 1/d, d = xn / 2^32 in [1/2, 1), y in Q30; from below it
 * stays below (1/d - y' = (1/d)(1 - d y)^2 >= 0, and truncation only lowers it). */
PM3R_INLINE uint32_t recip_step(uint32_t y, uint32_t xn)
{
    const uint32_t dy = (uint32_t)(pm3r_umul64(xn, y) >> 32); /* d y, Q30, ~ 2^30 */
    const uint32_t f = (2u << 30) - dy;                        /* 2 - d y, Q30 */
    return (uint32_t)(pm3r_umul64(y, f) >> 30);
}

/* 1/x without a divider. x is scaled into xn = x 2^c in [2^31, 2^32); the linear seed
 * y = 48/17 - 32/17 d (Q30) is within 1/17 of 1/d and three Newton steps take it to within a
 * few units below m = floor(2^62 / xn). 1/x = 2^c / xn ~ m 2^(c - 62). */
pm3r_scale_q31 pm3r_recip_u32_newton(uint32_t x)
{
    const unsigned c = clz32(x);
    const uint32_t xn = x << c;
    /* the seed's product from the top halves (a 32-bit multiply; off by below 2^-13 of the
     * seed, far inside its 1/17) */
    uint32_t y = 3031741621u - (2021161080u >> 16) * (xn >> 16); /* Q30 */
    {
        /* The first step in 32-bit products of the top 16 bits (from within 1/17 it leaves
         * 3.5e-3, the cuts add below 1e-4; the next steps go below 1/d whatever this one
         * gives): (xn >> 16)(y >> 15) <= 1.06 2^31 is d y in Q31, so f = 2 - d y in Q30; and
         * (y >> 15)(f >> 15) < 2^32 is y f in Q30. */
        const uint32_t f = (2u << 30) - (((xn >> 16) * (y >> 15)) >> 1);
        y = (y >> 15) * (f >> 15);
    }
    PM3R_UNROLL3
    for (int it = 0; it < 2; ++it) {
        y = recip_step(y, xn);
    }
    pm3r_scale_q31 out = { y, (int32_t)(62u - c) };
    return out;
}

/* 1/x with a 32-bit divider (UDIV on ARMv7-M: one instruction): the seed
 * floor((2^32 - 1) / (floor(xn / 2^16) + 1)) 2^14 is below 2^62 / xn by at most 2^-14 of it;
 * two Newton steps as above. */
pm3r_scale_q31 pm3r_recip_u32_div(uint32_t x)
{
    const unsigned c = clz32(x);
    const uint32_t xn = x << c;
    uint32_t y = (0xFFFFFFFFu / ((xn >> 16) + 1u)) << 14;
    y = recip_step(recip_step(y, xn), xn);
    pm3r_scale_q31 out = { y, (int32_t)(62u - c) };
    return out;
}

pm3r_scale_q31 pm3r_recip_u32(uint32_t x)
{
    pm3r_scale_q31 r = pm3r_recip_u32_est(x);
    r.m = recip_floor(r.m, x << (62 - r.e));
    return r;
}

uint64_t pm3r_recip_q(uint32_t x, unsigned qx, unsigned qout)
{
    const pm3r_scale_q31 r = pm3r_recip_u32_est(x);
    /* 2^(qx + qout) / x = m 2^(qx + qout - e) */
    const int32_t s = r.e - (int32_t)(qx + qout);
    if (s >= 1) {
        return s >= 40 ? 0u : ((uint64_t)r.m + ((uint64_t)1 << (s - 1))) >> s;
    }
    return s <= -31 ? ((uint64_t)1 << 62) : (uint64_t)r.m << -s;
}

pm3r_scale_q31 pm3r_scale_mul(pm3r_scale_q31 a, pm3r_scale_q31 b)
{
    const uint64_t p = (uint64_t)a.m * b.m; /* in [2^60, 2^62] */
    pm3r_scale_q31 out;
    if (p >= ((uint64_t)1 << 61)) {
        out.m = (uint32_t)(p >> 31);
        out.e = a.e + b.e - 31;
    } else {
        out.m = (uint32_t)(p >> 30);
        out.e = a.e + b.e - 30;
    }
    return out;
}
