/* test_drive_interp.c: the drive's interpolation between setpoints (pm3r_drive.h,
 * "Interpolation"; firmware/src/app/pm3r_interp_f32.c and its integer twin pm3r_interp_q31.c).
 *
 * Expected values:
 *  - the Hermite basis at s = 1/2, derived by hand below, on data that are exact in the wire's
 *    LSBs (so only the float evaluation is between the two);
 *  - a quintic trajectory, reproduced at interior points within the quantisation of its knots
 *    and the float evaluation (the bound is derived at interp_bound);
 *  - the reference's own trajectories (pm3r_ref_trajectory_sample) between 1 kHz knots;
 *  - the design rule that no quantity is made by differentiating a lower one: moving the
 *    position knots leaves the interpolated acceleration and jerk bit for bit alone. */
#define _POSIX_C_SOURCE 200809L /* mkdtemp */
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_interp.h"
#include "pm3r_ref.h"
#include "pm3r_wire.h"

static const int kFb[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI, PM3R_WIRE_FB_DDDPHI};

/* The interpolated value of quantity q, axis i, in double: the base knot's raw value (exact)
 * plus the float increment. */
static double value(const pm3r_drive_point *p, int q, int i)
{
    return ldexp((double)p->base[q][i], -kFb[q]) + (double)p->delta[q][i];
}

static double knot_value(const pm3r_drive_knot *k, int q, int i)
{
    return ldexp((double)k->raw[q][i], -kFb[q]);
}

static void set_knot(pm3r_drive_knot *k, uint32_t t_us, const double v[4][3])
{
    memset(k, 0, sizeof *k);
    k->t_us = t_us;
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_int_equal(fake_to_raw(v[q][i], kFb[q], &k->raw[q][i]), 0);
        }
    }
}

/* Knot data within the limits: exact in the wire's LSBs (multiples of small powers of two), for
 * the hand-derived basis; plain decimals; and a wider pair for the conversions. */
static const double kExactV0[4][3] = {{0.125, -0.0625, 0.25}, {2.0, -1.5, 0.75}, {64.0, -32.0, 16.0},
                                      {4096.0, -2048.0, 1024.0}};
static const double kExactV1[4][3] = {{0.1875, -0.03125, 0.2421875}, {2.5, -1.0, 0.5}, {96.0, 8.0, -24.0},
                                      {-1024.0, 512.0, 3072.0}};
static const double kPlainV0[4][3] = {{0.1, 0.2, -0.3}, {1.0, -2.0, 3.0}, {10.0, 20.0, -30.0}, {100.0, 0.0, -100.0}};
static const double kPlainV1[4][3] = {{0.11, 0.19, -0.29}, {1.1, -2.1, 2.9}, {11.0, 19.0, -31.0}, {90.0, 10.0, -90.0}};
static const double kWideV0[4][3] = {{0.3, -0.2, 0.1}, {3.0, -2.0, 1.0}, {30.0, -20.0, 10.0}, {300.0, -200.0, 100.0}};
static const double kWideV1[4][3] = {{0.31, -0.19, 0.11}, {3.1, -1.9, 1.1}, {31.0, -19.0, 11.0}, {310.0, -190.0, 110.0}};

/* The no-differentiation cases' knots: kPlain at 1 ms and 2 ms (k), and the same with knot 1's
 * positions moved by 1000 LSB and knot 0's rates by -77 LSB (m). */
static void moved_knots(pm3r_drive_knot k[2], pm3r_drive_knot m[2])
{
    set_knot(&k[0], 1000u, kPlainV0);
    set_knot(&k[1], 2000u, kPlainV1);
    m[0] = k[0];
    m[1] = k[1];
    for (int i = 0; i < 3; ++i) {
        m[1].raw[0][i] += 1000;
        m[0].raw[1][i] -= 77;
    }
}

/* Hand-derived Hermite basis at s = 1/2 (s = (t - t0)/h):
 *   quintic, value and two derivatives at both ends:
 *     H0 = 1 - 10 s^3 + 15 s^4 - 6 s^5            -> 1/2
 *     H1 = s - 6 s^3 + 8 s^4 - 3 s^5              -> 1/2 - 3/4 + 1/2 - 3/32 = 5/32
 *     H2 = (s^2 - 3 s^3 + 3 s^4 - s^5) / 2        -> (8 - 12 + 6 - 1)/64 = 1/64
 *     H3 = 10 s^3 - 15 s^4 + 6 s^5                -> 1/2
 *     H4 = -4 s^3 + 7 s^4 - 3 s^5                 -> (-16 + 14 - 3)/32 = -5/32
 *     H5 = (s^3 - 2 s^4 + s^5) / 2                -> (4 - 4 + 1)/64 = 1/64
 *     y = H0 y0 + H1 h y0' + H2 h^2 y0'' + H3 y1 + H4 h y1' + H5 h^2 y1''
 *   cubic, value and one derivative: G0 = 1 - 3 s^2 + 2 s^3 -> 1/2, G1 = s - 2 s^2 + s^3 ->
 *     1/8, G2 = 3 s^2 - 2 s^3 -> 1/2, G3 = s^3 - s^2 -> -1/8; their s-derivatives -3/2, -1/4,
 *     3/2, -1/4 (divided by h for d/dt). */
static void test_basis_at_midpoint(void **s)
{
    (void)s;
    const double (*v0)[3] = kExactV0, (*v1)[3] = kExactV1;
    pm3r_drive_knot k0, k1;
    set_knot(&k0, 5000u, v0);
    set_knot(&k1, 6000u, v1);
    pm3r_drive_segment seg;
    pm3r_drive_segment_setup_f32(&seg, &k0, &k1);
    pm3r_drive_point p;
    pm3r_drive_segment_eval_f32(&seg, 5500u, &p);
    const double h = 1e-3;
    for (int i = 0; i < 3; ++i) {
        const double phi = 0.5 * v0[0][i] + 5.0 / 32.0 * h * v0[1][i] + h * h / 64.0 * v0[2][i] +
                           0.5 * v1[0][i] - 5.0 / 32.0 * h * v1[1][i] + h * h / 64.0 * v1[2][i];
        const double dphi = 0.5 * v0[1][i] + 5.0 / 32.0 * h * v0[2][i] + h * h / 64.0 * v0[3][i] +
                            0.5 * v1[1][i] - 5.0 / 32.0 * h * v1[2][i] + h * h / 64.0 * v1[3][i];
        const double ddphi = 0.5 * v0[2][i] + h / 8.0 * v0[3][i] + 0.5 * v1[2][i] - h / 8.0 * v1[3][i];
        const double dddphi = (-1.5 * v0[2][i] + 1.5 * v1[2][i]) / h - 0.25 * v0[3][i] - 0.25 * v1[3][i];
        /* Float evaluation of increments of size |y1 - y0| + h|y'| + h^2|y''|: well within
         * 1e-6 of that scale (derivation at interp_bound). */
        const double scale_phi = fabs(v1[0][i] - v0[0][i]) + h * 3.0 + h * h * 100.0;
        const double scale_dphi = fabs(v1[1][i] - v0[1][i]) + h * 100.0 + h * h * 5000.0;
        const double scale_ddphi = fabs(v1[2][i] - v0[2][i]) + h * 5000.0;
        assert_true(fabs(value(&p, 0, i) - phi) <= 1e-6 * scale_phi);
        assert_true(fabs(value(&p, 1, i) - dphi) <= 1e-6 * scale_dphi);
        assert_true(fabs(value(&p, 2, i) - ddphi) <= 1e-6 * scale_ddphi);
        assert_true(fabs(value(&p, 3, i) - dddphi) <= 1e-6 * scale_ddphi / h);
    }
}

/* At the knots the point is the knot itself. */
static void test_exact_at_knots(void **s)
{
    (void)s;
    const double (*v0)[3] = kPlainV0, (*v1)[3] = kPlainV1;
    pm3r_drive_knot k0, k1;
    set_knot(&k0, 0xFFFFFE0Cu, v0); /* 500 us before the 32-bit wrap: t1 lies after it */
    set_knot(&k1, 0xFFFFFE0Cu + 1000u, v1);
    pm3r_drive_segment seg;
    pm3r_drive_segment_setup_f32(&seg, &k0, &k1);
    assert_int_equal(seg.h_us, 1000u);
    pm3r_drive_point p;
    pm3r_drive_segment_eval_f32(&seg, k0.t_us, &p);
    assert_memory_equal(p.base, k0.raw, sizeof p.base);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_true(p.delta[q][i] == 0.0f);
        }
    }
    pm3r_drive_segment_eval_f32(&seg, k1.t_us, &p);
    assert_memory_equal(p.base, k1.raw, sizeof p.base);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            assert_true(p.delta[q][i] == 0.0f);
        }
    }
    /* Just before t1 it is close to knot 1 (continuity across the wrap). */
    pm3r_drive_segment_eval_f32(&seg, k1.t_us - 1u, &p);
    for (int i = 0; i < 3; ++i) {
        assert_true(fabs(value(&p, 0, i) - knot_value(&k1, 0, i)) < 2e-5);
    }
}

/* The error bound of one interpolated quantity over a segment of h seconds: the interpolant is
 * linear in its six (or four) data, each quantised to half its LSB, with basis weights at most
 * 1 (H0, H3, G0, G2), 0.17 h (H1, H4: max |s - 6s^3 + 8s^4 - 3s^5| < 0.17 on [0, 1]), 0.02 h^2
 * (H2, H5) and 0.15 h (G1, G3); plus the float evaluation: the coefficients are sums of at most
 * 15 weighted terms of the increment scale, each rounded, so 64 ulps of that scale bound it. */
static double interp_bound(int q, double h, double increment_scale)
{
    const double half[4] = {ldexp(0.5, -kFb[0]), ldexp(0.5, -kFb[1]), ldexp(0.5, -kFb[2]),
                            ldexp(0.5, -kFb[3])};
    const double float_part = 64.0 * (double)FLT_EPSILON * increment_scale;
    if (q <= 1) {
        return 2.0 * half[q] + 2.0 * 0.17 * h * half[q + 1] + 2.0 * 0.02 * h * h * half[q + 2] + float_part;
    }
    if (q == 2) {
        return 2.0 * half[2] + 2.0 * 0.15 * h * half[3] + float_part;
    }
    /* The jerk, the derivative of the cubic: weights 1.5/h on the accelerations, 1 on the
     * jerks, so the accelerations' quantisation enters divided by h. */
    return 3.0 * half[2] / h + 2.0 * half[3] + float_part / h;
}

/* y(t) = sum_k c_k (t - tc)^k, quintic, and its derivatives by hand. */
static void quintic_at(const double c[6], double tc, double t, double out[4])
{
    const double x = t - tc;
    out[0] = c[0] + x * (c[1] + x * (c[2] + x * (c[3] + x * (c[4] + x * c[5]))));
    out[1] = c[1] + x * (2 * c[2] + x * (3 * c[3] + x * (4 * c[4] + x * 5 * c[5])));
    out[2] = 2 * c[2] + x * (6 * c[3] + x * (12 * c[4] + x * 20 * c[5]));
    out[3] = 6 * c[3] + x * (24 * c[4] + x * 60 * c[5]);
}

/* The error scale of quantity `base`, axis i, between data a and b over a segment of h s: the
 * increment of that quantity plus its next two derivatives' magnitudes weighted by h and h^2. */
static double data_scale(const double a[4][3], const double b[4][3], int base, int i, double h)
{
    double scale = fabs(b[base][i] - a[base][i]);
    for (int r = base + 1, pw = 1; r < 4 && r <= base + 2; ++r, ++pw) {
        scale += pow(h, pw) * fmax(fabs(a[r][i]), fabs(b[r][i]));
    }
    return scale;
}

static void knot_values(const pm3r_drive_knot *k, double v[4][3])
{
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            v[q][i] = knot_value(k, q, i);
        }
    }
}

/* One interpolation twin as the cases shared by both twins drive it: the float twin's is
 * kF32 below, the q31 twin's kQ31 further down. */
typedef union segment_any {
    pm3r_drive_segment f32;
#if PM3R_DRIVE_HAVE_Q31
    pm3r_drive_segment_q31 q31;
#endif
} segment_any;

typedef struct twin {
    const char *label; /* prefix of the printed lines */
    /* the quantity whose data scale the jerk's error: 3 for the float twin (the jerk is its own
     * cubic's value), 2 for the q31 twin (its jerk's terms come from the ddphi scale) */
    int jerk_base;
    void (*setup)(segment_any *seg, const pm3r_drive_knot *k0, const pm3r_drive_knot *k1);
    /* the point at t_us: quantity q, axis i in double */
    void (*eval)(const segment_any *seg, uint32_t t_us, double v[4][3]);
    /* the error bound of quantity q, axis i over a segment of h s, scale from data_scale */
    double (*bound)(const segment_any *seg, int q, int i, double h, double scale);
    /* the point at t_us as the twin stores it, quantity by quantity (three 4-byte values each):
     * the float point's increments, the q31 setpoint's fields */
    void (*stored)(const segment_any *seg, uint32_t t_us, unsigned char out[4][12]);
    /* where the quintic's 1 ms segment is evaluated: t0 + first_us, then every step_us */
    uint32_t quintic_first_us, quintic_step_us;
} twin;

static void f32_setup(segment_any *seg, const pm3r_drive_knot *k0, const pm3r_drive_knot *k1)
{
    pm3r_drive_segment_setup_f32(&seg->f32, k0, k1);
}

static void f32_eval(const segment_any *seg, uint32_t t_us, double v[4][3])
{
    pm3r_drive_point p;
    pm3r_drive_segment_eval_f32(&seg->f32, t_us, &p);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            v[q][i] = value(&p, q, i);
        }
    }
}

static double f32_bound(const segment_any *seg, int q, int i, double h, double scale)
{
    (void)seg;
    (void)i;
    return interp_bound(q, h, scale);
}

static void f32_stored(const segment_any *seg, uint32_t t_us, unsigned char out[4][12])
{
    pm3r_drive_point p;
    pm3r_drive_segment_eval_f32(&seg->f32, t_us, &p);
    _Static_assert(sizeof p.delta[0] == 12, "three floats a quantity");
    memcpy(out, p.delta, sizeof p.delta);
}

/* cmocka's initial state of the shared cases (not const: cmocka takes a void *). */
static twin kF32 = {.label = "", .jerk_base = 3, .setup = f32_setup, .eval = f32_eval,
                    .bound = f32_bound, .stored = f32_stored, .quintic_first_us = 100u,
                    .quintic_step_us = 100u};

/* One quintic per axis, centred at tc so that every term matters over the segment; the
 * magnitudes stay well inside the limits (phi < 0.5, dphi < 10, ddphi < 200, dddphi < 1e4).
 * Shared by the twins (the state is the twin). */
static void test_reproduces_quintic(void **state)
{
    const twin *tw = *state;
    const double c[3][6] = {{0.1, 1.5, -20.0, 300.0, -4.0e4, 3.0e6},
                            {-0.2, -0.8, 35.0, -900.0, 6.0e4, 2.0e6},
                            {0.05, 2.0, 5.0, 1200.0, -2.0e5, -5.0e6}};
    const double tc = 0.0025; /* s */
    const uint32_t t0 = 2000u, t1 = 3000u;
    double v0[4][3], v1[4][3], y[4];
    for (int i = 0; i < 3; ++i) {
        quintic_at(c[i], tc, 2e-3, y);
        for (int q = 0; q < 4; ++q) {
            v0[q][i] = y[q];
        }
        quintic_at(c[i], tc, 3e-3, y);
        for (int q = 0; q < 4; ++q) {
            v1[q][i] = y[q];
        }
    }
    pm3r_drive_knot k0, k1;
    set_knot(&k0, t0, v0);
    set_knot(&k1, t1, v1);
    segment_any seg;
    tw->setup(&seg, &k0, &k1);
    const double h = 1e-3;
    for (uint32_t t = t0 + tw->quintic_first_us; t < t1; t += tw->quintic_step_us) {
        double p[4][3];
        tw->eval(&seg, t, p);
        for (int i = 0; i < 3; ++i) {
            quintic_at(c[i], tc, (double)t * 1e-6, y);
            for (int q = 0; q < 4; ++q) {
                const double scale = data_scale(v0, v1, q == 3 ? tw->jerk_base : q, i, h);
                const double bound = tw->bound(&seg, q, i, h, scale);
                const double err = fabs(p[q][i] - y[q]);
                if (!(err <= bound)) {
                    fail_msg("t %u us, quantity %d, axis %d: error %.3g > bound %.3g", t, q, i, err, bound);
                }
            }
        }
    }
}

/* The reference's trajectories, as 1 kHz knots (quantised), interpolated at 100 us: within the
 * twin's bound plus the truncation error of each Hermite, which is negligible at h = 1 ms (the
 * cubic's, the largest: max|y^(6)| h^4 / 384, 2.4e-11 rad/s^2 for coning). Shared by the twins. */
static void test_matches_reference_trajectories(void **state)
{
    const twin *tw = *state;
    const char *names[] = {"coning", "yaw_sweep", "point_to_point", "random_sines"};
    for (size_t n = 0; n < sizeof names / sizeof names[0]; ++n) {
        pm3r_ref_trajectory *traj = NULL;
        char err[256];
        assert_int_equal(pm3r_ref_trajectory_new(names[n], &traj, err, sizeof err), 0);
        const double duration = pm3r_ref_trajectory_duration(traj);
        double worst[4] = {0, 0, 0, 0};
        pm3r_drive_knot k0, k1;
        for (uint32_t t_us = 0; (double)(t_us + 1000u) * 1e-6 <= duration; t_us += 1000u) {
            double v[4][3];
            if (t_us == 0u) {
                assert_int_equal(pm3r_ref_trajectory_sample(traj, 0.0, v[0], v[1], v[2], v[3]), 0);
                set_knot(&k0, 0u, v);
            } else {
                k0 = k1;
            }
            assert_int_equal(pm3r_ref_trajectory_sample(traj, (double)(t_us + 1000u) * 1e-6, v[0], v[1],
                                                        v[2], v[3]), 0);
            set_knot(&k1, t_us + 1000u, v);
            double kv0[4][3], kv1[4][3];
            knot_values(&k0, kv0);
            knot_values(&k1, kv1);
            segment_any seg;
            tw->setup(&seg, &k0, &k1);
            for (uint32_t t = t_us + 100u; t < t_us + 1000u; t += 100u) {
                double e[4][3];
                assert_int_equal(pm3r_ref_trajectory_sample(traj, (double)t * 1e-6, e[0], e[1], e[2], e[3]), 0);
                double p[4][3];
                tw->eval(&seg, t, p);
                for (int q = 0; q < 4; ++q) {
                    for (int i = 0; i < 3; ++i) {
                        const double scale = data_scale(kv0, kv1, q == 3 ? tw->jerk_base : q, i, 1e-3);
                        const double truncation = q == 3 ? 1e-5 : 1e-10;
                        const double bound = tw->bound(&seg, q, i, 1e-3, scale) + truncation;
                        const double error = fabs(p[q][i] - e[q][i]);
                        worst[q] = fmax(worst[q], error / bound);
                        if (!(error <= bound)) {
                            fail_msg("%s t %u us quantity %d axis %d: error %.3g > %.3g", names[n], t, q, i,
                                     error, bound);
                        }
                    }
                }
            }
        }
        print_message("%s%-15s worst error / bound: phi %.2f dphi %.2f ddphi %.2f dddphi %.2f\n", tw->label,
                      names[n], worst[0], worst[1], worst[2], worst[3]);
        pm3r_ref_trajectory_free(traj);
    }
}

/* The acceleration and jerk come from the acceleration and jerk samples only: moving the
 * positions and rates of the knots changes them not at all (shared by the twins). */
static void test_no_differentiation(void **state)
{
    const twin *tw = *state;
    pm3r_drive_knot k[2], m[2];
    moved_knots(k, m);
    segment_any a, b;
    tw->setup(&a, &k[0], &k[1]);
    tw->setup(&b, &m[0], &m[1]);
    for (uint32_t t = 1100u; t < 2000u; t += 100u) {
        unsigned char pa[4][12], pb[4][12];
        tw->stored(&a, t, pa);
        tw->stored(&b, t, pb);
        assert_memory_equal(pa[2], pb[2], sizeof pa[2]);
        assert_memory_equal(pa[3], pb[3], sizeof pa[3]);
        assert_memory_not_equal(pa[0], pb[0], sizeof pa[0]);
    }
}

/* The point handed to each core: the float core gets base * 2^-fb + delta rounded to float
 * (one float ulp of the value, plus one of the increment for the two roundings); the q31 core
 * the same value in its Q format within one LSB. */
static void test_point_conversions(void **s)
{
    (void)s;
    const double (*v0)[3] = kWideV0, (*v1)[3] = kWideV1;
    pm3r_drive_knot k0, k1;
    set_knot(&k0, 0u, v0);
    set_knot(&k1, 1000u, v1);
    pm3r_drive_segment seg;
    pm3r_drive_segment_setup_f32(&seg, &k0, &k1);
    pm3r_drive_point p;
    pm3r_drive_segment_eval_f32(&seg, 300u, &p);
    pm3r_setpoint_f32 sp;
    pm3r_drive_point_to_f32(&p, &sp);
    const float *out[4] = {sp.phi, sp.dphi, sp.ddphi, sp.dddphi};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            const double want = value(&p, q, i);
            const double ulp = ldexp(1.0, ilogb(want) - 23);
            assert_true(fabs((double)out[q][i] - want) <= ulp + fabs((double)p.delta[q][i]) * (double)FLT_EPSILON);
        }
    }
#if PM3R_DRIVE_HAVE_Q31
    pm3r_setpoint_q31 sq;
    pm3r_drive_point_to_q31(&p, &sq);
    const int32_t *qout[4] = {sq.phi, sq.dphi, sq.ddphi, sq.dddphi};
    const int qfb[4] = {PM3R_QF_ANGLE, PM3R_QF_RATE, PM3R_QF_ANGACC, PM3R_QF_ANGJERK};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            const double want = ldexp(value(&p, q, i), qfb[q]);
            assert_true(fabs((double)qout[q][i] - want) <= 1.0);
        }
    }
#endif
}

#if PM3R_DRIVE_HAVE_Q31
/* ---- The q31 twin (pm3r_interp_q31.c) ------------------------------------------------------
 * The same cases, judged in the q31 core's formats. Its own error, beside the knots'
 * quantisation (interp_bound's first terms): the one rounding into the core's format (half its
 * LSB); the coefficients' storage and the Horner products, at most 8 LSB of the segment's
 * block format (pm3r_drive.h: 2^(shift - F - 4), read off the segment, whose format it is);
 * and h = h_us 1e-6 s held to a relative 2e-9 (M 2^-51 and a 32-bit mantissa), which moves
 * the h-weighted terms by at most 4e-9 of the increment scale. */
static const int kQf[4] = {PM3R_QF_ANGLE, PM3R_QF_RATE, PM3R_QF_ANGACC, PM3R_QF_ANGJERK};

static double q31_value(const pm3r_setpoint_q31 *sp, int q, int i)
{
    const int32_t *v[4] = {sp->phi, sp->dphi, sp->ddphi, sp->dddphi};
    return ldexp((double)v[q][i], -kQf[q]);
}

/* The q31 evaluation's own error bound (above) for quantity q, axis i; h in s. The jerk is the
 * cubic's derivative, so its terms come from the ddphi scale divided by h. */
static double q31_part(const pm3r_drive_segment_q31 *seg, int q, int i, double h, double increment_scale)
{
    const double lsb = ldexp(1.0, (int)seg->shift[q][i] - kFb[q] - 4);
    const double own = 0.5 * ldexp(1.0, -kQf[q]) + 8.0 * lsb;
    return own + 4e-9 * (q == 3 ? increment_scale / h : increment_scale);
}

/* The knots' quantisation alone: interp_bound without its float part. */
static double quant_bound(int q, double h)
{
    return interp_bound(q, h, 0.0);
}

static void q31_setup(segment_any *seg, const pm3r_drive_knot *k0, const pm3r_drive_knot *k1)
{
    pm3r_drive_segment_setup_q31(&seg->q31, k0, k1);
}

static void q31_eval(const segment_any *seg, uint32_t t_us, double v[4][3])
{
    pm3r_setpoint_q31 p;
    pm3r_drive_segment_eval_q31(&seg->q31, t_us, &p);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            v[q][i] = q31_value(&p, q, i);
        }
    }
}

/* The knots' quantisation plus the q31 evaluation's own part. */
static double q31_bound(const segment_any *seg, int q, int i, double h, double scale)
{
    return quant_bound(q, h) + q31_part(&seg->q31, q, i, h, scale);
}

static void q31_stored(const segment_any *seg, uint32_t t_us, unsigned char out[4][12])
{
    pm3r_setpoint_q31 p;
    pm3r_drive_segment_eval_q31(&seg->q31, t_us, &p);
    _Static_assert(sizeof p.phi == 12, "three int32 a quantity");
    memcpy(out[0], p.phi, sizeof p.phi);
    memcpy(out[1], p.dphi, sizeof p.dphi);
    memcpy(out[2], p.ddphi, sizeof p.ddphi);
    memcpy(out[3], p.dddphi, sizeof p.dddphi);
}

static twin kQ31 = {.label = "q31 ", .jerk_base = 2, .setup = q31_setup, .eval = q31_eval,
                    .bound = q31_bound, .stored = q31_stored, .quintic_first_us = 1u,
                    .quintic_step_us = 37u};

static void test_q31_basis_at_midpoint(void **s)
{
    (void)s;
    const double (*v0)[3] = kExactV0, (*v1)[3] = kExactV1;
    pm3r_drive_knot k0, k1;
    set_knot(&k0, 5000u, v0);
    set_knot(&k1, 6000u, v1);
    pm3r_drive_segment_q31 seg;
    pm3r_drive_segment_setup_q31(&seg, &k0, &k1);
    pm3r_setpoint_q31 p;
    pm3r_drive_segment_eval_q31(&seg, 5500u, &p);
    const double h = 1e-3;
    for (int i = 0; i < 3; ++i) {
        /* The hand-derived basis of test_basis_at_midpoint. */
        const double want[4] = {
            0.5 * v0[0][i] + 5.0 / 32.0 * h * v0[1][i] + h * h / 64.0 * v0[2][i] + 0.5 * v1[0][i] -
                5.0 / 32.0 * h * v1[1][i] + h * h / 64.0 * v1[2][i],
            0.5 * v0[1][i] + 5.0 / 32.0 * h * v0[2][i] + h * h / 64.0 * v0[3][i] + 0.5 * v1[1][i] -
                5.0 / 32.0 * h * v1[2][i] + h * h / 64.0 * v1[3][i],
            0.5 * v0[2][i] + h / 8.0 * v0[3][i] + 0.5 * v1[2][i] - h / 8.0 * v1[3][i],
            (-1.5 * v0[2][i] + 1.5 * v1[2][i]) / h - 0.25 * v0[3][i] - 0.25 * v1[3][i]};
        const double scale[4] = {fabs(v1[0][i] - v0[0][i]) + h * 3.0 + h * h * 100.0,
                                 fabs(v1[1][i] - v0[1][i]) + h * 100.0 + h * h * 5000.0,
                                 fabs(v1[2][i] - v0[2][i]) + h * 5000.0,
                                 fabs(v1[2][i] - v0[2][i]) + h * 5000.0};
        for (int q = 0; q < 4; ++q) {
            const double err = fabs(q31_value(&p, q, i) - want[q]);
            const double bound = q31_part(&seg, q, i, h, scale[q]);
            if (!(err <= bound)) {
                fail_msg("quantity %d axis %d: error %.3g > bound %.3g", q, i, err, bound);
            }
        }
    }
}

/* At the knots: the knot rounded to the core's format, as pm3r_drive_knot_to_q31 gives it and
 * as the wire's value rounds to nearest (within half the core's LSB), across the 32-bit wrap. */
static void test_q31_exact_at_knots(void **s)
{
    (void)s;
    const double (*v0)[3] = kPlainV0, (*v1)[3] = kPlainV1;
    pm3r_drive_knot k0, k1;
    set_knot(&k0, 0xFFFFFE0Cu, v0);
    set_knot(&k1, 0xFFFFFE0Cu + 1000u, v1);
    pm3r_drive_segment_q31 seg;
    pm3r_drive_segment_setup_q31(&seg, &k0, &k1);
    assert_int_equal(seg.h_us, 1000u);
    const pm3r_drive_knot *ks[2] = {&k0, &k1};
    for (int e = 0; e < 2; ++e) {
        pm3r_setpoint_q31 p, k;
        pm3r_drive_segment_eval_q31(&seg, ks[e]->t_us, &p);
        pm3r_drive_knot_to_q31(ks[e], &k);
        assert_memory_equal(&p, &k, sizeof p);
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                assert_true(fabs(q31_value(&p, q, i) - knot_value(ks[e], q, i)) <= 0.5 * ldexp(1.0, -kQf[q]));
            }
        }
    }
    /* Just before t1 it is close to knot 1, and just after t0 close to knot 0. */
    pm3r_setpoint_q31 p;
    pm3r_drive_segment_eval_q31(&seg, k1.t_us - 1u, &p);
    for (int i = 0; i < 3; ++i) {
        assert_true(fabs(q31_value(&p, 0, i) - knot_value(&k1, 0, i)) < 2e-5);
    }
    pm3r_drive_segment_eval_q31(&seg, k0.t_us + 1u, &p);
    for (int i = 0; i < 3; ++i) {
        assert_true(fabs(q31_value(&p, 0, i) - knot_value(&k0, 0, i)) < 2e-5);
    }
}

/* The two twins on the same knots: the quantisation is common, so they agree within the float
 * evaluation's part of interp_bound plus the q31 part, at every microsecond of a segment. */
static void test_q31_matches_f32(void **s)
{
    (void)s;
    const double (*v0)[3] = kWideV0, (*v1)[3] = kWideV1;
    const uint32_t hs[3] = {1000u, 400u, 5000u};
    for (size_t n = 0; n < 3; ++n) {
        pm3r_drive_knot k0, k1;
        set_knot(&k0, 7u, v0);
        set_knot(&k1, 7u + hs[n], v1);
        pm3r_drive_segment seg;
        pm3r_drive_segment_q31 sq;
        pm3r_drive_segment_setup_f32(&seg, &k0, &k1);
        pm3r_drive_segment_setup_q31(&sq, &k0, &k1);
        const double h = (double)hs[n] * 1e-6;
        double worst = 0.0;
        for (uint32_t t = k0.t_us; t <= k1.t_us; ++t) {
            pm3r_drive_point pf;
            pm3r_setpoint_q31 pq;
            pm3r_drive_segment_eval_f32(&seg, t, &pf);
            pm3r_drive_segment_eval_q31(&sq, t, &pq);
            for (int q = 0; q < 4; ++q) {
                for (int i = 0; i < 3; ++i) {
                    const int base = q == 3 ? 2 : q;
                    double scale = fabs(v1[base][i] - v0[base][i]);
                    for (int r = base + 1, pw = 1; r < 4 && r <= base + 2; ++r, ++pw) {
                        scale += pow(h, pw) * fmax(fabs(v0[r][i]), fabs(v1[r][i]));
                    }
                    const double float_part = 64.0 * (double)FLT_EPSILON * scale / (q == 3 ? h : 1.0);
                    const double bound = float_part + q31_part(&sq, q, i, h, scale);
                    const double err = fabs(q31_value(&pq, q, i) - value(&pf, q, i));
                    worst = fmax(worst, err / bound);
                    if (!(err <= bound)) {
                        fail_msg("h %u us t %u: quantity %d axis %d: |q31 - f32| %.3g > %.3g", hs[n], t, q, i,
                                 err, bound);
                    }
                }
            }
        }
        print_message("q31 vs f32, h %u us: worst |difference| / bound %.2f\n", hs[n], worst);
    }
}

/* Exact Hermite interpolants in double (the basis of test_basis_at_midpoint at any s), for
 * data that are not exact at s = 1/2 or not a quintic. */
static void hermite_exact(const pm3r_drive_knot *k0, const pm3r_drive_knot *k1, double h, double s_,
                          double out[4][3])
{
    const double s2 = s_ * s_, s3 = s2 * s_, s4 = s3 * s_, s5 = s4 * s_;
    const double H[6] = {1 - 10 * s3 + 15 * s4 - 6 * s5, s_ - 6 * s3 + 8 * s4 - 3 * s5,
                         (s2 - 3 * s3 + 3 * s4 - s5) / 2, 10 * s3 - 15 * s4 + 6 * s5,
                         -4 * s3 + 7 * s4 - 3 * s5, (s3 - 2 * s4 + s5) / 2};
    const double G[4] = {1 - 3 * s2 + 2 * s3, s_ - 2 * s2 + s3, 3 * s2 - 2 * s3, s3 - s2};
    const double dG[4] = {-6 * s_ + 6 * s2, 1 - 4 * s_ + 3 * s2, 6 * s_ - 6 * s2, 3 * s2 - 2 * s_};
    for (int i = 0; i < 3; ++i) {
        for (int q = 0; q < 2; ++q) {
            out[q][i] = H[0] * knot_value(k0, q, i) + H[1] * h * knot_value(k0, q + 1, i) +
                        H[2] * h * h * knot_value(k0, q + 2, i) + H[3] * knot_value(k1, q, i) +
                        H[4] * h * knot_value(k1, q + 1, i) + H[5] * h * h * knot_value(k1, q + 2, i);
        }
        out[2][i] = G[0] * knot_value(k0, 2, i) + G[1] * h * knot_value(k0, 3, i) + G[2] * knot_value(k1, 2, i) +
                    G[3] * h * knot_value(k1, 3, i);
        out[3][i] = (dG[0] * knot_value(k0, 2, i) + dG[2] * knot_value(k1, 2, i)) / h +
                    dG[1] * knot_value(k0, 3, i) + dG[3] * knot_value(k1, 3, i);
    }
}

/* Range ends: knots at the ends of the wire's ranges (raw +-(2^31 - 1) in every quantity, signs
 * alternating so that each Hermite term is at its largest), and steps from 1 us to 2^24 us
 * (beyond the longest watchdog); each point against the exact interpolant of those knots
 * (hermite_exact) within the q31 part, the knots being exact. Where the exact value leaves the
 * core's format, the output must sit on the rail of its sign (below). */
static void test_q31_range_ends(void **s)
{
    (void)s;
    const uint32_t hs[] = {1u, 3u, 100u, 1000u, 65536u, 1000000u, 16777215u};
    for (int sign = 0; sign < 2; ++sign) {
        pm3r_drive_knot k0, k1;
        memset(&k0, 0, sizeof k0);
        memset(&k1, 0, sizeof k1);
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                const int up = ((q + i + sign) % 2) == 0;
                k0.raw[q][i] = up ? INT32_MAX : -INT32_MAX;
                k1.raw[q][i] = up ? -INT32_MAX : INT32_MAX;
            }
        }
        for (size_t n = 0; n < sizeof hs / sizeof hs[0]; ++n) {
            k0.t_us = 123u;
            k1.t_us = 123u + hs[n];
            pm3r_drive_segment_q31 seg;
            pm3r_drive_segment_setup_q31(&seg, &k0, &k1);
            const double h = (double)hs[n] * 1e-6;
            const uint32_t dts[] = {1u, hs[n] / 3u, hs[n] / 2u, hs[n] - 1u};
            for (size_t m = 0; m < sizeof dts / sizeof dts[0]; ++m) {
                if (dts[m] == 0u || dts[m] >= hs[n]) {
                    continue;
                }
                pm3r_setpoint_q31 p;
                pm3r_drive_segment_eval_q31(&seg, k0.t_us + dts[m], &p);
                double e[4][3];
                hermite_exact(&k0, &k1, h, (double)dts[m] / (double)hs[n], e);
                const int32_t *out[4] = {p.phi, p.dphi, p.ddphi, p.dddphi};
                for (int q = 0; q < 4; ++q) {
                    for (int i = 0; i < 3; ++i) {
                        const int base = q == 3 ? 2 : q;
                        double scale = 2.0 * knot_value(&k0, base, i) * (knot_value(&k0, base, i) < 0 ? -1 : 1);
                        for (int r = base + 1, pw = 1; r < 4 && r <= base + 2; ++r, ++pw) {
                            scale += pow(h, pw) * fabs(knot_value(&k0, r, i));
                        }
                        const double limit = ldexp(1.0, 31 - kQf[q]);
                        if (fabs(e[q][i]) >= limit) {
                            assert_int_equal(out[q][i], e[q][i] > 0 ? INT32_MAX : INT32_MIN);
                            continue;
                        }
                        /* Where the exact value lies near the rail, rounding may reach it. */
                        const double bound = q31_part(&seg, q, i, h, scale) + 1e-12 * fabs(e[q][i]);
                        const double err = fabs(q31_value(&p, q, i) - e[q][i]);
                        if (!(err <= bound) && !(fabs(e[q][i]) + bound >= limit)) {
                            fail_msg("h %u us dt %u: quantity %d axis %d: error %.3g > %.3g (value %.6g)", hs[n],
                                     dts[m], q, i, err, bound, e[q][i]);
                        }
                    }
                }
            }
        }
    }
}

/* Saturation: a segment of 2^31 us whose rates turn from +16 to -16 rad/s takes phi to about
 * 5 h = 10,737 rad at its midpoint (5/32 h y0' - 5/32 h y1', hand-derived from the basis),
 * far beyond Q2.29's 4 rad: phi must be INT32_MAX on that axis and INT32_MIN on the mirrored
 * one, not wrapped, so that the core refuses it; dphi there is 0 exactly (the rates' mean)
 * and stays in range. A segment longer than 2^32 us cannot be formed (uint32 times). */
static void test_q31_saturation(void **s)
{
    (void)s;
    pm3r_drive_knot k0, k1;
    memset(&k0, 0, sizeof k0);
    memset(&k1, 0, sizeof k1);
    k0.t_us = 0u;
    k1.t_us = 0x80000000u;
    const int32_t rate = INT32_MAX; /* 16 rad/s in 2^-27 */
    k0.raw[PM3R_DRIVE_DPHI][0] = rate;
    k1.raw[PM3R_DRIVE_DPHI][0] = -rate;
    k0.raw[PM3R_DRIVE_DPHI][1] = -rate;
    k1.raw[PM3R_DRIVE_DPHI][1] = rate;
    pm3r_drive_segment_q31 seg;
    pm3r_drive_segment_setup_q31(&seg, &k0, &k1);
    pm3r_setpoint_q31 p;
    pm3r_drive_segment_eval_q31(&seg, 0x40000000u, &p);
    assert_int_equal(p.phi[0], INT32_MAX);
    assert_int_equal(p.phi[1], INT32_MIN);
    assert_int_equal(p.phi[2], 0);
    for (int i = 0; i < 3; ++i) {
        assert_true(fabs(q31_value(&p, 1, i)) <= 1e-6);
        assert_int_equal(p.ddphi[i], 0);
        assert_int_equal(p.dddphi[i], 0);
    }
    /* Near the knots the same segment is back in range, 16e-6 rad after 1 us, within its own
     * (coarse: the block format holds 10^5 rad) resolution. */
    pm3r_drive_segment_eval_q31(&seg, 1u, &p);
    const double h = 2147.483648, scale = 2.0 * 16.0 * h;
    assert_true(fabs(q31_value(&p, 0, 0) - 16e-6) <= q31_part(&seg, 0, 0, h, scale));
    assert_true(fabs(q31_value(&p, 0, 1) + 16e-6) <= q31_part(&seg, 0, 1, h, scale));
    assert_true(q31_part(&seg, 0, 0, h, scale) < 0.01);
}

/* The closed loop's step past the newest knot (pm3r_drive_knot_extrapolate_f32 and its q31 twin):
 * against the knot's Taylor series in double from the knot's exact values, for steps from 0 to
 * 5 ms (half the longest cycle) and beyond (2^24 us), on ordinary knots and on knots at the
 * wire's ends. phi + v dt + a dt^2/2 + j dt^3/6, dphi + a dt + j dt^2/2, ddphi + j dt, dddphi.
 * q31: half the core's LSB (its one rounding) plus the three terms' roundings into the
 * quantity's wide unit (1/16 of the wire's LSB, half of it each) plus 1e-9 of the increment's
 * terms (dt as a 32-bit mantissa of dt_us 1e-6, relative 2e-9, a third of it per power on
 * average, and dt^3 / 6's division); beyond the core's format: the rail of the sign. Float:
 * 8 float epsilons of the terms' sizes plus the knot's value's own float rounding (the point
 * keeps the knot's raw value apart: value() is exact there). At dt 0 both are the knot. */
static void test_knot_extrapolate(void **s)
{
    (void)s;
    const double v[2][4][3] = {{{0.3, -0.2, 0.1}, {3.0, -2.0, 1.0}, {30.0, -20.0, 10.0}, {300.0, -200.0, 100.0}},
                               {{-0.05, 0.0, 0.9}, {-0.7, 0.0, 0.2}, {5.0, 0.0, -250.0}, {-9000.0, 0.0, 16000.0}}};
    const uint32_t dts[7] = {0u, 1u, 50u, 333u, 500u, 5000u, 16777215u};
    pm3r_drive_knot knots[3];
    set_knot(&knots[0], 123u, v[0]);
    set_knot(&knots[1], 0xFFFFFF00u, v[1]);
    /* The wire's ends, signs alternating so that the terms add up. */
    memset(&knots[2], 0, sizeof knots[2]);
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            knots[2].raw[q][i] = ((q + i) % 2 == 0) ? INT32_MAX : -INT32_MAX;
        }
    }
    double worst_f = 0.0, worst_q = 0.0;
    for (int n = 0; n < 3; ++n) {
        const pm3r_drive_knot *k = &knots[n];
        for (size_t m = 0; m < sizeof dts / sizeof dts[0]; ++m) {
            const double dt = (double)dts[m] * 1e-6;
            pm3r_drive_point pf;
            pm3r_drive_knot_extrapolate_f32(k, (float)dts[m] * 1e-6f, &pf);
            pm3r_setpoint_q31 pq;
            pm3r_drive_knot_extrapolate_q31(k, dts[m], &pq);
            for (int i = 0; i < 3; ++i) {
                const double y[4] = {knot_value(k, 0, i), knot_value(k, 1, i), knot_value(k, 2, i),
                                     knot_value(k, 3, i)};
                double want[4], terms[4];
                want[0] = y[0] + y[1] * dt + y[2] * dt * dt / 2.0 + y[3] * dt * dt * dt / 6.0;
                terms[0] = fabs(y[1] * dt) + fabs(y[2] * dt * dt / 2.0) + fabs(y[3] * dt * dt * dt / 6.0);
                want[1] = y[1] + y[2] * dt + y[3] * dt * dt / 2.0;
                terms[1] = fabs(y[2] * dt) + fabs(y[3] * dt * dt / 2.0);
                want[2] = y[2] + y[3] * dt;
                terms[2] = fabs(y[3] * dt);
                want[3] = y[3];
                terms[3] = 0.0;
                for (int q = 0; q < 4; ++q) {
                    if (dts[m] <= 5000u) {
                        const double fb = 8.0 * (double)FLT_EPSILON * terms[q];
                        const double ferr = fabs(value(&pf, q, i) - want[q]);
                        worst_f = fb > 0.0 ? fmax(worst_f, ferr / fb) : worst_f;
                        if (!(ferr <= fb)) {
                            fail_msg("f32 knot %d dt %u us q %d axis %d: error %.3g > %.3g", n, dts[m], q, i, ferr, fb);
                        }
                    }
                    const int32_t *raw[4] = {pq.phi, pq.dphi, pq.ddphi, pq.dddphi};
                    if (fabs(want[q]) >= ldexp(1.0, 31 - kQf[q])) {
                        assert_int_equal(raw[q][i], want[q] > 0.0 ? INT32_MAX : INT32_MIN);
                        continue;
                    }
                    const double got = q31_value(&pq, q, i);
                    const double qb = 0.5 * ldexp(1.0, -kQf[q]) + 1.5 * ldexp(1.0, -kFb[q] - 4) + 1e-9 * terms[q];
                    const double qerr = fabs(got - want[q]);
                    worst_q = fmax(worst_q, qerr / qb);
                    if (!(qerr <= qb)) {
                        fail_msg("q31 knot %d dt %u us q %d axis %d: error %.3g > %.3g", n, dts[m], q, i, qerr, qb);
                    }
                }
            }
            if (dts[m] == 0u) {
                for (int q = 0; q < 4; ++q) {
                    for (int i = 0; i < 3; ++i) {
                        assert_int_equal(pf.base[q][i], k->raw[q][i]);
                        assert_true(pf.delta[q][i] == 0.0f);
                    }
                }
                pm3r_setpoint_q31 at;
                pm3r_drive_knot_to_q31(k, &at);
                assert_memory_equal(&at, &pq, sizeof at);
            }
        }
    }
    print_message("knot extrapolation, worst error / bound: f32 %.2f q31 %.2f\n", worst_f, worst_q);
}

/* No float in the q31 interpolation: pm3r_interp_q31.c built for the M0+ and the M3 with soft
 * float refers to no soft-float routine (the method of test_core_q31.c's no-float test: the
 * object's undefined symbols against the integer helpers' list; a float there would also be a
 * compile error, the file poisons the identifiers). The control, a float multiply, must show. */
static void test_q31_no_float(void **s)
{
    (void)s;
    if (system("arm-none-eabi-gcc --version > /dev/null 2>&1") != 0) {
        skip();
    }
    char dir[] = "/tmp/pm3r_interp_nofloat_XXXXXX";
    assert_non_null(mkdtemp(dir));
    const char *cpus[] = {"cortex-m0plus", "cortex-m3"};
    const char *allowed = "^(__aeabi_(lmul|llsl|llsr|lasr|uidiv|uidivmod|idiv|idivmod|uldivmod|ldivmod)|"
                          "__clz[sd]i2|memcpy|memset|memmove|pm3r_.*)$";
    for (size_t k = 0; k < 2; ++k) {
        for (int control = 0; control < 2; ++control) {
            char src[600], cmd[4096];
            if (control) {
                snprintf(src, sizeof src, "%s/control.c", dir);
                FILE *f = fopen(src, "w");
                assert_non_null(f);
                fputs("float pm3r_control(float a, float b) { return a * b; }\n", f);
                fclose(f);
            } else {
                snprintf(src, sizeof src, "%s/firmware/src/app/pm3r_interp_q31.c", PM3R_TOP);
            }
            snprintf(cmd, sizeof cmd,
                     "arm-none-eabi-gcc -mcpu=%s -mthumb -mfloat-abi=soft -Os -std=c11 -DPM3R_DRIVE_HAVE_Q31=1 "
                     "-I%s/firmware/include -I%s/firmware/src/app -c %s -o %s/obj.o && "
                     "arm-none-eabi-nm -u %s/obj.o | awk '{print $2}' > %s/undef.txt && "
                     "! grep -Ev '%s' %s/undef.txt",
                     cpus[k], PM3R_TOP, PM3R_TOP, src, dir, dir, dir, allowed, dir);
            const int rc = system(cmd);
            if (control) {
                assert_int_not_equal(rc, 0); /* __aeabi_fmul listed */
            } else {
                assert_int_equal(rc, 0);
            }
        }
    }
    char rm[600];
    snprintf(rm, sizeof rm, "rm -rf %s", dir);
    assert_int_equal(system(rm), 0);
}

#endif

/* A case shared by the twins, named as it was when each twin had its own: the state is the
 * twin it runs on. */
#define TWIN_CASE(name, f, tw) {#name, f, NULL, NULL, &(tw)}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_basis_at_midpoint),
        cmocka_unit_test(test_exact_at_knots),
        TWIN_CASE(test_reproduces_quintic, test_reproduces_quintic, kF32),
        TWIN_CASE(test_no_differentiation, test_no_differentiation, kF32),
        TWIN_CASE(test_matches_reference_trajectories, test_matches_reference_trajectories, kF32),
        cmocka_unit_test(test_point_conversions),
#if PM3R_DRIVE_HAVE_Q31
        cmocka_unit_test(test_q31_basis_at_midpoint),
        cmocka_unit_test(test_q31_exact_at_knots),
        TWIN_CASE(test_q31_reproduces_quintic, test_reproduces_quintic, kQ31),
        TWIN_CASE(test_q31_no_differentiation, test_no_differentiation, kQ31),
        TWIN_CASE(test_q31_matches_reference_trajectories, test_matches_reference_trajectories, kQ31),
        cmocka_unit_test(test_q31_matches_f32),
        cmocka_unit_test(test_q31_range_ends),
        cmocka_unit_test(test_q31_saturation),
        cmocka_unit_test(test_knot_extrapolate),
        cmocka_unit_test(test_q31_no_float),
#endif
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
