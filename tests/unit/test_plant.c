/* test_plant.c: pm3r-plant's core (host/include/pm3r_plant.h) without a socket: the integrator's
 * order and its invariants (kinetic energy without forces; energy balance with gravity, torque
 * and friction), the encoder model, the frames, the lockstep and real-time bookkeeping, the
 * torque limit and the faults. Expected values come from the reference (inverse dynamics,
 * kinematics, energies), from invariants, or from hand-derived cases. Every physics test runs
 * on the default machine and on host/params/asymmetric.json (tilted screw axes, unequal
 * chains, leads and friction, a full platform inertia, gravity off -z). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r_plant.h"
#include "pm3r_ref.h"
#include "test_main.h"

#define MACHINE PM3R_TOP "/host/params/default.json"
#define ASYMMETRIC PM3R_TOP "/host/params/asymmetric.json"
#define TWO_PI 6.283185307179586476925286766559

static char err[512];

/* ---- machines ---- */

static void load_default(pm3r_ref_params *p)
{
    const int rc = pm3r_ref_params_load(MACHINE, p, err, sizeof err);
    if (rc != 0) {
        fail_msg("%s: %s", MACHINE, err);
    }
}

/* host/params/asymmetric.json: tilted screw axes, unequal chains, leads and friction, a full
 * platform inertia, gravity off -z. */
static void load_asymmetric(pm3r_ref_params *p)
{
    const int rc = pm3r_ref_params_load(ASYMMETRIC, p, err, sizeof err);
    if (rc != 0) {
        fail_msg("%s: %s", ASYMMETRIC, err);
    }
}

typedef void (*loader)(pm3r_ref_params *);
static const loader machines[2] = {load_default, load_asymmetric};
static const char *const machine_names[2] = {"default", "asymmetric"};

static void no_gravity(pm3r_ref_params *p)
{
    p->gravity[0] = p->gravity[1] = p->gravity[2] = 0.0;
}

static void init_plant(pm3r_plant *plant, const pm3r_ref_params *p, const pm3r_plant_config *c)
{
    const int rc = pm3r_plant_init(plant, p, c, err, sizeof err);
    if (rc != 0) {
        fail_msg("pm3r_plant_init: %d %s", rc, err);
    }
}

/* Machine m, its gravity off unless `gravity`. */
static pm3r_ref_params machine(int m, int gravity)
{
    pm3r_ref_params p;
    machines[m](&p);
    if (!gravity) {
        no_gravity(&p);
    }
    return p;
}

/* The default config on p (friction on) but for friction and cycles of cycle_s seconds (0: the
 * default's), in a free motion: a tilted start, rates about every axis (scale 1: a few tenths
 * of a rad/s). */
static pm3r_plant_config moving(const pm3r_ref_params *p, int friction, double cycle_s, double scale)
{
    pm3r_plant_config c;
    pm3r_plant_config_default(p, &c);
    c.friction = friction;
    if (cycle_s > 0.0) {
        c.cycle_s = cycle_s;
    }
    const double phi0[3] = {0.03, -0.02, 0.05}, dphi0[3] = {0.4, -0.3, 0.6}; /* rad, rad/s */
    for (int i = 0; i < 3; ++i) {
        c.phi0[i] = phi0[i];
        c.dphi0[i] = dphi0[i] * scale;
    }
    return c;
}

/* The reference at a logged row's phi, dphi and ddphi (no wrench). */
static pm3r_ref_output at_row(const pm3r_ref_params *p, const pm3r_plant_row *row)
{
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    memcpy(in.phi, row->phi, sizeof in.phi);
    memcpy(in.dphi, row->dphi, sizeof in.dphi);
    memcpy(in.ddphi, row->ddphi, sizeof in.ddphi);
    pm3r_ref_output out;
    assert_int_equal(pm3r_ref_evaluate(p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
    return out;
}

static void run(pm3r_plant *plant, const double tau[3], int cycles, pm3r_plant_row *rows)
{
    for (int k = 0; k < cycles; ++k) {
        const int rc = pm3r_plant_step(plant, tau, rows != NULL ? &rows[k] : NULL, err, sizeof err);
        if (rc != 0) {
            fail_msg("cycle %d: %d %s", k, rc, err);
        }
    }
}

static double phi_error(const pm3r_plant *a, const pm3r_plant *b)
{
    double e = 0.0;
    for (int k = 0; k < 3; ++k) {
        e = fmax(e, fabs(a->phi[k] - b->phi[k]));
    }
    return e;
}

/* ---- integrator ---- */

/* Classical RK4 is of order 4: on a smooth free motion, halving the step divides the error at a
 * fixed time by about 2^4 = 16. The reference is the same motion at 1/64 of the coarsest step
 * (its own error ~ 1e-7 of the coarsest's, negligible). Large cycles so that the truncation
 * error is far above rounding. */
static void test_rk4_is_fourth_order(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 0);
        const double zero[3] = {0, 0, 0};
        pm3r_plant fine, coarse[3];
        pm3r_plant_config c = moving(&p, 0, 0.05, 1.0);
        c.substeps = 64;
        init_plant(&fine, &p, &c);
        run(&fine, zero, 10, NULL); /* 0.5 s */
        double e[3];
        for (int n = 0; n < 3; ++n) {
            c.substeps = 1 << n;
            init_plant(&coarse[n], &p, &c);
            run(&coarse[n], zero, 10, NULL);
            e[n] = phi_error(&coarse[n], &fine);
        }
        for (int n = 0; n < 2; ++n) {
            const double ratio = e[n] / e[n + 1];
            printf("  %s: error %.3e -> %.3e, ratio %.2f\n", machine_names[m], e[n], e[n + 1], ratio);
            assert_true(e[n + 1] > 1e-13); /* above rounding: the ratio means something */
            assert_true(ratio > 12.0 && ratio < 20.0);
        }
    }
}

/* No gravity, torque or friction: the kinetic energy (the reference's, at the integrated
 * states) is conserved to 1e-9 relative over 2 s at the default cycle and sub-steps. */
static void test_free_motion_conserves_kinetic_energy(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 0);
        const pm3r_plant_config c = moving(&p, 0, 1e-3, 0.3); /* 2 s inside the strokes */
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        static pm3r_plant_row rows[2001];
        const double zero[3] = {0, 0, 0};
        run(&plant, zero, 2001, rows);
        const double k0 = rows[0].kinetic_energy;
        assert_true(k0 > 1e-3);
        double worst = 0.0;
        for (int k = 1; k < 2001; ++k) {
            worst = fmax(worst, fabs(rows[k].kinetic_energy - k0) / k0);
        }
        printf("  %s: K0 = %.6g J, max |dK|/K0 over 2 s = %.3e\n", machine_names[m], k0, worst);
        assert_true(worst < 1e-9);
        /* It did move: through a tenth of a radian or more. */
        assert_true(fabs(rows[2000].phi[2] - rows[0].phi[2]) > 0.1);
    }
}

/* Gravity, a constant torque and friction: K + U changes by the work of the applied torques
 * plus the friction work, both the plant's own integrals (same RK4) and, independently, the
 * test's Simpson quadrature of the logged power tau_i omega_i; friction only takes energy. */
static void test_energy_balance_with_gravity_and_friction(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        pm3r_plant_config c = moving(&p, 1, 1e-3, 1.0);
        /* 125 us steps: the residual is RK4's (1.1e-9 J at 250 us, /16 per halving), here
         * ~6e-11 J; at the default 25 us it is below rounding. */
        c.substeps = 8;
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        enum { N = 1000 };
        static pm3r_plant_row rows[N + 1];
        const double tau[3] = {0.02, -0.015, 0.01};
        run(&plant, tau, N + 1, rows);
        /* The plant's integrals over the first N cycles: redo them to stop at row N. */
        pm3r_plant again;
        init_plant(&again, &p, &c);
        run(&again, tau, N, NULL);
        const double e0 = rows[0].kinetic_energy + rows[0].potential_energy;
        const double e1 = rows[N].kinetic_energy + rows[N].potential_energy;
        double w_tau = 0.0, w_fric = 0.0, q_tau = 0.0, q_fric = 0.0;
        for (int i = 0; i < 3; ++i) {
            w_tau += again.work_tau[i];
            w_fric += again.work_friction[i];
        }
        for (int k = 0; k <= N; ++k) {
            const double wgt = (k == 0 || k == N) ? 1.0 : (k % 2 ? 4.0 : 2.0);
            for (int i = 0; i < 3; ++i) {
                q_tau += wgt * rows[k].tau[i] * rows[k].omega[i];
                q_fric += wgt * rows[k].tau_friction[i] * rows[k].omega[i];
            }
        }
        q_tau *= c.cycle_s / 3.0;
        q_fric *= c.cycle_s / 3.0;
        const double scale = fabs(w_tau) + fabs(w_fric) + rows[0].kinetic_energy;
        printf("  %s: dE - W = %.3e J; dE = %.9g J, W_tau = %.9g, W_friction = %.9g (Simpson %.9g, %.9g)\n", machine_names[m],
               e1 - e0 - (w_tau + w_fric), e1 - e0, w_tau, w_fric, q_tau, q_fric);
        assert_true(w_fric < -1e-3);                     /* friction took a noticeable energy */
        assert_true(fabs(e1 - e0 - (w_tau + w_fric)) < 1e-9 * scale);
        assert_true(fabs(w_fric - q_fric) < 1e-6 * scale);
        assert_true(fabs(w_tau - q_tau) < 1e-6 * scale);
        for (int i = 0; i < 3; ++i) {
            assert_true(again.work_friction[i] <= 0.0);
        }
    }
}

/* Gravity only: K + U is conserved over 0.5 s (1e-9 of the kinetic energy). */
static void test_gravity_conserves_total_energy(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        const pm3r_plant_config c = moving(&p, 0, 1e-3, 1.0);
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        static pm3r_plant_row rows[501];
        const double zero[3] = {0, 0, 0};
        run(&plant, zero, 501, rows);
        const double e0 = rows[0].kinetic_energy + rows[0].potential_energy;
        double worst = 0.0, dk = 0.0;
        for (int k = 1; k <= 500; ++k) {
            worst = fmax(worst, fabs(rows[k].kinetic_energy + rows[k].potential_energy - e0));
            dk = fmax(dk, fabs(rows[k].kinetic_energy - rows[0].kinetic_energy));
        }
        printf("  %s: max |d(K+U)| = %.3e J, K changed by up to %.3e J\n", machine_names[m], worst, dk);
        assert_true(dk > 1e-5);                          /* gravity did work */
        assert_true(worst < 1e-9 * rows[0].kinetic_energy);
    }
}

/* The row at t is the state at the cycle's start with ddphi from the torque held over it: the
 * reference's inverse dynamics at (phi, dphi, ddphi) gives back the applied torque plus the
 * friction torque acting on the shaft (tau_model = tau + tau_friction). */
static void test_row_matches_the_inverse_dynamics(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        const pm3r_plant_config c = moving(&p, 1, 0.0, 1.0);
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        const double tau[3] = {0.3, -0.2, 0.1};
        pm3r_plant_row rows[50];
        run(&plant, tau, 50, rows);
        for (int k = 0; k < 50; k += 7) {
            const pm3r_ref_output out = at_row(&p, &rows[k]);
            double fr[3];
            assert_int_equal(pm3r_ref_friction(&p, out.dtheta, fr), 0);
            for (int i = 0; i < 3; ++i) {
                assert_true(fabs(out.tau[i] - (rows[k].tau[i] + rows[k].tau_friction[i])) < 1e-9);
                assert_true(fabs(rows[k].tau_friction[i] - fr[i]) < 1e-12);
                assert_true(fabs(rows[k].theta[i] - out.theta[i]) < 1e-12);
                assert_true(fabs(rows[k].omega[i] - out.dtheta[i]) < 1e-12);
            }
            assert_true(fabs(rows[k].t - k * c.cycle_s) < 1e-15);
        }
    }
}

/* ---- settings ---- */

static void test_init_refuses_bad_settings(void **s)
{
    (void)s;
    pm3r_ref_params p;
    load_default(&p);
    pm3r_plant plant;
    pm3r_plant_config c;
    pm3r_plant_config_default(&p, &c);
    c.cycle_s = 5e-6;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "cycle"));
    pm3r_plant_config_default(&p, &c);
    c.substeps = 0;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "substeps"));
    pm3r_plant_config_default(&p, &c);
    c.encoder_cpr = 1;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    /* 2^30 counts/rev over a 24-revolution stroke (0.12 m at 5 mm) does not fit 32 bits. */
    pm3r_plant_config_default(&p, &c);
    c.encoder_cpr = 1L << 30;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "32-bit"));
    pm3r_plant_config_default(&p, &c);
    c.torque_limit[1] = 0.0;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "motor 2"));
    pm3r_plant_config_default(&p, &c);
    c.jam_at[2] = -1.0;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_ARG);
    pm3r_plant_config_default(&p, &c);
    c.phi0[0] = nan("");
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_NOT_FINITE);
    /* A start with slider 3 below its stroke (q_3 = -0.0114 m by pm3r-ref pose). */
    pm3r_plant_config_default(&p, &c);
    c.phi0[0] = 0.45;
    c.phi0[1] = 0.45;
    assert_int_equal(pm3r_plant_init(&plant, &p, &c, err, sizeof err), PM3R_REF_ERR_STROKE);
    assert_non_null(strstr(err, "start state: slider 3 at q = -0.0114"));
}

/* ---- encoders ---- */

static void test_quantise_to_nearest_count(void **s)
{
    (void)s;
    int32_t n = 99;
    /* 4 counts/rev: a count is a quarter turn, pi/2. */
    assert_int_equal(pm3r_plant_quantise(TWO_PI / 4.0, 4, &n), 0);
    assert_int_equal(n, 1);
    assert_int_equal(pm3r_plant_quantise(0.49 * TWO_PI / 4.0, 4, &n), 0);
    assert_int_equal(n, 0);
    assert_int_equal(pm3r_plant_quantise(0.51 * TWO_PI / 4.0, 4, &n), 0);
    assert_int_equal(n, 1);
    assert_int_equal(pm3r_plant_quantise(-0.49 * TWO_PI / 4.0, 4, &n), 0);
    assert_int_equal(n, 0);
    assert_int_equal(pm3r_plant_quantise(-0.51 * TWO_PI / 4.0, 4, &n), 0);
    assert_int_equal(n, -1);
    /* Halves away from zero: pi/4 is exactly half a count at 4 counts/rev. */
    assert_int_equal(pm3r_plant_quantise(TWO_PI / 8.0, 4, &n), 0);
    assert_int_equal(n, 1);
    assert_int_equal(pm3r_plant_quantise(-TWO_PI / 8.0, 4, &n), 0);
    assert_int_equal(n, -1);
    assert_int_equal(pm3r_plant_quantise(-1.5 * TWO_PI, 4, &n), 0);
    assert_int_equal(n, -6);
    /* 2^20 counts/rev: 3.3 turns is 3460300.8 counts -> 3460301; -3.3 -> -3460301. */
    assert_int_equal(pm3r_plant_quantise(3.3 * TWO_PI, 1L << 20, &n), 0);
    assert_int_equal(n, 3460301);
    assert_int_equal(pm3r_plant_quantise(-3.3 * TWO_PI, 1L << 20, &n), 0);
    assert_int_equal(n, -3460301);
    /* The resolution: within half a count of theta. */
    for (int k = -1000; k <= 1000; ++k) {
        const double theta = 0.0123456789 * k;
        assert_int_equal(pm3r_plant_quantise(theta, 1L << 20, &n), 0);
        assert_true(fabs(n * TWO_PI / (1 << 20) - theta) <= 0.5 * TWO_PI / (1 << 20) * (1 + 1e-9));
    }
    /* The ends of the 32-bit count at 2^30 counts/rev: -2 turns is -2^31 (fits), +2 turns is
     * 2^31 (does not); not finite and a bad cpr are refused; n is then unchanged. */
    assert_int_equal(pm3r_plant_quantise(-2.0 * TWO_PI, 1L << 30, &n), 0);
    assert_int_equal(n, INT32_MIN);
    n = 7;
    assert_int_equal(pm3r_plant_quantise(2.0 * TWO_PI, 1L << 30, &n), PM3R_REF_ERR_INPUT_LIMIT);
    assert_int_equal(pm3r_plant_quantise(nan(""), 4, &n), PM3R_REF_ERR_INPUT_LIMIT);
    assert_int_equal(pm3r_plant_quantise(1.0, 1, &n), PM3R_REF_ERR_ARG);
    assert_int_equal(n, 7);
}

/* The counts at the start are the reference's slider travel in counts: q_i / lead_i * cpr. */
static void test_encoder_counts_are_the_reference_angles(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        pm3r_plant_config c;
        pm3r_plant_config_default(&p, &c);
        c.phi0[0] = 0.05;
        c.phi0[1] = -0.04;
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        int32_t count[3];
        assert_int_equal(pm3r_plant_encoder(&plant, count, err, sizeof err), 0);
        pm3r_ref_input in;
        memset(&in, 0, sizeof in);
        memcpy(in.phi, c.phi0, sizeof in.phi);
        pm3r_ref_output out;
        assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
        for (int i = 0; i < 3; ++i) {
            const double exact = out.q[i] / p.chain[i].lead * (double)(1L << 20);
            assert_true(fabs(count[i] - exact) <= 0.5);
            assert_true(abs(count[i]) > 1000); /* a real travel, not 0 */
        }
    }
}

/* ---- frames ---- */

static void test_torque_frame_layout(void **s)
{
    (void)s;
    pm3r_plant_frame f;
    /* -1.5 N*m = -1.5 * 2^24 = -25165824 = 0xFE800000; cycle 0x01020304; active. */
    assert_int_equal(pm3r_plant_torque_frame(2, 0x01020304u, -1.5, 1, 0, &f), 0);
    assert_int_equal(f.id, 0x202);
    assert_int_equal(f.len, 12);
    const uint8_t want[12] = {0x04, 0x03, 0x02, 0x01, 0x00, 0x00, 0x80, 0xFE, 0x01, 0, 0, 0};
    assert_memory_equal(f.data, want, 12);
    pm3r_plant_msg m;
    int reason = -1;
    assert_int_equal(pm3r_plant_frame_parse(&f, &m, &reason), PM3R_PLANT_MSG_TORQUE);
    assert_int_equal(m.node, 2);
    assert_int_equal(m.cycle, 0x01020304u);
    assert_true(m.tau == -1.5);
    assert_int_equal(m.active, 1);
    assert_int_equal(m.hold, 0);
    /* hold is bit 1 of byte 8. */
    assert_int_equal(pm3r_plant_torque_frame(3, 7, 0.25, 0, 1, &f), 0);
    assert_int_equal(f.data[8], 0x02);
    assert_int_equal(pm3r_plant_frame_parse(&f, &m, &reason), PM3R_PLANT_MSG_TORQUE);
    assert_int_equal(m.node, 3);
    assert_int_equal(m.hold, 1);
    assert_int_equal(m.active, 0);
    /* Out of the frame's range or a bad node: refused. */
    assert_int_equal(pm3r_plant_torque_frame(4, 0, 1.0, 1, 0, &f), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, 200.0, 1, 0, &f), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, nan(""), 1, 0, &f), PM3R_REF_ERR_ARG);
    /* The frame's edges, by hand: tau in steps of 128 / 2^31 = 2^-24 N*m in an int32_t, so
     * -128 is -2^31 (taken), 128 - 2^-24 is 2^31 - 1 (taken), 128 - 2^-26 rounds to 2^31 and
     * 128 and 1e300 are past it (refused, with no conversion beyond int32_t on the way). */
    assert_int_equal(pm3r_plant_torque_frame(1, 0, -128.0, 1, 0, &f), 0);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, 128.0 - 0x1p-24, 1, 0, &f), 0);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, 128.0 - 0x1p-26, 1, 0, &f), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, 128.0, 1, 0, &f), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, 1e300, 1, 0, &f), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_plant_torque_frame(1, 0, -1e300, 1, 0, &f), PM3R_REF_ERR_ARG);
}

static void test_encoder_frame_layout(void **s)
{
    (void)s;
    pm3r_plant_frame f;
    const int32_t count[3] = {1, -2, 0x12345678};
    pm3r_plant_encoder_frame(9, count, 900u, &f);
    assert_int_equal(f.id, 0x210);
    assert_int_equal(f.len, 20);
    const uint8_t want[20] = {9, 0, 0, 0, 1, 0, 0, 0, 0xFE, 0xFF, 0xFF, 0xFF, 0x78, 0x56, 0x34, 0x12, 0x84, 0x03, 0, 0};
    assert_memory_equal(f.data, want, 20);
    uint32_t cycle = 0, us = 0;
    int32_t back[3];
    assert_int_equal(pm3r_plant_encoder_parse(&f, &cycle, back, &us), 0);
    assert_int_equal(cycle, 9);
    assert_int_equal(us, 900);
    assert_memory_equal(back, count, sizeof count);
    f.len = 19;
    assert_int_equal(pm3r_plant_encoder_parse(&f, &cycle, back, &us), -1);
    pm3r_plant_query_frame(3, &f);
    assert_int_equal(f.id, 0x21F);
    assert_int_equal(f.len, 8);
    assert_int_equal(f.data[0], 3);
}

/* Wrong length, wrong ID, extended, RTR, error frames, a query from no node: refused with
 * their reason; counting them by reason gives the summary's numbers. */
static void test_frames_refused_and_counted(void **s)
{
    (void)s;
    pm3r_plant_frame good, f;
    assert_int_equal(pm3r_plant_torque_frame(1, 3, 0.5, 1, 0, &good), 0);
    uint64_t counts[PM3R_PLANT_REFUSALS] = {0};
    pm3r_plant_msg m;
    int reason;

    const struct {
        uint32_t id;
        uint8_t len, flags;
        int want;
    } bad[] = {
        {0x201, 11, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_LENGTH},
        {0x201, 16, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_LENGTH},
        {0x203, 8, 0, PM3R_PLANT_REFUSED_LENGTH},
        {0x200, 12, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_ID},
        {0x204, 12, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_ID},
        {0x210, 20, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_ID}, /* another plant's encoders */
        {0x101, 12, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_ID},
        {0x201, 12, PM3R_PLANT_FRAME_FD | PM3R_PLANT_FRAME_EXT, PM3R_PLANT_REFUSED_ID},
        {0x201, 12, PM3R_PLANT_FRAME_RTR, PM3R_PLANT_REFUSED_ID},
        {0x201, 12, PM3R_PLANT_FRAME_ERR, PM3R_PLANT_REFUSED_ID},
        {0x21F, 4, PM3R_PLANT_FRAME_FD, PM3R_PLANT_REFUSED_LENGTH},
    };
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; ++k) {
        f = good;
        f.id = bad[k].id;
        f.len = bad[k].len;
        f.flags = bad[k].flags;
        reason = -1;
        assert_int_equal(pm3r_plant_frame_parse(&f, &m, &reason), -1);
        assert_int_equal(reason, bad[k].want);
        ++counts[reason];
    }
    pm3r_plant_query_frame(0, &f);
    assert_int_equal(pm3r_plant_frame_parse(&f, &m, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_VALUE);
    ++counts[reason];
    pm3r_plant_query_frame(2, &f);
    assert_int_equal(pm3r_plant_frame_parse(&f, &m, &reason), PM3R_PLANT_MSG_QUERY);
    assert_int_equal(m.node, 2);

    /* Stale: a torque for the previous cycle in lockstep. */
    pm3r_plant_lockstep ls;
    pm3r_plant_lockstep_start(&ls, 4);
    assert_int_equal(pm3r_plant_frame_parse(&good, &m, &reason), PM3R_PLANT_MSG_TORQUE);
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_CYCLE);
    ++counts[reason];
    assert_int_equal(ls.have[0], 0);

    assert_int_equal(counts[PM3R_PLANT_REFUSED_LENGTH], 4);
    assert_int_equal(counts[PM3R_PLANT_REFUSED_ID], 7);
    assert_int_equal(counts[PM3R_PLANT_REFUSED_VALUE], 1);
    assert_int_equal(counts[PM3R_PLANT_REFUSED_CYCLE], 1);
    assert_string_equal(pm3r_plant_refusal_name(PM3R_PLANT_REFUSED_LENGTH), "length");
    assert_string_equal(pm3r_plant_refusal_name(PM3R_PLANT_REFUSED_DUPLICATE), "duplicate");
}

/* ---- lockstep and real time ---- */

static pm3r_plant_msg torque_msg(int node, uint32_t cycle, double tau)
{
    pm3r_plant_msg m;
    memset(&m, 0, sizeof m);
    m.kind = PM3R_PLANT_MSG_TORQUE;
    m.node = node;
    m.cycle = cycle;
    m.tau = tau;
    m.active = 1;
    return m;
}

static void test_lockstep_advances_only_with_all_three(void **s)
{
    (void)s;
    pm3r_plant_lockstep ls;
    pm3r_plant_lockstep_start(&ls, 41);
    int missing[3], reason = -1;
    assert_int_equal(pm3r_plant_lockstep_missing(&ls, missing), 3);
    pm3r_plant_msg m = torque_msg(2, 41, 0.7);
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), 0);
    assert_false(pm3r_plant_lockstep_ready(&ls));
    m = torque_msg(1, 40, 0.1); /* stale */
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_CYCLE);
    m = torque_msg(1, 42, 0.1); /* ahead */
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_CYCLE);
    m = torque_msg(2, 41, -9.0); /* again: the first one stands */
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_DUPLICATE);
    assert_true(ls.tau[1] == 0.7);
    m = torque_msg(3, 41, 0.3);
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), 0);
    assert_false(pm3r_plant_lockstep_ready(&ls));
    /* Node 1 is the one missing. */
    assert_int_equal(pm3r_plant_lockstep_missing(&ls, missing), 1);
    assert_int_equal(missing[0], 1);
    assert_int_equal(missing[1], 0);
    assert_int_equal(missing[2], 0);
    m = torque_msg(1, 41, -0.2);
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), 0);
    assert_true(pm3r_plant_lockstep_ready(&ls));
    assert_int_equal(pm3r_plant_lockstep_missing(&ls, missing), 0);
    assert_true(ls.tau[0] == -0.2 && ls.tau[2] == 0.3);
    /* The next cycle starts empty; cycle numbers wrap modulo 2^32. */
    pm3r_plant_lockstep_start(&ls, UINT32_MAX);
    assert_false(pm3r_plant_lockstep_ready(&ls));
    m = torque_msg(1, UINT32_MAX, 1.0);
    assert_int_equal(pm3r_plant_lockstep_offer(&ls, &m, &reason), 0);
}

static void test_realtime_holds_the_latest_torque(void **s)
{
    (void)s;
    pm3r_plant_realtime rt;
    pm3r_plant_realtime_start(&rt);
    int missing[3], reason = -1;
    pm3r_plant_msg m = torque_msg(1, 0, 0.5);
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 0, &reason), 0);
    assert_int_equal(pm3r_plant_realtime_take(&rt, missing), 2);
    assert_int_equal(missing[0], 0);
    assert_int_equal(missing[1], 1);
    assert_int_equal(missing[2], 1);
    /* A torque from a cycle the plant has not reached: refused. */
    m = torque_msg(2, 5, 0.1);
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 1, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_CYCLE);
    /* A late one (cycle 0 while the plant is at 1) is still node 2's latest: taken. */
    m = torque_msg(2, 0, 0.2);
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 1, &reason), 0);
    m = torque_msg(2, 0, 0.9);
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 1, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_DUPLICATE);
    m = torque_msg(1, 1, 0.6);
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 1, &reason), 0);
    m = torque_msg(1, 0, 0.4); /* older than node 1's last */
    assert_int_equal(pm3r_plant_realtime_offer(&rt, &m, 1, &reason), -1);
    assert_int_equal(reason, PM3R_PLANT_REFUSED_CYCLE);
    assert_int_equal(pm3r_plant_realtime_take(&rt, missing), 1);
    assert_int_equal(missing[2], 1);
    /* Nothing new: all missing, the last torques held. */
    assert_int_equal(pm3r_plant_realtime_take(&rt, missing), 3);
    assert_true(rt.tau[0] == 0.6 && rt.tau[1] == 0.2 && rt.tau[2] == 0.0);
}

/* ---- torque limit ---- */

static void test_torque_limit(void **s)
{
    (void)s;
    pm3r_ref_params p;
    load_default(&p);
    pm3r_plant_config c;
    pm3r_plant_config_default(&p, &c);
    for (int i = 0; i < 3; ++i) {
        assert_true(c.torque_limit[i] == p.chain[i].torque_peak);
    }
    c.torque_limit[1] = 0.5;
    pm3r_plant plant;
    init_plant(&plant, &p, &c);
    int lim = -1;
    const double peak = p.chain[0].torque_peak;
    assert_true(pm3r_plant_limit(&plant, 1, 0.9 * peak, 1, &lim) == 0.9 * peak);
    assert_int_equal(lim, 0);
    assert_true(pm3r_plant_limit(&plant, 1, 2.0 * peak, 1, &lim) == peak);
    assert_int_equal(lim, 1);
    assert_true(pm3r_plant_limit(&plant, 1, -2.0 * peak, 1, &lim) == -peak);
    assert_int_equal(lim, 1);
    assert_true(pm3r_plant_limit(&plant, 2, 0.6, 1, &lim) == 0.5);
    assert_true(pm3r_plant_limit(&plant, 2, -0.4, 1, &lim) == -0.4);
    /* Not active: no torque at all. */
    assert_true(pm3r_plant_limit(&plant, 3, 1.0, 0, &lim) == 0.0);
    assert_int_equal(lim, 0);
    assert_true(pm3r_plant_limit(&plant, 4, 1.0, 1, &lim) == 0.0);
}

/* A torque limit below the feedforward's need: the reference's static torque at a tilted pose
 * holds the machine at rest (ddphi = 0 to 1e-9); clamped to half of its largest component it
 * cannot, and the platform falls away from the pose. */
static void test_limit_below_the_static_torque_lets_it_fall(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        pm3r_ref_input in;
        memset(&in, 0, sizeof in);
        in.phi[0] = 0.04;
        in.phi[1] = 0.03;
        pm3r_ref_output out;
        assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
        double need = 0.0;
        for (int i = 0; i < 3; ++i) {
            need = fmax(need, fabs(out.tau[i]));
        }
        assert_true(need > 1e-3);
        pm3r_plant_config c;
        pm3r_plant_config_default(&p, &c);
        c.friction = 0;
        memcpy(c.phi0, in.phi, sizeof c.phi0);
        pm3r_plant held, weak;
        init_plant(&held, &p, &c);
        for (int i = 0; i < 3; ++i) {
            c.torque_limit[i] = 0.5 * need;
        }
        init_plant(&weak, &p, &c);
        double tau_h[3], tau_w[3];
        int limited = 0, any = 0;
        for (int i = 0; i < 3; ++i) {
            tau_h[i] = pm3r_plant_limit(&held, i + 1, out.tau[i], 1, NULL);
            tau_w[i] = pm3r_plant_limit(&weak, i + 1, out.tau[i], 1, &limited);
            any |= limited;
        }
        assert_true(any);
        pm3r_plant_row row;
        run(&held, tau_h, 200, NULL);
        run(&weak, tau_w, 200, NULL);
        assert_int_equal(pm3r_plant_step(&held, tau_h, &row, err, sizeof err), 0);
        for (int k = 0; k < 3; ++k) {
            assert_true(fabs(row.ddphi[k]) < 1e-9);
            assert_true(fabs(held.phi[k] - in.phi[k]) < 1e-12);
        }
        printf("  %s: static torque up to %.4g N*m; clamped to half, the platform moved %.2e rad in 20 ms\n",
               machine_names[m], need, phi_error(&weak, &held));
        assert_true(phi_error(&weak, &held) > 1e-5);
    }
}

/* ---- faults ---- */

static void test_frozen_encoder(void **s)
{
    (void)s;
    pm3r_ref_params p;
    load_default(&p);
    no_gravity(&p);
    pm3r_plant_config c = moving(&p, 0, 1e-3, 1.0);
    c.frozen_at[1] = 0.0095; /* acts at the boundary of cycle 10 */
    pm3r_plant plant;
    init_plant(&plant, &p, &c);
    const double zero[3] = {0, 0, 0};
    int32_t before[3], at10[3], now[3];
    assert_int_equal(pm3r_plant_encoder(&plant, before, err, sizeof err), 0);
    run(&plant, zero, 10, NULL);
    assert_int_equal(plant.frozen[1], 1);
    assert_int_equal(pm3r_plant_encoder(&plant, at10, err, sizeof err), 0);
    assert_true(at10[1] != before[1]); /* it moved before freezing */
    run(&plant, zero, 30, NULL);
    assert_int_equal(pm3r_plant_encoder(&plant, now, err, sizeof err), 0);
    assert_int_equal(now[1], at10[1]);
    assert_true(now[0] != at10[0] && now[2] != at10[2]);
    /* The motor itself still turns: the true angle left the frozen count behind. */
    pm3r_plant_row row;
    assert_int_equal(pm3r_plant_step(&plant, zero, &row, err, sizeof err), 0);
    assert_true(fabs(row.theta[1] - at10[1] * TWO_PI / (1 << 20)) > 1e-3);
}

/* Slider 1 jammed at 10 ms: from then its motor angle stays put and its speed is 0, the other
 * two chains move on (the platform keeps its two remaining degrees of freedom), the held
 * shaft carries a reaction torque, and the impact took kinetic energy. Three jams stop the
 * platform. */
static void test_jam_holds_the_slider(void **s)
{
    (void)s;
    for (int m = 0; m < 2; ++m) {
        pm3r_ref_params p = machine(m, 1);
        pm3r_plant_config c = moving(&p, 0, 1e-3, 1.0);
        c.jam_at[0] = 0.01;
        pm3r_plant plant;
        init_plant(&plant, &p, &c);
        const double tau[3] = {0.05, 0.05, -0.05};
        pm3r_plant_row rows[60];
        run(&plant, tau, 60, rows);
        assert_true(fabs(rows[9].omega[0]) > 1.0); /* motor 1 turned before */
        assert_true(rows[10].kinetic_energy < rows[9].kinetic_energy);
        for (int k = 10; k < 60; ++k) {
            assert_true(fabs(rows[k].omega[0]) < 1e-9);
            assert_true(fabs(rows[k].theta[0] - rows[10].theta[0]) < 1e-9);
            assert_true(fabs(rows[k].tau_reaction[0]) > 1e-6);
            assert_true(rows[k].tau_reaction[1] == 0.0 && rows[k].tau_reaction[2] == 0.0);
        }
        assert_true(fabs(rows[59].theta[1] - rows[10].theta[1]) > 1e-2);
        assert_true(fabs(rows[59].theta[2] - rows[10].theta[2]) > 1e-2);
        /* The held shaft's balance: applied + reaction = the model's torque at the row. */
        const pm3r_ref_output out = at_row(&p, &rows[30]);
        for (int i = 0; i < 3; ++i) {
            assert_true(fabs(out.tau[i] - (rows[30].tau[i] + rows[30].tau_reaction[i])) < 1e-9);
        }

        c.jam_at[1] = c.jam_at[2] = 0.01;
        init_plant(&plant, &p, &c);
        run(&plant, tau, 30, rows);
        for (int k = 0; k < 3; ++k) {
            assert_true(fabs(plant.dphi[k]) < 1e-9);
            assert_true(fabs(plant.phi[k] - rows[10].phi[k]) < 1e-9);
        }
    }
}

/* The jam's impact is plastic and only on shaft 1: the velocity after it is the one, among all
 * with shaft 1 at rest, closest to the velocity before in the kinetic-energy metric (Gauss'
 * principle), so moving it along any direction that keeps shaft 1 at rest costs more of the
 * jump's energy. K of a velocity difference is the reference's K at that velocity (gravity off:
 * K alone, quadratic in dphi at fixed phi). */
static double kinetic(const pm3r_ref_params *p, const double phi[3], const double dphi[3])
{
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    memcpy(in.phi, phi, sizeof in.phi);
    memcpy(in.dphi, dphi, sizeof in.dphi);
    pm3r_ref_output out;
    assert_int_equal(pm3r_ref_evaluate(p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
    return out.kinetic_energy;
}

static void test_jam_impact_is_plastic(void **s)
{
    (void)s;
    pm3r_ref_params p;
    load_asymmetric(&p);
    no_gravity(&p);
    pm3r_plant_config c = moving(&p, 0, 0.0, 1.0);
    pm3r_plant before;
    init_plant(&before, &p, &c);
    c.jam_at[0] = 0.0;
    pm3r_plant after;
    init_plant(&after, &p, &c);
    double jump[3];
    for (int k = 0; k < 3; ++k) {
        jump[k] = after.dphi[k] - before.dphi[k];
    }
    const double k_jump = kinetic(&p, before.phi, jump);
    assert_true(k_jump > 1e-6);
    /* Two directions that keep shaft 1 at rest: cross products of its row of Jtheta (from the
     * reference's motor speeds of unit rates) with the axes. */
    double row[3];
    for (int j = 0; j < 3; ++j) {
        pm3r_ref_input in;
        memset(&in, 0, sizeof in);
        memcpy(in.phi, before.phi, sizeof in.phi);
        in.dphi[j] = 1.0;
        pm3r_ref_output out;
        assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
        row[j] = out.dtheta[0];
    }
    const double axes[2][3] = {{1, 0, 0}, {0, 0, 1}};
    for (int a = 0; a < 2; ++a) {
        double d[3] = {row[1] * axes[a][2] - row[2] * axes[a][1], row[2] * axes[a][0] - row[0] * axes[a][2],
                       row[0] * axes[a][1] - row[1] * axes[a][0]};
        for (int sign = -1; sign <= 1; sign += 2) {
            double moved[3];
            for (int k = 0; k < 3; ++k) {
                moved[k] = jump[k] + sign * 0.05 * d[k] / (fabs(row[0]) + fabs(row[1]) + fabs(row[2]));
            }
            assert_true(kinetic(&p, before.phi, moved) > k_jump);
        }
    }
    /* And shaft 1 is at rest after it. */
    pm3r_plant_row r;
    const double zero[3] = {0, 0, 0};
    assert_int_equal(pm3r_plant_step(&after, zero, &r, err, sizeof err), 0);
    assert_true(fabs(r.omega[0]) < 1e-9);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_rk4_is_fourth_order),
               cmocka_unit_test(test_free_motion_conserves_kinetic_energy),
               cmocka_unit_test(test_energy_balance_with_gravity_and_friction),
               cmocka_unit_test(test_gravity_conserves_total_energy),
               cmocka_unit_test(test_row_matches_the_inverse_dynamics),
               cmocka_unit_test(test_init_refuses_bad_settings),
               cmocka_unit_test(test_quantise_to_nearest_count),
               cmocka_unit_test(test_encoder_counts_are_the_reference_angles),
               cmocka_unit_test(test_torque_frame_layout),
               cmocka_unit_test(test_encoder_frame_layout),
               cmocka_unit_test(test_frames_refused_and_counted),
               cmocka_unit_test(test_lockstep_advances_only_with_all_three),
               cmocka_unit_test(test_realtime_holds_the_latest_torque),
               cmocka_unit_test(test_torque_limit),
               cmocka_unit_test(test_limit_below_the_static_torque_lets_it_fall),
               cmocka_unit_test(test_frozen_encoder),
               cmocka_unit_test(test_jam_holds_the_slider),
               cmocka_unit_test(test_jam_impact_is_plastic))
