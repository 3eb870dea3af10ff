/* test_core_q31.c: the fixed-point core against hand-derived cases, its guards, its overflow
 * behaviour and its arithmetic primitives. Expected values are derived in the comments (or are
 * mathematical properties: an exact floor, a sum of parts); none is copied from the code under
 * test. The machine is host/params/default.json, read by the reference's loader and converted
 * with tests/support/params_q31.c. */
/* mkdtemp (the no-float check's scratch directory) */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "check.h"
#include "params_q31.h"
#include "pm3r/pm3r_core_q31.h"
#include "test_main.h"
/* the core's internal arithmetic, tested directly */
#include "../../firmware/src/core/pm3r_math_q31.h"
#include "pm3r_ref.h"

static const double kPi = 3.14159265358979323846;
static const double kG = 9.81; /* m/s^2, the default machine's |g| */

/* ---------------------------------------------------------------------------------------- */
/* helpers */

static pm3r_ref_params ref_default(void)
{
    pm3r_ref_params p;
    char err[256];
    if (pm3r_ref_params_load(PM3R_TOP "/host/params/default.json", &p, err, sizeof err) != 0) {
        fail_msg("default.json: %s", err);
    }
    return p;
}

static pm3r_params_q31 q31_params(const pm3r_ref_params *ref)
{
    pm3r_params_q31 p;
    char err[256];
    if (pm3r_params_q31_from_ref(ref, &p, err, sizeof err) != 0) {
        fail_msg("params to Q: %s", err);
    }
    return p;
}

static pm3r_instance_q31 q31_instance(const pm3r_params_q31 *p)
{
    pm3r_instance_q31 S;
    const pm3r_status st = pm3r_init_q31(&S, p);
    if (st != PM3R_OK) {
        fail_msg("init refused the parameters: %d", (int)st);
    }
    return S;
}

static pm3r_instance_q31 default_instance(void)
{
    const pm3r_ref_params ref = ref_default();
    const pm3r_params_q31 p = q31_params(&ref);
    return q31_instance(&p);
}

static int32_t q_of(double v, int frac)
{
    int32_t raw;
    if (pm3r_q_from_double(v, frac, &raw) != 0) {
        fail_msg("%g does not fit Q%d", v, frac);
    }
    return raw;
}

static pm3r_setpoint_q31 setpoint_phi(double px, double py, double pz)
{
    pm3r_setpoint_q31 s;
    memset(&s, 0, sizeof s);
    s.phi[0] = q_of(px, PM3R_QF_ANGLE);
    s.phi[1] = q_of(py, PM3R_QF_ANGLE);
    s.phi[2] = q_of(pz, PM3R_QF_ANGLE);
    return s;
}

/* A smooth, moderate input inside the default envelope (used where only its generality
 * matters, never its numbers). */
static pm3r_setpoint_q31 setpoint_general(void)
{
    pm3r_setpoint_q31 s;
    const double phi[3] = { 0.12, -0.08, 0.2 }, dphi[3] = { 1.3, -0.7, 0.9 };
    const double ddphi[3] = { 15.0, 22.0, -9.0 }, dddphi[3] = { 300.0, -150.0, 80.0 };
    for (int k = 0; k < 3; ++k) {
        s.phi[k] = q_of(phi[k], PM3R_QF_ANGLE);
        s.dphi[k] = q_of(dphi[k], PM3R_QF_RATE);
        s.ddphi[k] = q_of(ddphi[k], PM3R_QF_ANGACC);
        s.dddphi[k] = q_of(dddphi[k], PM3R_QF_ANGJERK);
    }
    return s;
}

static pm3r_wrench_q31 wrench_general(void)
{
    pm3r_wrench_q31 w;
    const double f[3] = { 40.0, -25.0, 60.0 }, p[3] = { 0.05, 0.1, -0.02 };
    const double m[3] = { 1.5, -0.5, 2.0 };
    for (int k = 0; k < 3; ++k) {
        w.force[k] = q_of(f[k], PM3R_QF_FORCE);
        w.point[k] = q_of(p[k], PM3R_QF_LEN);
        w.moment[k] = q_of(m[k], PM3R_QF_MOMENT);
    }
    return w;
}

/* ---------------------------------------------------------------------------------------- */
/* arithmetic primitives */

/* sin/cos against libm at hand values and over the whole input range (every 2^14-th raw
 * angle from -4 rad to +4 rad, 2^18 points, plus the ends): at most 3 LSB of Q1.30. */
static void test_sincos(void **state)
{
    (void)state;
    int32_t s, c;
    pm3r_sincos_q31(0, &s, &c);
    assert_int_equal(s, 0);
    assert_int_equal(c, 1 << 30); /* cos 0 = 1 exactly: the series' constant term */
    const double one = ldexp(1.0, 30);
    const double hand[][3] = { /* angle, sin, cos */
        { kPi / 6.0, 0.5, sqrt(3.0) / 2.0 },  { kPi / 4.0, sqrt(0.5), sqrt(0.5) },
        { kPi / 2.0, 1.0, 0.0 },              { -kPi / 3.0, -sqrt(3.0) / 2.0, 0.5 },
        { kPi, 0.0, -1.0 },                   { -3.0 * kPi / 4.0, -sqrt(0.5), -sqrt(0.5) } };
    for (size_t n = 0; n < sizeof hand / sizeof hand[0]; ++n) {
        pm3r_sincos_q31(q_of(hand[n][0], PM3R_QF_ANGLE), &s, &c);
        /* the angle's own rounding (<= 2^-30 rad) moves sin and cos by < 1 LSB more */
        check_close(s, hand[n][1] * one, 4.0, "sin at a hand value");
        check_close(c, hand[n][2] * one, 4.0, "cos at a hand value");
    }
    double worst = 0.0;
    for (int64_t raw = INT32_MIN; raw <= INT32_MAX; raw += 1 << 14) {
        const int32_t x = (int32_t)raw;
        pm3r_sincos_q31(x, &s, &c);
        const double a = ldexp((double)x, -PM3R_QF_ANGLE);
        worst = fmax(worst, fmax(fabs(s - sin(a) * one), fabs(c - cos(a) * one)));
    }
    pm3r_sincos_q31(INT32_MAX, &s, &c);
    const double amax = ldexp((double)INT32_MAX, -PM3R_QF_ANGLE);
    worst = fmax(worst, fmax(fabs(s - sin(amax) * one), fabs(c - cos(amax) * one)));
    if (worst > 3.0) {
        fail_msg("sin/cos error %.2f LSB > 3", worst);
    }
}

/* floor(sqrt(n)) exactly: r^2 <= n < (r + 1)^2, at edges, perfect squares and their
 * neighbours, and pseudo-random n of every size; the step's estimate within 4 of it. */
static void check_isqrt(uint64_t n)
{
    const uint64_t r = pm3r_isqrt_u64(n);
    if (r * r > n || (r < 0xFFFFFFFFu && (r + 1u) * (r + 1u) <= n)) {
        fail_msg("isqrt(%llu) = %llu is not the floor", (unsigned long long)n,
                 (unsigned long long)r);
    }
    /* the step's estimate: within 4 of the floor */
    const uint64_t e = pm3r_isqrt_u64_est(n);
    if ((e > r ? e - r : r - e) > 4u) {
        fail_msg("isqrt estimate(%llu) = %llu, floor %llu", (unsigned long long)n,
                 (unsigned long long)e, (unsigned long long)r);
    }
}

static void test_isqrt(void **state)
{
    (void)state;
    assert_int_equal(pm3r_isqrt_u64(0), 0);
    assert_int_equal(pm3r_isqrt_u64(1), 1);
    assert_int_equal(pm3r_isqrt_u64(3), 1);
    assert_int_equal(pm3r_isqrt_u64(4), 2);
    assert_int_equal(pm3r_isqrt_u64(UINT64_MAX), 0xFFFFFFFFu); /* (2^32 - 1)^2 < 2^64 - 1 */
    /* 0.06 m^2 in Q56 gives sqrt(0.06) m in Q28: the default machine's home u.e */
    check_close((double)pm3r_isqrt_u64((uint64_t)llround(ldexp(0.06, 56))),
                 sqrt(0.06) * ldexp(1.0, 28), 1.0, "sqrt(0.06)");
    uint64_t x = 0x9E3779B97F4A7C15u;
    for (int n = 0; n < 200000; ++n) {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        const uint64_t v = x >> (n % 64); /* every magnitude */
        check_isqrt(v);
        const uint64_t k = v >> 32;
        check_isqrt(k * k);
        check_isqrt(k * k + 1u);
        if (k > 0u) {
            check_isqrt(k * k - 1u);
        }
    }
    for (int b = 0; b < 64; ++b) {
        const uint64_t p = (uint64_t)1 << b;
        check_isqrt(p);
        check_isqrt(p - 1u);
        check_isqrt(p + 1u);
    }
}

/* 1/x: m = floor(2^e / x) exactly, m in [2^30, 2^31]; the estimates within 4 of it. */
static void check_recip_one(pm3r_scale_q31 s, uint32_t xv)
{
    if (s.e < 31 || s.e > 62 || s.m < (1u << 30) || s.m > (1u << 31)) {
        fail_msg("recip(%u): m %u e %d out of range", xv, s.m, s.e);
    }
    const uint64_t one = (uint64_t)1 << s.e;
    if ((uint64_t)s.m * xv > one || ((uint64_t)s.m + 1u) * xv <= one) {
        fail_msg("recip(%u) = %u 2^-%d is not floor(2^e/x)", xv, s.m, s.e);
    }
}

/* The step's estimates (with and without a divider) within 4 of the exact floor. */
static void check_recip_est(pm3r_scale_q31 est, pm3r_scale_q31 exact, uint32_t xv)
{
    if (est.e != exact.e || llabs((long long)est.m - (long long)exact.m) > 4) {
        fail_msg("recip estimate(%u) = %u 2^-%d, exact %u 2^-%d", xv, est.m, est.e, exact.m,
                 exact.e);
    }
}

static void check_recip(uint32_t xv)
{
    const pm3r_scale_q31 exact = pm3r_recip_u32(xv);
    check_recip_one(exact, xv);
    check_recip_est(pm3r_recip_u32_div(xv), exact, xv);
    check_recip_est(pm3r_recip_u32_newton(xv), exact, xv);
    check_recip_est(pm3r_recip_u32_est(xv), exact, xv);
}

static void test_recip(void **state)
{
    (void)state;
    const pm3r_scale_q31 one = pm3r_recip_u32(1);
    assert_int_equal(one.m, 1u << 31); /* 1/1 = 2^31 2^-31 */
    assert_int_equal(one.e, 31);
    const pm3r_scale_q31 three = pm3r_recip_u32(3); /* 1/3 = floor(2^62/(3 2^30)) 2^-62 ... */
    check_close(ldexp((double)three.m, -three.e), 1.0 / 3.0, ldexp(1.0, -three.e), "1/3");
    check_recip(UINT32_MAX);
    check_recip(1u << 31);
    check_recip((1u << 31) + 1u);
    uint32_t x = 2463534242u;
    for (int n = 0; n < 200000; ++n) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        const uint32_t v = x >> (n % 32);
        check_recip(v == 0u ? 1u : v);
    }
}

/* The ARMv6-M product (16-bit halves) equals the native one, signs and extremes included. */
static void test_mul64_portable(void **state)
{
    (void)state;
    const int32_t edge[] = { 0, 1, -1, 2, -2, 65535, 65536, -65536, -65537, INT32_MAX,
                             INT32_MIN, INT32_MAX - 1, INT32_MIN + 1 };
    const size_t n_edge = sizeof edge / sizeof edge[0];
    for (size_t a = 0; a < n_edge; ++a) {
        for (size_t b = 0; b < n_edge; ++b) {
            assert_true(pm3r_mul64_portable(edge[a], edge[b]) == (int64_t)edge[a] * edge[b]);
        }
    }
    uint32_t x = 123456789u;
    for (int n = 0; n < 100000; ++n) {
        x = x * 1664525u + 1013904223u;
        const int32_t a = (int32_t)x;
        x = x * 1664525u + 1013904223u;
        const int32_t b = (int32_t)(x >> (n % 31));
        assert_true(pm3r_mul64_portable(a, b) == (int64_t)a * b);
    }
}

/* f(v, sh), a checked shift, flags an overflow. */
static void assert_overflows(int32_t (*f)(int64_t, unsigned, uint32_t *), int64_t v, unsigned sh)
{
    uint32_t ovf = 0u;
    (void)f(v, sh, &ovf);
    assert_int_not_equal(ovf, 0u);
}

/* Rounding and checked narrowing by hand. */
static void test_round_and_narrow(void **state)
{
    (void)state;
    assert_true(pm3r_rnd64(3, 1) == 2);   /* 1.5 -> 2 (halves up) */
    assert_true(pm3r_rnd64(-3, 1) == -1); /* -1.5 -> -1 */
    assert_true(pm3r_rnd64(5, 2) == 1);   /* 1.25 -> 1 */
    assert_true(pm3r_rnd64(-5, 2) == -1); /* -1.25 -> -1 */
    assert_true(pm3r_rnd64((int64_t)1 << 62, 62) == 1);
    uint32_t ovf = 0u;
    assert_int_equal(pm3r_narrow32(INT32_MAX, &ovf), INT32_MAX);
    assert_int_equal(pm3r_narrow32(INT32_MIN, &ovf), INT32_MIN); /* fits */
    assert_int_equal(pm3r_narrow32(-12345, &ovf), -12345);
    assert_int_equal(ovf, 0u);
    (void)pm3r_narrow32((int64_t)INT32_MAX + 1, &ovf);
    assert_int_not_equal(ovf, 0u);
    ovf = 0u;
    (void)pm3r_narrow32((int64_t)INT32_MIN - 1, &ovf);
    assert_int_not_equal(ovf, 0u);
    ovf = 0u;
    (void)pm3r_narrow32(INT64_MIN, &ovf);
    assert_int_not_equal(ovf, 0u);
    ovf = 0u;
    (void)pm3r_narrow32((int64_t)1 << 32, &ovf); /* low word 0: still refused */
    assert_int_not_equal(ovf, 0u);
    /* [-2^30, 2^30) */
    ovf = 0u;
    assert_int_equal(pm3r_narrow_half((1 << 30) - 1, &ovf), (1 << 30) - 1);
    assert_int_equal(pm3r_narrow_half(-(1 << 30), &ovf), -(1 << 30));
    assert_int_equal(ovf, 0u);
    (void)pm3r_narrow_half(1 << 30, &ovf);
    assert_int_not_equal(ovf, 0u);
    ovf = 0u;
    (void)pm3r_narrow_half(-(1 << 30) - 1, &ovf);
    assert_int_not_equal(ovf, 0u);
    /* shifted narrowing, by hand at each end of the format for the shifts the core uses:
     * floor(v / 2^sh) is INT32_MAX for v = INT32_MAX 2^sh + 2^sh - 1 and 2^31 one unit up;
     * INT32_MIN for v = INT32_MIN 2^sh and below it one unit down. Rounding moves each end by
     * half a unit: INT32_MAX 2^sh + 2^(sh-1) - 1 rounds to INT32_MAX, one more to 2^31. The
     * half-format version's ends are 2^30 - 1 and -2^30. */
    const unsigned shifts[] = { 1u, 5u, 18u, 22u, 24u, 25u, 26u, 27u, 28u, 29u, 30u, 31u };
    for (size_t n = 0; n < sizeof shifts / sizeof shifts[0]; ++n) {
        const unsigned sh = shifts[n];
        const int64_t unit = (int64_t)1 << sh;
        const int64_t top = (int64_t)INT32_MAX * unit + unit - 1;
        const int64_t bottom = (int64_t)INT32_MIN * unit;
        ovf = 0u;
        assert_int_equal(pm3r_shr_chk(top, sh, &ovf), INT32_MAX);
        assert_int_equal(pm3r_shr_chk(bottom, sh, &ovf), INT32_MIN);
        assert_int_equal(pm3r_shr_chk(-unit, sh, &ovf), -1);
        assert_int_equal(pm3r_shr_chk(unit - 1, sh, &ovf), 0);
        assert_int_equal(pm3r_rnd_chk((int64_t)INT32_MAX * unit + unit / 2 - 1, sh, &ovf),
                         INT32_MAX);
        assert_int_equal(pm3r_rnd_chk(bottom - unit / 2, sh, &ovf), INT32_MIN);
        assert_int_equal(ovf, 0u);
        assert_overflows(pm3r_shr_chk, top + 1, sh);
        assert_overflows(pm3r_shr_chk, bottom - 1, sh);
        assert_overflows(pm3r_rnd_chk, (int64_t)INT32_MAX * unit + unit / 2, sh);
        assert_overflows(pm3r_rnd_chk, bottom - unit / 2 - 1, sh);
        assert_overflows(pm3r_shr_chk, INT64_MIN, sh);
        if (sh >= 2u) {
            const int64_t half_top = ((int64_t)1 << 30) * unit - 1;
            const int64_t half_bottom = -((int64_t)1 << 30) * unit;
            ovf = 0u;
            assert_int_equal(pm3r_shr_chk_half(half_top, sh, &ovf), (1 << 30) - 1);
            assert_int_equal(pm3r_shr_chk_half(half_bottom, sh, &ovf), -(1 << 30));
            assert_int_equal(ovf, 0u);
            assert_overflows(pm3r_shr_chk_half, half_top + 1, sh);
            assert_overflows(pm3r_shr_chk_half, half_bottom - 1, sh);
        }
    }
    /* 33 bits: any int64 fits, -2^63 / 2^33 = -2^30 */
    ovf = 0u;
    assert_int_equal(pm3r_shr_chk(INT64_MIN, 33, &ovf), -(1 << 30));
    assert_int_equal(ovf, 0u);
    /* x * s: 3 (Q0) times 1/2 = 1.5 -> 2 (Q0) rounds; 2^29 (Q0) times 4 = 2^31 does not fit */
    const pm3r_scale_q31 half = { 1u << 30, 31 };
    ovf = 0u;
    assert_int_equal(pm3r_mul_scale(3, 0, half, 0, &ovf), 2);
    assert_int_equal(pm3r_mul_scale(-3, 0, half, 0, &ovf), -1);
    assert_int_equal(ovf, 0u);
    const pm3r_scale_q31 four = { 1u << 30, 28 };
    assert_int_equal(pm3r_mul_scale((1 << 29) - 1, 0, four, 0, &ovf), INT32_MAX - 3); /* 2^31 - 4 */
    assert_int_equal(ovf, 0u);
    (void)pm3r_mul_scale(1 << 29, 0, four, 0, &ovf);
    assert_int_not_equal(ovf, 0u);
}

/* 1/x in a fixed format: round(2^(qx+qout) / x) within 3 LSB (the estimate's 4 units, halved at
 * least once, plus the rounding), and refused past the format.
 * 1 m (Q28) -> 1 /m (Q24) exactly; u.e = 0.245 m -> 4.0816 /m. */
static void test_recip_fixed(void **state)
{
    (void)state;
    uint32_t ovf = 0u;
    assert_int_equal(pm3r_recip_q_chk(1u << 28, 28, 24, &ovf), 1 << 24);
    check_close(pm3r_recip_q_chk((uint32_t)q_of(0.245, 28), 28, 24, &ovf),
                 ldexp(1.0, 52) / (double)q_of(0.245, 28), 3.0, "1/0.245");
    assert_int_equal(ovf, 0u);
    uint32_t x = 88172645u;
    for (int n = 0; n < 100000; ++n) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        const uint32_t v = (x >> 8) | (1u << 22); /* [1/64 m, 1/16 m + ...) in Q28: fits Q24 */
        const double want = ldexp(1.0, 52) / (double)v;
        check_close(pm3r_recip_q_chk(v, 28, 24, &ovf), want, 3.0, "1/x in Q24");
    }
    assert_int_equal(ovf, 0u);
    (void)pm3r_recip_q_chk(1u << 20, 28, 24, &ovf); /* 1/(1/256 m) = 256 /m > Q7.24's 128 */
    assert_int_not_equal(ovf, 0u);
}

/* ---------------------------------------------------------------------------------------- */
/* init */

static void expect_param_refused(const pm3r_params_q31 *p, const char *what)
{
    pm3r_instance_q31 S;
    memset(&S, 0xA5, sizeof S);
    pm3r_instance_q31 before = S;
    const pm3r_status st = pm3r_init_q31(&S, p);
    if (st != PM3R_ERR_PARAM) {
        fail_msg("%s: init returned %d, want PM3R_ERR_PARAM", what, (int)st);
    }
    if (memcmp(&S, &before, sizeof S) != 0) {
        fail_msg("%s: init wrote the instance although it refused", what);
    }
}

static void test_init_refuses_bad_params(void **state)
{
    (void)state;
    const pm3r_ref_params ref = ref_default();
    const pm3r_params_q31 good = q31_params(&ref);
    pm3r_instance_q31 S;
    assert_int_equal(pm3r_init_q31(&S, &good), PM3R_OK);
    assert_int_equal(pm3r_init_q31(NULL, &good), PM3R_ERR_PARAM);
    assert_int_equal(pm3r_init_q31(&S, NULL), PM3R_ERR_PARAM);
    const int32_t one_m = 1 << PM3R_QF_LEN;
    pm3r_params_q31 p;
#define REFUSE(stmt, what) \
    do { \
        p = good; \
        stmt; \
        expect_param_refused(&p, what); \
    } while (0)
    REFUSE(p.chain[1].e[2] = q_of(0.999, PM3R_QF_UNIT), "e not unit");
    REFUSE(p.chain[0].a[0] = one_m + 1, "a beyond 1 m");
    REFUSE(p.chain[2].b[1] = -one_m - 1, "b beyond 1 m");
    REFUSE(p.chain[0].d[0] = one_m + 1, "d beyond 1 m");
    REFUSE(p.h[2] = one_m + 1, "h beyond 1 m");
    REFUSE(memset(p.chain[1].a, 0, sizeof p.chain[1].a), "a = 0");
    REFUSE(p.chain[0].strut_length = 0, "l = 0");
    REFUSE(p.chain[0].strut_length = one_m + 1, "l beyond 1 m");
    REFUSE(p.chain[0].strut_com = p.chain[0].strut_length + 1, "l_g beyond l");
    REFUSE(p.chain[0].strut_com = -1, "l_g < 0");
    /* (0, l), open, as in the float core and the reference: the ends are refused, one LSB
     * inside each is taken */
    REFUSE(p.chain[0].strut_com = 0, "l_g = 0 (at C_i)");
    REFUSE(p.chain[0].strut_com = p.chain[0].strut_length, "l_g = l (at A_i)");
    p = good;
    p.chain[0].strut_com = 1;
    assert_int_equal(pm3r_init_q31(&S, &p), PM3R_OK);
    p.chain[0].strut_com = p.chain[0].strut_length - 1;
    assert_int_equal(pm3r_init_q31(&S, &p), PM3R_OK);
    REFUSE(p.chain[2].strut_mass = 0, "strut mass 0");
    REFUSE(p.chain[2].slider_mass = -1, "slider mass < 0");
    REFUSE(p.chain[1].strut_inertia_t = 0, "strut I_t 0");
    REFUSE(p.chain[1].strut_inertia_a = 0, "strut I_a 0");
    REFUSE(p.chain[1].screw_inertia = 0, "screw inertia 0");
    REFUSE(p.chain[1].rotor_inertia = -5, "rotor inertia < 0");
    REFUSE(p.chain[0].lead = 0, "lead 0");
    REFUSE(p.chain[0].lead = q_of(0.0005, PM3R_QF_LEN), "lead 0.5 mm (2 pi/lead past Q13.18)");
    REFUSE(p.chain[0].stroke_max = p.chain[0].stroke_min, "empty stroke");
    REFUSE(p.limits.inverse_index_min = 0, "inverse threshold 0");
    REFUSE(p.limits.direct_index_min = 1 << PM3R_QF_UNIT, "direct threshold 1");
    REFUSE(p.limits.phi_max = 0, "phi_max 0");
    REFUSE(p.limits.dphi_max = (1 << 30) + 1, "dphi_max past half of Q6.25 (32 rad/s)");
    REFUSE(p.limits.ddphi_max = -1, "ddphi_max < 0");
    REFUSE(p.limits.force_max = (1 << 30) + 1, "force_max past 65536 N");
    REFUSE(p.chain[2].a[1] = q_of(0.005, PM3R_QF_LEN); p.chain[2].a[0] = 0,
           "|a| = 5 mm, below the 1 cm envelope");
    REFUSE(p.chain[1].strut_length = q_of(0.015, PM3R_QF_LEN);
           p.chain[1].strut_com = q_of(0.0075, PM3R_QF_LEN), "l = 1.5 cm, below 2 cm");
    REFUSE(p.limits.inverse_index_min = q_of(0.05, PM3R_QF_UNIT),
           "l inverse_index_min = 12.5 mm < 1/64 m (1/(u.e) past Q7.24)");
    REFUSE(p.limits.direct_index_min = q_of(0.01, PM3R_QF_UNIT), "direct threshold below 1/64");
    /* (lead / 2 pi) m_s (1 - k) = (0.7 / 2 pi) 200 (1 - 0.5) = 11.1 kg m: within 16, taken;
     * with l_g one LSB (k = 0) it is 22.3 kg m, past the 16 kg m of Q5.26's half: refused. The
     * other coefficient, (lead / 2 pi)(m_s k (1 - k) - I_t / l^2), is 5.6 kg m less the
     * default I_t's share (below 0.01 kg m) in the first case, and below it in the second. */
    p = good;
    p.chain[1].strut_mass = q_of(200.0, PM3R_QF_MASS);
    p.chain[1].lead = q_of(0.7, PM3R_QF_LEN);
    p.chain[1].strut_com = p.chain[1].strut_length / 2;
    assert_int_equal(pm3r_init_q31(&S, &p), PM3R_OK);
    REFUSE(p.chain[1].strut_mass = q_of(200.0, PM3R_QF_MASS);
           p.chain[1].lead = q_of(0.7, PM3R_QF_LEN); p.chain[1].strut_com = 1,
           "strut torque per qdd 22 kg m, past 16 kg m");
    REFUSE(p.platform_inertia[1][1] = 0, "platform inertia diagonal 0");
    REFUSE(p.platform_inertia[0][2] = (1 << 30) + 1, "platform inertia past 2 kg m^2");
#undef REFUSE
}

/* ---------------------------------------------------------------------------------------- */
/* kinematics by hand */

/* Home (phi = 0): for chain 1, s = h + a - b - d = (0, 0, 0.3) + (0, 0.12, 0) - (0, 0.2, 0)
 * - (-0.05, -0.08, 0) = (0.05, 0, 0.3); e.s = 0.3, s_perp = (0.05, 0, 0), disc = 0.25^2 - 0.05^2
 * = 0.06, q = 0.3 - sqrt(0.06) = 0.0550510257 m; chains 2 and 3 are chain 1 turned by 120 deg.
 * w.e = sqrt(0.06) / 0.25 = 0.9798. Tolerance: the geometry's rounding to Q3.28 (< 2^-29 m a
 * component) moves q by a few 1e-9 m; 2e-8 m. */
static void test_home(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const pm3r_setpoint_q31 in = setpoint_phi(0.0, 0.0, 0.0);
    pm3r_kin_q31 k;
    assert_int_equal(pm3r_ik_step_q31(&S, &in, &k), PM3R_OK);
    const pm3r_vec_result d = pm3r_result_from_kin_q31(&k);
    for (int i = 0; i < 3; ++i) {
        check_close(d.q[i], 0.3 - sqrt(0.06), 2e-8, "home q");
        assert_int_equal(k.qd[i], 0); /* no motion: exactly zero */
        assert_int_equal(k.qdd[i], 0);
        assert_int_equal(k.qddd[i], 0);
    }
    check_close(d.inverse_index, sqrt(0.06) / 0.25, 1e-8, "home inverse index");
}

/* Pure yaw psi keeps the chains alike (the machine has three-fold symmetry). With n the chain's
 * radial and t = z x n its tangential unit vector, a = 0.12 n, b + d = 0.12 n + 0.05 t, so
 * s_xy = 0.12 (cos psi - 1) n + (0.12 sin psi - 0.05) t and
 *   S(psi) = |s_xy|^2 = 0.0288 (1 - cos psi) - 0.012 sin psi + 0.0025
 * (= 0.12^2 + 0.13^2 - 2 0.12 0.13 cos(psi - beta), tan beta = 0.05/0.12),
 *   q = 0.3 - sqrt(l^2 - S),  qd = S'(psi) dpsi / (2 sqrt(l^2 - S)),
 *   S'(psi) = 0.0288 sin psi - 0.012 cos psi.
 * qd's tolerance: Q6.25's LSB is 3e-8 m/s; 1e-7. */
static void test_pure_yaw(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const double psis[] = { -0.3, 0.2, 0.1 };
    const double dpsi = 0.8; /* rad/s */
    for (size_t n = 0; n < sizeof psis / sizeof psis[0]; ++n) {
        const double psi = psis[n];
        const double s2 = 0.0288 * (1.0 - cos(psi)) - 0.012 * sin(psi) + 0.0025;
        const double root = sqrt(0.0625 - s2);
        const double q = 0.3 - root;
        const double qd = (0.0288 * sin(psi) - 0.012 * cos(psi)) * dpsi / (2.0 * root);
        pm3r_setpoint_q31 in = setpoint_phi(0.0, 0.0, psi);
        in.dphi[2] = q_of(dpsi, PM3R_QF_RATE);
        pm3r_kin_q31 k;
        assert_int_equal(pm3r_ik_step_q31(&S, &in, &k), PM3R_OK);
        const pm3r_vec_result d = pm3r_result_from_kin_q31(&k);
        check_close3(d.q, q, 2e-8, "yaw q");
        check_close3(d.qd, qd, 1e-7, "yaw qd");
    }
}

/* Static pure yaw: the torque that holds the machine still. Energy balance: turning the platform
 * about z at rate dpsi moves every slider by the same qd (symmetry), the joints C_i rise by
 * qd (e = z, d has no z part) and A_i does not rise (a_i lies in the platform plane, the yaw
 * keeps it at h's height), so each strut's centre, at C + (l_g/l)(A - C), rises by
 * (1 - l_g/l) qd, and the platform's centre is fixed. With no motion the only power is
 * gravity's:  sum_i tau_i (2 pi / p) qd = 3 g (m_slider + m_strut (1 - l_g/l)) qd, and the
 * three torques are equal, so
 *   tau_i = g (p / 2 pi)(m_slider + m_strut (1 - l_g/l))
 *         = 9.81 (0.005 / 2 pi)(1.2 + 0.6 (1 - 0.125/0.25)) = 0.0117098 N*m,
 * all of it gravity: the slider's part g (p/2 pi) m_slider = 0.0093679 N*m and the strut's
 * g (p/2 pi) m_strut (1 - l_g/l) = 0.0023420 N*m; every other cause and body exactly 0.
 * Tolerance 2e-6 N*m (4 LSB of Q10.21, 1.7e-4 of the torque): the masses, lead and geometry
 * are rounded to their formats. */
static void test_static_yaw_torque(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const double k = 0.005 / (2.0 * kPi) * kG;
    const double slider = k * 1.2, strut = k * 0.6 * 0.5;
    const double psis[] = { 0.0, -0.3, 0.15 };
    for (size_t n = 0; n < sizeof psis / sizeof psis[0]; ++n) {
        const pm3r_setpoint_q31 in = setpoint_phi(0.0, 0.0, psis[n]);
        pm3r_ff_full_q31 full;
        pm3r_ff_q31 fast;
        assert_int_equal(pm3r_ff_step_full_q31(&S, &in, NULL, &full), PM3R_OK);
        assert_int_equal(pm3r_ff_step_q31(&S, &in, NULL, &fast), PM3R_OK);
        pm3r_vec_result d, df;
        pm3r_result_from_full_q31(&full, &d);
        pm3r_result_from_fast_q31(&fast, &df);
        for (int i = 0; i < 3; ++i) {
            check_close(d.tau[i], slider + strut, 2e-6, "static yaw torque (full)");
            check_close(df.tau[i], slider + strut, 2e-6, "static yaw torque (fast)");
            check_close(d.tau_body[PM3R_BODY_SLIDER][i], slider, 2e-6, "slider part");
            check_close(d.tau_body[PM3R_BODY_STRUT][i], strut, 2e-6, "strut part");
            check_close(d.tau_cause[PM3R_CAUSE_GRAV][i], slider + strut, 2e-6, "gravity part");
            assert_int_equal(full.tau_cause[PM3R_CAUSE_ACC][i], 0);
            assert_int_equal(full.tau_cause[PM3R_CAUSE_VEL][i], 0);
            assert_int_equal(full.tau_cause[PM3R_CAUSE_EXT][i], 0);
            assert_int_equal(full.tau_body[PM3R_BODY_PLATFORM][i], 0);
            assert_int_equal(full.tau_body[PM3R_BODY_SCREW][i], 0);
            assert_int_equal(full.tau_body[PM3R_BODY_ROTOR][i], 0);
            assert_int_equal(full.tau_body[PM3R_BODY_EXT][i], 0);
            assert_int_equal(full.power[i], 0); /* dtheta = 0 */
        }
    }
}

/* The parts sum to the total exactly (integers: each part is rounded once, the total is their
 * sum), by cause and by body; the external cause is the external body; each power part is its
 * torque times dtheta rounded once, so the power parts sum to the total within (n + 1)/2 LSB:
 * 2 LSB over the 4 causes, 3 over the 6 bodies. */
static void test_parts_sum_to_total(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const pm3r_setpoint_q31 in = setpoint_general();
    const pm3r_wrench_q31 w = wrench_general();
    pm3r_ff_full_q31 f;
    assert_int_equal(pm3r_ff_step_full_q31(&S, &in, &w, &f), PM3R_OK);
    for (int i = 0; i < 3; ++i) {
        int64_t by_cause = 0, by_body = 0, p_cause = 0, p_body = 0;
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            by_cause += f.tau_cause[c][i];
            p_cause += f.power_cause[c][i];
            assert_int_not_equal(f.tau_cause[c][i], 0); /* every cause is active here */
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            by_body += f.tau_body[b][i];
            p_body += f.power_body[b][i];
            assert_int_not_equal(f.tau_body[b][i], 0);
        }
        assert_true(by_cause == f.tau[i]);
        assert_true(by_body == f.tau[i]);
        assert_int_equal(f.tau_cause[PM3R_CAUSE_EXT][i], f.tau_body[PM3R_BODY_EXT][i]);
        assert_true(llabs(p_cause - f.power[i]) <= 2);
        assert_true(llabs(p_body - f.power[i]) <= 3);
    }
}

/* No wrench (NULL) and a zero wrench are the same input. */
static void test_null_wrench_is_zero_wrench(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const pm3r_setpoint_q31 in = setpoint_general();
    pm3r_wrench_q31 zero;
    memset(&zero, 0, sizeof zero);
    pm3r_ff_full_q31 a, b;
    pm3r_ff_q31 c, d;
    assert_int_equal(pm3r_ff_step_full_q31(&S, &in, NULL, &a), PM3R_OK);
    assert_int_equal(pm3r_ff_step_full_q31(&S, &in, &zero, &b), PM3R_OK);
    assert_int_equal(pm3r_ff_step_q31(&S, &in, NULL, &c), PM3R_OK);
    assert_int_equal(pm3r_ff_step_q31(&S, &in, &zero, &d), PM3R_OK);
    assert_memory_equal(&a, &b, sizeof a);
    assert_memory_equal(&c, &d, sizeof c);
    /* the three entry points share one kinematics routine: the same kinematics */
    pm3r_kin_q31 k;
    assert_int_equal(pm3r_ik_step_q31(&S, &in, &k), PM3R_OK);
    assert_memory_equal(&k, &a.kin, sizeof k);
    assert_memory_equal(&k, &c.kin, sizeof k);
}

/* ---------------------------------------------------------------------------------------- */
/* guards: each code, in order, with the outputs untouched */

typedef struct outputs {
    pm3r_kin_q31 kin;
    pm3r_ff_q31 fast;
    pm3r_ff_full_q31 full;
} outputs;

/* Runs all three steps on outputs filled with a pattern; each must return want and leave its
 * output as it was. */
static void expect_refusal(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                           const pm3r_wrench_q31 *ext, pm3r_status want, const char *what)
{
    outputs o, before;
    memset(&o, 0x5A, sizeof o);
    before = o;
    /* pm3r_ik_step_q31 takes no wrench: it is run only when the refusal is the setpoint's */
    const pm3r_status a = ext == NULL ? pm3r_ik_step_q31(S, in, &o.kin) : want;
    const pm3r_status b = pm3r_ff_step_q31(S, in, ext, &o.fast);
    const pm3r_status c = pm3r_ff_step_full_q31(S, in, ext, &o.full);
    check_refused(what, (int)want, (int)c, (int)b, (int)a, &o, &before, sizeof o);
}

static void expect_ok(const pm3r_instance_q31 *S, const pm3r_setpoint_q31 *in,
                      const pm3r_wrench_q31 *ext, const char *what)
{
    pm3r_ff_full_q31 f;
    pm3r_ff_q31 g;
    const pm3r_status a = pm3r_ff_step_full_q31(S, in, ext, &f);
    const pm3r_status b = pm3r_ff_step_q31(S, in, ext, &g);
    if (a != PM3R_OK || b != PM3R_OK) {
        fail_msg("%s: statuses full %d fast %d, want PM3R_OK", what, (int)a, (int)b);
    }
}

/* Each input at its limit passes; one LSB beyond, on either side, is INPUT_LIMIT; INT32_MIN
 * (whose absolute value does not exist in int32) is refused, not wrapped. */
static void test_input_limits(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const pm3r_limits_q31 *L = &S.limits;
    const int32_t lims[7] = { L->phi_max, L->dphi_max, L->ddphi_max, L->dddphi_max,
                              L->force_max, L->moment_max, L->point_max };
    for (int k = 0; k < 3; ++k) {
        for (int f = 0; f < 7; ++f) {
            for (int sign = -1; sign <= 1; sign += 2) {
                pm3r_setpoint_q31 in = setpoint_phi(0.0, 0.0, 0.0);
                pm3r_wrench_q31 w;
                memset(&w, 0, sizeof w);
                int32_t *field[7] = { &in.phi[k], &in.dphi[k], &in.ddphi[k], &in.dddphi[k],
                                      &w.force[k], &w.moment[k], &w.point[k] };
                /* at the limit: not INPUT_LIMIT (the pose may still be refused by the guard) */
                *field[f] = sign * lims[f];
                pm3r_ff_q31 out;
                if (pm3r_ff_step_q31(&S, &in, &w, &out) == PM3R_ERR_INPUT_LIMIT) {
                    fail_msg("field %d axis %d at its limit refused as INPUT_LIMIT", f, k);
                }
                *field[f] = sign * lims[f] + sign;
                expect_refusal(&S, &in, f < 4 ? NULL : &w, PM3R_ERR_INPUT_LIMIT,
                               "one LSB past a limit");
                *field[f] = INT32_MIN;
                expect_refusal(&S, &in, f < 4 ? NULL : &w, PM3R_ERR_INPUT_LIMIT,
                               "INT32_MIN input");
            }
        }
    }
}

static void test_guard_codes_in_order(void **state)
{
    (void)state;
    const pm3r_ref_params ref = ref_default();
    const pm3r_params_q31 good = q31_params(&ref);
    const pm3r_setpoint_q31 home = setpoint_phi(0.0, 0.0, 0.0);
    pm3r_params_q31 p;
    pm3r_instance_q31 S;

    /* UNREACHABLE: a strut of 0.04 m cannot span |s_perp| = 0.05 m at home */
    p = good;
    for (int i = 0; i < 3; ++i) {
        p.chain[i].strut_length = q_of(0.04, PM3R_QF_LEN);
        p.chain[i].strut_com = q_of(0.02, PM3R_QF_LEN);
    }
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_UNREACHABLE, "strut too short");
    /* INPUT_LIMIT comes before UNREACHABLE */
    pm3r_setpoint_q31 past = home;
    past.dphi[1] = S.limits.dphi_max + 1;
    expect_refusal(&S, &past, NULL, PM3R_ERR_INPUT_LIMIT, "limit before unreachable");
    /* UNREACHABLE comes before STROKE */
    p.chain[0].stroke_max = q_of(0.01, PM3R_QF_LEN);
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_UNREACHABLE, "unreachable before stroke");

    /* STROKE: home q = 0.0551 m > 0.05 m on chain 3 only */
    p = good;
    p.chain[2].stroke_max = q_of(0.05, PM3R_QF_LEN);
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_STROKE, "stroke_max below home");
    p.chain[2].stroke_max = q_of(0.12, PM3R_QF_LEN);
    p.chain[1].stroke_min = q_of(0.06, PM3R_QF_LEN);
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_STROKE, "stroke_min above home");
    /* STROKE comes before INVERSE_SINGULAR and DIRECT_SINGULAR */
    p.limits.inverse_index_min = q_of(0.99, PM3R_QF_UNIT);
    p.limits.direct_index_min = q_of(0.9, PM3R_QF_UNIT);
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_STROKE, "stroke before the singularities");

    /* INVERSE_SINGULAR: home w.e = 0.9798 < 0.99; it comes before DIRECT_SINGULAR */
    p = good;
    p.limits.inverse_index_min = q_of(0.99, PM3R_QF_UNIT);
    p.limits.direct_index_min = q_of(0.9, PM3R_QF_UNIT);
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_INVERSE_SINGULAR, "inverse before direct");
    p.limits.inverse_index_min = q_of(0.97, PM3R_QF_UNIT); /* 0.9798 passes */
    S = q31_instance(&p);
    expect_refusal(&S, &home, NULL, PM3R_ERR_DIRECT_SINGULAR, "home's direct index < 0.9");

    /* DIRECT_SINGULAR on the default machine: the yaw near 0.4 rad (see test_ref_model:
     * the direct index falls to about 0.007 there), a pose the limits allow */
    S = q31_instance(&good);
    const pm3r_setpoint_q31 yaw = setpoint_phi(0.0, 0.0, 0.4);
    expect_refusal(&S, &yaw, NULL, PM3R_ERR_DIRECT_SINGULAR, "yaw 0.4 rad");
    expect_ok(&S, &home, NULL, "home passes");
}

/* The radial layout of docs/model.md, with the slider joints offset radially (d_i = -0.03 n_i, so
 * b_i + d_i = 0.17 n_i): under pure yaw psi, s_xy = 0.12 n(psi) - 0.17 n, so
 *   |s_xy|^2 = 0.12^2 + 0.17^2 - 2 0.12 0.17 cos(psi),  q = 0.3 - sqrt(l^2 - |s_xy|^2)
 * for all three chains. Its home is a direct singularity (every r_i x u_i is horizontal and
 * tangential there, so det M = 0; the reason default.json offsets C_i tangentially): the guard
 * must refuse psi = 0 and pass psi = +-0.2, +-0.3 (direct index about 0.33 and 0.49). The static
 * torque of test_static_yaw_torque holds here too (its derivation uses only the symmetry and a_i
 * in the platform plane). */
static void test_pure_yaw_model_md_machine(void **state)
{
    (void)state;
    pm3r_ref_params ref = ref_default();
    for (int i = 0; i < 3; ++i) {
        const double nx = ref.chain[i].b[0] / 0.2, ny = ref.chain[i].b[1] / 0.2; /* b = 0.2 n */
        ref.chain[i].d[0] = -0.03 * nx;
        ref.chain[i].d[1] = -0.03 * ny;
        ref.chain[i].d[2] = 0.0;
    }
    const pm3r_params_q31 p = q31_params(&ref);
    const pm3r_instance_q31 S = q31_instance(&p);
    const pm3r_setpoint_q31 home = setpoint_phi(0.0, 0.0, 0.0);
    expect_refusal(&S, &home, NULL, PM3R_ERR_DIRECT_SINGULAR, "radial layout at home");
    const double psis[] = { -0.3, -0.2, 0.2, 0.3 };
    const double tau = 0.005 / (2.0 * kPi) * kG * (1.2 + 0.6 * 0.5);
    for (size_t n = 0; n < sizeof psis / sizeof psis[0]; ++n) {
        const double s2 = 0.12 * 0.12 + 0.17 * 0.17 - 2.0 * 0.12 * 0.17 * cos(psis[n]);
        const double q = 0.3 - sqrt(0.0625 - s2);
        const pm3r_setpoint_q31 in = setpoint_phi(0.0, 0.0, psis[n]);
        pm3r_ff_full_q31 f;
        assert_int_equal(pm3r_ff_step_full_q31(&S, &in, NULL, &f), PM3R_OK);
        pm3r_vec_result d;
        pm3r_result_from_full_q31(&f, &d);
        check_close3(d.q, q, 2e-8, "radial layout yaw q");
        check_close3(d.tau, tau, 2e-6, "radial layout static yaw torque");
    }
}

/* ---------------------------------------------------------------------------------------- */
/* overflow: never a wrapped value */

/* The external part of the torque is linear in the force. Scaling a force F0 at a fixed point
 * by k = 2^n up to the widest limit init accepts (65536 N, 4 m), every step either returns OK
 * with tau_ext(k F0) = k tau_ext(F0) (within the rounding: k/2 + 2 LSB) or PM3R_ERR_OVERFLOW;
 * once it overflows it stays so, and OK results never change sign (no wrap). */
static void test_overflow_is_reported(void **state)
{
    (void)state;
    const pm3r_ref_params ref = ref_default();
    pm3r_params_q31 p = q31_params(&ref);
    p.limits.force_max = 1 << 30;   /* 65536 N */
    p.limits.point_max = 1 << 30;   /* 4 m */
    p.limits.moment_max = 1 << 30;  /* 8192 N*m */
    const pm3r_instance_q31 S = q31_instance(&p);
    const pm3r_setpoint_q31 in = setpoint_phi(0.05, 0.0, 0.0);
    pm3r_wrench_q31 w;
    memset(&w, 0, sizeof w);
    w.point[0] = q_of(3.9, PM3R_QF_LEN);
    w.point[1] = q_of(-3.9, PM3R_QF_LEN);
    int32_t base[3] = { 0, 0, 0 };
    int overflowed = 0, n_ok = 0, n_ovf = 0;
    for (int n = 0; n <= 16; ++n) {
        /* F0 = (1, 0.5, 1) N, times 2^n, n = 0..16 -> up to 65536 N */
        w.force[0] = (int32_t)1 << (PM3R_QF_FORCE + n);
        w.force[1] = (int32_t)1 << (PM3R_QF_FORCE + n - 1);
        w.force[2] = (int32_t)1 << (PM3R_QF_FORCE + n);
        pm3r_ff_full_q31 f;
        memset(&f, 0x5A, sizeof f);
        const pm3r_ff_full_q31 before = f;
        const pm3r_status st = pm3r_ff_step_full_q31(&S, &in, &w, &f);
        if (st == PM3R_ERR_OVERFLOW) {
            overflowed = 1;
            ++n_ovf;
            assert_memory_equal(&f, &before, sizeof f);
            continue;
        }
        assert_int_equal(st, PM3R_OK);
        assert_false(overflowed); /* monotone: larger forces cannot come back in range */
        ++n_ok;
        for (int i = 0; i < 3; ++i) {
            const int32_t t = f.tau_cause[PM3R_CAUSE_EXT][i];
            if (n == 0) {
                base[i] = t;
                continue;
            }
            const double want = ldexp((double)base[i], n);
            const double tol = ldexp(0.5, n) + 2.0 + ldexp(1.0, n); /* base's own rounding */
            check_close((double)t, want, tol, "external torque linear in the force");
        }
    }
    /* the sweep crosses the range of the formats: both outcomes were seen */
    assert_true(n_ok >= 8);
    assert_true(n_ovf >= 1);
}

/* Inside the default envelope nothing overflows: every corner of the rate box (|dphi| = 10,
 * |ddphi| = 200, |dddphi| = 1e4 rad/s^n, all sign combinations) at poses across the tilt
 * range, with no wrench and with the largest one (|F_k| = 5 kN at |p_k| = 0.5 m, |M_k| =
 * 500 N*m, all force and moment signs), either passes or is refused by the guard, never
 * PM3R_ERR_OVERFLOW. There the powers reach past Q17.14's +-131 kW: they must be exactly
 * saturated where tau dtheta (from the outputs, dtheta = (2 pi / 0.005 m) qd) is beyond it by
 * more than the rounding, and equal to it within 2e-6 relative + 2 LSB elsewhere. */
static void check_power(int32_t power, int32_t tau, int32_t qd, int *n_saturated)
{
    const double p = pm3r_q_to_double(tau, PM3R_QF_TORQUE) * (2.0 * kPi / 0.005)
                     * pm3r_q_to_double(qd, PM3R_QF_VEL);
    const double full = ldexp((double)INT32_MAX, -PM3R_QF_POWER);
    const double margin = 1e-5 * full;
    if (fabs(p) > full + margin) {
        assert_int_equal(power, p > 0 ? INT32_MAX : -INT32_MAX);
        ++*n_saturated;
    } else if (fabs(p) < full - margin) {
        check_close(pm3r_q_to_double(power, PM3R_QF_POWER), p, 2e-6 * fabs(p) + 2.5e-4,
                     "power = tau dtheta");
    }
}

static void test_default_envelope_never_overflows(void **state)
{
    (void)state;
    const pm3r_instance_q31 S = default_instance();
    const pm3r_limits_q31 *L = &S.limits;
    const double poses[][3] = { { 0, 0, 0 },     { 0.3, 0, 0 },  { 0, -0.3, 0 },
                                { 0.2, 0.2, 0.2 }, { -0.25, 0.1, -0.3 }, { 0.1, -0.2, 0.25 } };
    int n_ok = 0, n_saturated = 0;
    for (size_t n = 0; n < sizeof poses / sizeof poses[0]; ++n) {
        for (int corner = 0; corner < 512; ++corner) {
            pm3r_setpoint_q31 in = setpoint_phi(poses[n][0], poses[n][1], poses[n][2]);
            for (int k = 0; k < 3; ++k) {
                in.dphi[k] = (corner >> k & 1) ? L->dphi_max : -L->dphi_max;
                in.ddphi[k] = (corner >> (k + 3) & 1) ? L->ddphi_max : -L->ddphi_max;
                in.dddphi[k] = (corner >> (k + 6) & 1) ? L->dddphi_max : -L->dddphi_max;
            }
            for (int wc = -1; wc < 8; ++wc) {
                pm3r_wrench_q31 w;
                for (int k = 0; k < 3; ++k) {
                    const int32_t sg = (wc >> k & 1) ? 1 : -1;
                    w.force[k] = sg * L->force_max;
                    w.moment[k] = -sg * L->moment_max;
                    w.point[k] = (k == 1 ? -1 : 1) * L->point_max;
                }
                pm3r_ff_full_q31 f;
                const pm3r_status st = pm3r_ff_step_full_q31(&S, &in, wc < 0 ? NULL : &w, &f);
                if (st == PM3R_ERR_OVERFLOW) {
                    fail_msg("overflow inside the default envelope (pose %zu, corner %d, wrench %d)",
                             n, corner, wc);
                }
                if (st != PM3R_OK) {
                    continue;
                }
                ++n_ok;
                for (int i = 0; i < 3; ++i) {
                    check_power(f.power[i], f.tau[i], f.kin.qd[i], &n_saturated);
                    for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
                        check_power(f.power_cause[c][i], f.tau_cause[c][i], f.kin.qd[i],
                                    &n_saturated);
                    }
                }
            }
        }
    }
    assert_true(n_ok > 4096);
    assert_true(n_saturated > 0); /* the saturation was exercised */
}

/* ---------------------------------------------------------------------------------------- */
/* no float */

/* Undefined symbols of the q31 core's objects built for a Cortex-M with soft float, one per
 * line, into path; returns the shell's status. The flags are the target images' (firmware.mk)
 * as far as code generation goes. */
static int undefined_symbols(const char *cpu, const char *sources, const char *dir,
                             const char *path)
{
    char cmd[4096];
    snprintf(cmd, sizeof cmd,
             "set -e; for f in %s; do "
             "arm-none-eabi-gcc -mcpu=%s -mthumb -mfloat-abi=soft -Os -std=c11 "
             "-I%s/firmware/include -I%s/firmware/src/core -c \"$f\" -o %s/obj.o; "
             "arm-none-eabi-nm -u %s/obj.o | awk '{print $2}'; done > %s",
             sources, cpu, PM3R_TOP, PM3R_TOP, dir, dir, path);
    return system(cmd);
}

/* Symbols a fixed-point object may need from the toolchain: 64-bit multiply and shifts,
 * integer division, count-leading-zeros, memcpy/memset, and the core's own functions.
 * Anything else (a soft-float routine __aeabi_f..., __aeabi_d..., __aeabi_i2f, or libm) is a
 * float in the fixed-point core. */
static int allowed_symbol(const char *name)
{
    static const char *const allowed[] = {
        "__aeabi_lmul",   "__aeabi_llsl",   "__aeabi_llsr",    "__aeabi_lasr",
        "__aeabi_uidiv",  "__aeabi_uidivmod", "__aeabi_idiv",  "__aeabi_idivmod",
        "__aeabi_uldivmod", "__aeabi_ldivmod", "__clzsi2",     "__clzdi2",
        "memcpy",         "memset",         "memmove",
    };
    if (strncmp(name, "pm3r_", 5) == 0) {
        return 1;
    }
    for (size_t k = 0; k < sizeof allowed / sizeof allowed[0]; ++k) {
        if (strcmp(name, allowed[k]) == 0) {
            return 1;
        }
    }
    return 0;
}

/* Returns the number of symbols outside the allowed list, printing them. */
static int foreign_symbols(const char *path)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        fail_msg("cannot read %s", path);
    }
    char line[256];
    int n = 0;
    while (fgets(line, sizeof line, f) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        if (line[0] != '\0' && !allowed_symbol(line)) {
            printf("    not integer-only: %s\n", line);
            ++n;
        }
    }
    fclose(f);
    return n;
}

/* The M0+ and M3 images are built with -mfloat-abi=soft, where any float or double operation
 * becomes a call to a soft-float routine. Each q31 source, so compiled, refers to none (the
 * sources also poison the identifiers float and double). The control case, a one-line float
 * multiply, must be caught, so that the check can fail. Needs arm-none-eabi-gcc (the firmware
 * group of tools/ensure-deps.sh); skipped where it is missing. */
static void test_no_float_in_q31_core(void **state)
{
    (void)state;
    if (system("arm-none-eabi-gcc --version > /dev/null 2>&1") != 0) {
        skip();
    }
    char dir[] = "/tmp/pm3r_q31_nofloat_XXXXXX";
    if (mkdtemp(dir) == NULL) {
        fail_msg("mkdtemp failed");
    }
    char list[512], control[512], sources[512];
    snprintf(list, sizeof list, "%s/undefined.txt", dir);
    snprintf(sources, sizeof sources, "%s/firmware/src/core/*_q31.c", PM3R_TOP);
    snprintf(control, sizeof control, "%s/control.c", dir);
    FILE *c = fopen(control, "w");
    assert_non_null(c);
    fputs("float pm3r_control(float a, float b) { return a * b; }\n", c);
    fclose(c);
    const char *cpus[] = { "cortex-m0plus", "cortex-m3" };
    for (size_t k = 0; k < 2; ++k) {
        assert_int_equal(undefined_symbols(cpus[k], sources, dir, list), 0);
        assert_int_equal(foreign_symbols(list), 0);
        printf("    control case (%s), one float multiply, must show:\n", cpus[k]);
        assert_int_equal(undefined_symbols(cpus[k], control, dir, list), 0);
        assert_true(foreign_symbols(list) > 0); /* __aeabi_fmul */
    }
    char rm[600];
    snprintf(rm, sizeof rm, "rm -rf %s", dir);
    assert_int_equal(system(rm), 0);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_sincos),
               cmocka_unit_test(test_isqrt),
               cmocka_unit_test(test_recip),
               cmocka_unit_test(test_mul64_portable),
               cmocka_unit_test(test_round_and_narrow),
               cmocka_unit_test(test_recip_fixed),
               cmocka_unit_test(test_init_refuses_bad_params),
               cmocka_unit_test(test_home),
               cmocka_unit_test(test_pure_yaw),
               cmocka_unit_test(test_static_yaw_torque),
               cmocka_unit_test(test_pure_yaw_model_md_machine),
               cmocka_unit_test(test_parts_sum_to_total),
               cmocka_unit_test(test_null_wrench_is_zero_wrench),
               cmocka_unit_test(test_input_limits),
               cmocka_unit_test(test_guard_codes_in_order),
               cmocka_unit_test(test_overflow_is_reported),
               cmocka_unit_test(test_default_envelope_never_overflows),
               cmocka_unit_test(test_no_float_in_q31_core))
