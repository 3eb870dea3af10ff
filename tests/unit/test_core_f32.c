/* test_core_f32.c: the float core against hand-derived cases and docs/model.md's invariants; no
 * reference model involved (test_vectors_f32.c compares with it over whole trajectories).
 * Each expected value is derived in the comment beside it, or is an invariant that holds for the
 * true model whatever its numbers (sums of parts, finite differences, untouched outputs).
 *
 * The machine is built here from docs/model.md's numbers ("The default machine"), the joint C_i
 * offset from the screw axis by d_i = -dr n_i + dt t_i (n_i radial, t_i = z x n_i tangential):
 *   the radial layout:         dr = 0.03, dt = 0     (b_i + d_i = 0.17 n_i);
 *   host/params/default.json:  dr = 0.08, dt = 0.05  (b_i + d_i = 0.12 n_i + 0.05 t_i),
 * which the lead chose because the table's radial offset makes home a direct singularity
 * (test_home_of_model_table_is_direct_singular derives it). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "check.h"
#include "pm3r/pm3r_core_f32.h"
#include "test_main.h"
/* The core's internal sine/cosine, tested for accuracy on its own (it is static inline). */
#include "../../firmware/src/core/pm3r_math_f32.h"

static const double kPi = 3.14159265358979323846;
static const double kG = 9.81;       /* m/s^2 */
static const double kLead = 0.005;   /* m/rev */
static const double kMs = 0.6;       /* kg, strut */
static const double kMsl = 1.2;      /* kg, slider */
static const double kK = 0.125 / 0.25; /* l_g / l */

/* Tolerance on q of a float core (the brief's, and what the parameters' own rounding to float
 * allows: h_z = 0.3 alone moves by 1.2e-8 m when rounded, and a few roundings at the 0.3 m
 * scale of e.s add ~3e-8 each). */
static const double kTolQ = 1e-7;

/* The machine of docs/model.md with the C_i offset (dr, dt), and default.json's limits. */
static pm3r_params_f32 machine(double dr, double dt)
{
    pm3r_params_f32 p;
    memset(&p, 0, sizeof p);
    p.h[2] = 0.30f;
    p.platform_inertia[0][0] = 0.05f;
    p.platform_inertia[1][1] = 0.05f;
    p.platform_inertia[2][2] = 0.09f;
    p.gravity[2] = (float)-kG;
    for (int i = 0; i < 3; ++i) {
        const double gam = (90.0 + 120.0 * i) * kPi / 180.0;
        const double n[3] = { cos(gam), sin(gam), 0.0 };
        const double t[3] = { -sin(gam), cos(gam), 0.0 };
        pm3r_chain_params_f32 *c = &p.chain[i];
        for (int k = 0; k < 3; ++k) {
            c->a[k] = (float)(0.12 * n[k]);
            c->b[k] = (float)(0.20 * n[k]);
            c->d[k] = (float)(-dr * n[k] + dt * t[k]);
        }
        c->e[2] = 1.0f;
        c->strut_length = 0.25f;
        c->strut_mass = (float)kMs;
        c->strut_com = 0.125f;
        c->strut_inertia_t = 0.003125f;
        c->strut_inertia_a = 1e-5f;
        c->slider_mass = (float)kMsl;
        c->lead = (float)kLead;
        c->screw_inertia = 2.0e-5f;
        c->rotor_inertia = 3.0e-5f;
        c->stroke_min = 0.0f;
        c->stroke_max = 0.12f;
    }
    p.limits.inverse_index_min = 0.5f;
    p.limits.direct_index_min = 0.1f;
    p.limits.phi_max = 0.5f;
    p.limits.dphi_max = 10.0f;
    p.limits.ddphi_max = 200.0f;
    p.limits.dddphi_max = 10000.0f;
    p.limits.force_max = 5000.0f;
    p.limits.moment_max = 500.0f;
    p.limits.point_max = 0.5f;
    return p;
}

static pm3r_params_f32 machine_json(void) { return machine(0.08, 0.05); }
static pm3r_params_f32 machine_table(void) { return machine(0.03, 0.0); }

static pm3r_instance_f32 instance(const pm3r_params_f32 *p)
{
    pm3r_instance_f32 S;
    const pm3r_status st = pm3r_init_f32(&S, p);
    if (st != PM3R_OK) {
        fail_msg("pm3r_init_f32 refused a good machine (%d)", (int)st);
    }
    return S;
}

static pm3r_setpoint_f32 at_rest(double px, double py, double pz)
{
    pm3r_setpoint_f32 sp;
    memset(&sp, 0, sizeof sp);
    sp.phi[0] = (float)px;
    sp.phi[1] = (float)py;
    sp.phi[2] = (float)pz;
    return sp;
}

/* The inverse kinematics step of machine p at home, at rest. */
static pm3r_status ik_at_home(pm3r_params_f32 p, pm3r_kin_f32 *k)
{
    const pm3r_instance_f32 S = instance(&p);
    const pm3r_setpoint_f32 sp = at_rest(0.0, 0.0, 0.0);
    return pm3r_ik_step_f32(&S, &sp, k);
}

/* Home (phi = 0) of default.json's machine. s = h + a - b - d = (0.12 n - 0.12 n - 0.05 t,
 * 0.30) = (-0.05 t, 0.30): e.s = 0.30, s.s = 0.0925, so the discriminant is
 * 0.09 - 0.0925 + 0.0625 = 0.06, q = 0.30 - sqrt(0.06) = 0.0550510 m on all three chains and
 * w.e = u.e / l = sqrt(0.06) / 0.25 = 0.9798.
 * Direct index: u = s - q e = -0.05 t + sqrt(0.06) z, r = 0.12 n, so
 * m = r x u = -0.006 (n x t) + 0.12 sqrt(0.06) (n x z) = -0.006 z - alpha t with
 * alpha = 0.12 sqrt(0.06). The rows (-alpha t_i, -0.006) have
 * |det M| = alpha^2 0.006 |det [t_ix t_iy 1]| = alpha^2 0.006 (3 sqrt(3)/2) (twice the area of
 * the triangle of three unit vectors 120 degrees apart), and prod |a_i| l_i = (0.12 0.25)^3:
 * direct_index = 0.4988306. At rest every rate is zero, so qd = qdd = qddd = 0 exactly. */
static void test_home_pose(void **state)
{
    (void)state;
    pm3r_kin_f32 k;
    assert_int_equal(ik_at_home(machine_json(), &k), PM3R_OK);
    const double alpha = 0.12 * sqrt(0.06);
    const double direct = alpha * alpha * 0.006 * (3.0 * sqrt(3.0) / 2.0) / pow(0.12 * 0.25, 3);
    for (int i = 0; i < 3; ++i) {
        check_close((double)k.q[i], 0.30 - sqrt(0.06), kTolQ, "home q");
        assert_true(fabsf(k.qd[i]) == 0.0f && fabsf(k.qdd[i]) == 0.0f && fabsf(k.qddd[i]) == 0.0f);
    }
    /* indices: float rounding of a few 1e-7 relative */
    check_close((double)k.inverse_index, sqrt(0.06) / 0.25, 1e-6, "home inverse index");
    check_close((double)k.direct_index, direct, 1e-5, "home direct index");
}

/* The radial layout (docs/model.md) at home: s = h + a - b - d = (-0.05 n, 0.30), so
 * u = -0.05 n + sqrt(0.06) z and m = r x u = 0.12 n x (-0.05 n + sqrt(0.06) z)
 * = -0.12 sqrt(0.06) t: every row of M is horizontal, det M = 0 (yaw moves no slider to first
 * order): the guard must refuse with DIRECT_SINGULAR, while q is as in test_home_pose. */
static void test_home_of_model_table_is_direct_singular(void **state)
{
    (void)state;
    pm3r_kin_f32 k;
    assert_int_equal(ik_at_home(machine_table(), &k), PM3R_ERR_DIRECT_SINGULAR);
}

/* Pure yaw psi (rest): R a_i = 0.12 n_i(psi), n_i(psi) = cos(psi) n_i + sin(psi) t_i, and the
 * three chains stay alike. With b_i + d_i = c_n n_i + c_t t_i and a_z = b_z = d_z = 0,
 *   |s_xy|^2 = |0.12 n(psi) - c|^2 = 0.12^2 + c_n^2 + c_t^2 - 2 0.12 (c_n cos psi + c_t sin psi),
 *   q = 0.30 - sqrt(l^2 - |s_xy|^2);
 * for the radial layout (c_n = 0.17, c_t = 0) that is 0.12^2 + 0.17^2 - 2 0.12 0.17 cos psi.
 * The table's machine is singular at psi = 0 only (its direct index grows as |sin psi|, 0.17 at
 * 0.1 rad); default.json's at psi = atan(0.05/0.12) = 0.3948 rad, where c lines up with
 * n(psi) and every row of M is horizontal again. The poses below keep away from both. */
static void check_yaw(const pm3r_params_f32 *p, double c_n, double c_t, double psi)
{
    const pm3r_instance_f32 S = instance(p);
    const pm3r_setpoint_f32 sp = at_rest(0.0, 0.0, psi);
    pm3r_kin_f32 k;
    assert_int_equal(pm3r_ik_step_f32(&S, &sp, &k), PM3R_OK);
    const double sxy2 = 0.12 * 0.12 + c_n * c_n + c_t * c_t
                      - 2.0 * 0.12 * (c_n * cos(psi) + c_t * sin(psi));
    const double q = 0.30 - sqrt(0.25 * 0.25 - sxy2);
    for (int i = 0; i < 3; ++i) {
        check_close((double)k.q[i], q, kTolQ, "pure yaw q");
    }
    check_close((double)k.q[1], (double)k.q[0], kTolQ, "pure yaw: chains alike");
    check_close((double)k.q[2], (double)k.q[0], kTolQ, "pure yaw: chains alike");
}

static void test_pure_yaw(void **state)
{
    (void)state;
    const pm3r_params_f32 table = machine_table(), json = machine_json();
    const double table_psi[] = { -0.4, -0.1, 0.1, 0.3, 0.45 };
    const double json_psi[] = { -0.45, -0.3, 0.1, 0.25 };
    for (size_t j = 0; j < sizeof table_psi / sizeof table_psi[0]; ++j) {
        check_yaw(&table, 0.17, 0.0, table_psi[j]);
    }
    for (size_t j = 0; j < sizeof json_psi / sizeof json_psi[0]; ++j) {
        check_yaw(&json, 0.12, 0.05, json_psi[j]);
    }
}

/* Static torque (omega = alpha = 0, no wrench): docs/model.md's invariant 4 says tau is its gravity
 * part alone. Its value, two ways:
 *  - energy, along the yaw direction: turning the platform slowly about z, the motors' power
 *    sum_i tau_i dtheta_i equals dU/dt. With e = z, b_z = d_z = 0: the slider's height is q_i,
 *    the strut's centre's height is (1-k) q_i + k z_A with z_A = 0.30 fixed under pure yaw, and
 *    the platform's centre does not move, so dU/dt = g (m_sl + (1-k) m_s) sum_i qd_i. The
 *    chains are alike (3-fold symmetry about z, gravity along z), so tau_i = tau and qd_i = qd,
 *    and 3 tau (2 pi/p) qd = 3 g (m_sl + (1-k) m_s) qd gives
 *      tau = g (p/2 pi)(m_sl + m_s (1 - l_g/l)) = 9.81 0.005/(2 pi) (1.2 + 0.6 0.5)
 *          = 0.0117098 N*m  (needs qd != 0, i.e. psi != 0).
 *  - statics, at any orientation: the strut's weight splits into (1-k) m_s g at C_i (carried
 *    along e by the slider) and k m_s g at A_i; the latter's moment about O' sums to
 *    (sum_i k m_s R a_i) x g = 0 because sum_i a_i = 0, so with M invertible no strut carries
 *    an axial force, and each motor holds m_sl g + (1-k) m_s g through the screw: the same
 *    tau, at every pose, by body (p/2 pi) g m_s (1-k) for the strut and (p/2 pi) g m_sl for the
 *    slider, nothing from the platform (its weight passes through the fixed point), screw or
 *    rotor (at rest). */
static void check_static(const pm3r_instance_f32 *S, double px, double py, double pz)
{
    const double tau = kG * kLead / (2.0 * kPi) * (kMsl + kMs * (1.0 - kK));
    const double tau_strut = kG * kLead / (2.0 * kPi) * kMs * (1.0 - kK);
    const double tau_slider = kG * kLead / (2.0 * kPi) * kMsl;
    /* float: a few roundings of a 0.0117 N*m result (ulp 9e-10), plus the residue of
     * sum_i a_i after rounding a_i to float (~1e-8 m) times k m_s g over a lever of ~0.1 m. */
    const double tol = 2e-8;
    const pm3r_setpoint_f32 sp = at_rest(px, py, pz);
    pm3r_ff_full_f32 o;
    pm3r_ff_f32 f;
    assert_int_equal(pm3r_ff_step_full_f32(S, &sp, NULL, &o), PM3R_OK);
    assert_int_equal(pm3r_ff_step_f32(S, &sp, NULL, &f), PM3R_OK);
    for (int i = 0; i < 3; ++i) {
        check_close((double)o.tau[i], tau, tol, "static tau");
        check_close((double)f.tau[i], tau, tol, "static tau, fast path");
        check_close((double)o.tau_cause[PM3R_CAUSE_GRAV][i], tau, tol, "static: gravity part");
        /* no rate, no acceleration, no wrench: those parts vanish exactly */
        assert_true(fabsf(o.tau_cause[PM3R_CAUSE_ACC][i]) == 0.0f);
        assert_true(fabsf(o.tau_cause[PM3R_CAUSE_VEL][i]) == 0.0f);
        assert_true(fabsf(o.tau_cause[PM3R_CAUSE_EXT][i]) == 0.0f);
        check_close((double)o.tau_body[PM3R_BODY_STRUT][i], tau_strut, tol, "static: strut");
        check_close((double)o.tau_body[PM3R_BODY_SLIDER][i], tau_slider, tol, "static: slider");
        assert_true(fabsf(o.tau_body[PM3R_BODY_PLATFORM][i]) == 0.0f);
        assert_true(fabsf(o.tau_body[PM3R_BODY_SCREW][i]) == 0.0f);
        assert_true(fabsf(o.tau_body[PM3R_BODY_ROTOR][i]) == 0.0f);
        assert_true(fabsf(o.tau_body[PM3R_BODY_EXT][i]) == 0.0f);
        /* at rest no motor turns: no power */
        assert_true(fabsf(o.power[i]) == 0.0f && fabsf(f.power[i]) == 0.0f);
    }
}

static void test_static_torque_is_gravity(void **state)
{
    (void)state;
    const pm3r_params_f32 table = machine_table(), json = machine_json();
    const pm3r_instance_f32 St = instance(&table), Sj = instance(&json);
    check_static(&Sj, 0.0, 0.0, 0.0);
    check_static(&Sj, 0.0, 0.0, -0.3);
    check_static(&Sj, 0.0, 0.0, 0.2);
    check_static(&St, 0.0, 0.0, 0.3);
    /* tilted: the statics argument holds at any orientation */
    check_static(&Sj, 0.3, -0.2, 0.1);
    check_static(&Sj, -0.25, 0.35, -0.2);
}

/* Invariant 2: the parts sum to the total, by cause and by body, at a moving pose with a
 * wrench; the external part is the same by cause and by body; each power is its torque times
 * the motor speed (2 pi/p) qd. In float the sums hold to a few roundings of the largest part:
 * 1e-6 of the sum of the parts' magnitudes (8 ulp). The fast path's torque is the same sum,
 * added in another order. */
static void test_parts_sum_to_total(void **state)
{
    (void)state;
    const pm3r_params_f32 p = machine_json();
    const pm3r_instance_f32 S = instance(&p);
    const pm3r_setpoint_f32 sp = { .phi = { 0.21f, -0.17f, 0.12f }, .dphi = { 1.3f, -0.7f, 2.1f },
                                   .ddphi = { -8.0f, 12.0f, 5.0f }, .dddphi = { 90.0f, -40.0f, 150.0f } };
    const pm3r_wrench_f32 w = { .force = { 40.0f, -25.0f, 60.0f }, .point = { 0.05f, -0.03f, 0.02f },
                                .moment = { 1.5f, -0.8f, 0.6f } };
    pm3r_ff_full_f32 o;
    pm3r_ff_f32 f;
    assert_int_equal(pm3r_ff_step_full_f32(&S, &sp, &w, &o), PM3R_OK);
    assert_int_equal(pm3r_ff_step_f32(&S, &sp, &w, &f), PM3R_OK);
    for (int i = 0; i < 3; ++i) {
        double sc = 0.0, mc = 0.0, sb = 0.0, mb = 0.0, pc = 0.0, pb = 0.0, mp = 0.0;
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            sc += (double)o.tau_cause[c][i];
            mc += fabs((double)o.tau_cause[c][i]);
            pc += (double)o.power_cause[c][i];
            mp += fabs((double)o.power_cause[c][i]);
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            sb += (double)o.tau_body[b][i];
            mb += fabs((double)o.tau_body[b][i]);
            pb += (double)o.power_body[b][i];
        }
        /* every part is there: this pose and wrench drive all of them */
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            assert_true(fabsf(o.tau_cause[c][i]) > 1e-5f);
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            assert_true(fabsf(o.tau_body[b][i]) > 1e-6f);
        }
        check_close(sc, (double)o.tau[i], 1e-6 * mc, "sum by cause");
        check_close(sb, (double)o.tau[i], 1e-6 * mb, "sum by body");
        assert_true(o.tau_cause[PM3R_CAUSE_EXT][i] == o.tau_body[PM3R_BODY_EXT][i]);
        check_close((double)f.tau[i], (double)o.tau[i], 1e-6 * mb, "fast path tau");
        const double dtheta = 2.0 * kPi / kLead * (double)o.kin.qd[i];
        const double p_full = (double)o.tau[i] * dtheta, p_fast = (double)f.tau[i] * dtheta;
        check_close((double)o.power[i], p_full, 1e-6 * fabs(p_full), "power");
        check_close((double)f.power[i], p_fast, 1e-6 * fabs(p_fast), "fast power");
        check_close(pc, (double)o.power[i], 1e-6 * mp, "power by cause");
        check_close(pb, (double)o.power[i], 1e-6 * mp * 2.0, "power by body");
        /* the two paths run the same kinematics, operation for operation */
        assert_true(o.kin.q[i] == f.kin.q[i] && o.kin.qd[i] == f.kin.qd[i]);
        assert_true(o.kin.qdd[i] == f.kin.qdd[i] && o.kin.qddd[i] == f.kin.qddd[i]);
    }
}

/* A smooth motion that stresses the exact map: every angle moving, tilts up to 0.25 rad, yaw
 * within 0.15 rad (default.json's machine keeps its direct index above 0.1 there). */
#define TWO_PI 6.28318530717958647692
typedef struct motion { double amp[3], w[3], ph[3]; } motion; /* rad, rad/s, rad */
static const motion kMotion = { { 0.20, 0.25, 0.15 }, { TWO_PI * 0.7, TWO_PI * 0.5, TWO_PI * 0.9 },
                                { 0.3, 1.1, 2.0 } };

static pm3r_setpoint_f32 motion_at(const motion *m, double t)
{
    pm3r_setpoint_f32 sp;
    for (int k = 0; k < 3; ++k) {
        const double a = m->amp[k], w = m->w[k], x = w * t + m->ph[k];
        sp.phi[k] = (float)(a * sin(x));
        sp.dphi[k] = (float)(a * w * cos(x));
        sp.ddphi[k] = (float)(-a * w * w * sin(x));
        sp.dddphi[k] = (float)(-a * w * w * w * cos(x));
    }
    return sp;
}

/* Invariant 1: finite differences of q along the smooth motion match qd, qdd, qddd.
 * In float the differences amplify the outputs' rounding, so each derivative is checked
 * against the difference of the one below it (q -> qd -> qdd -> qddd), with the five-point
 * stencil f'(t) ~ [f(t-2h) - 8 f(t-h) + 8 f(t+h) - f(t+2h)] / (12 h), whose truncation error is
 * h^4 f^(5)/30 and whose rounding error is at most 18 eps / (12 h) = 1.5 eps / h for values
 * good to eps. With h = 0.01 s and the motion's frequencies <= 5.7 rad/s:
 *   qd   vs d/dt q:    eps = 6e-8 m (2 ulp at 0.3 m, the scale of e.s),  1.5 eps/h = 9e-6;
 *                      q^(5) <~ 5.7^5 0.05 m = 300 m/s^5: h^4/30 300 = 1e-7. Bound 2e-5 m/s.
 *   qdd  vs d/dt qd:   eps = 3e-8 m/s (2 ulp at 0.1 m/s): 4.5e-6; truncation 6e-7. 2e-5 m/s^2.
 *   qddd vs d/dt qdd:  eps = 2.4e-7 m/s^2 (2 ulp at 1 m/s^2): 3.6e-5; truncation 3e-6.
 *                      Bound 1e-4 m/s^3 (qddd reaches ~4 m/s^3 here: 2.5e-5 of it).
 * And qdd against q directly: the five-point second difference
 * [-f(t-2h) + 16 f(t-h) - 30 f(t) + 16 f(t+h) - f(t+2h)] / (12 h^2), rounding <= 64 eps/(12 h^2)
 * = 8e-4 m/s^2 at h = 0.02 s, truncation h^4 f^(6)/90 = 3e-6: bound 2e-3 m/s^2 (0.3% of the
 * peak qdd, still far below what a wrong term of the angular-velocity map would give:
 * the paper's map differs by tenths of rad/s, i.e. 1e-2 m/s in qd). */
static void test_finite_differences(void **state)
{
    (void)state;
    const pm3r_params_f32 p = machine_json();
    const pm3r_instance_f32 S = instance(&p);
    const double h = 0.01;
    double peak_qddd = 0.0;
    for (double t0 = 0.05; t0 < 2.0; t0 += 0.137) {
        pm3r_kin_f32 k[5], c;
        for (int j = 0; j < 5; ++j) {
            const pm3r_setpoint_f32 sp = motion_at(&kMotion, t0 + (j - 2) * h);
            assert_int_equal(pm3r_ik_step_f32(&S, &sp, &k[j]), PM3R_OK);
        }
        c = k[2];
        for (int i = 0; i < 3; ++i) {
#define D1(f) (((double)k[0].f[i] - 8.0 * (double)k[1].f[i] + 8.0 * (double)k[3].f[i] - (double)k[4].f[i]) / (12.0 * h))
            check_close(D1(q), (double)c.qd[i], 2e-5, "d/dt q vs qd");
            check_close(D1(qd), (double)c.qdd[i], 2e-5, "d/dt qd vs qdd");
            check_close(D1(qdd), (double)c.qddd[i], 1e-4, "d/dt qdd vs qddd");
#undef D1
            peak_qddd = fmax(peak_qddd, fabs((double)c.qddd[i]));
        }
        const double h2 = 0.02;
        pm3r_kin_f32 kk[5];
        for (int j = 0; j < 5; ++j) {
            const pm3r_setpoint_f32 sp = motion_at(&kMotion, t0 + (j - 2) * h2);
            assert_int_equal(pm3r_ik_step_f32(&S, &sp, &kk[j]), PM3R_OK);
        }
        for (int i = 0; i < 3; ++i) {
            const double d2 = (-(double)kk[0].q[i] + 16.0 * (double)kk[1].q[i]
                               - 30.0 * (double)kk[2].q[i] + 16.0 * (double)kk[3].q[i]
                               - (double)kk[4].q[i]) / (12.0 * h2 * h2);
            check_close(d2, (double)kk[2].qdd[i], 2e-3, "d2/dt2 q vs qdd");
        }
    }
    /* the motion is not trivially slow: the third derivative is well above its bound */
    assert_true(peak_qddd > 1.0);
}

/* Invariant 3, the energy rate, with every body's energy computed here in double from its
 * position alone (no virtual work, no Jacobian, none of the core's formulas):
 *   sum_i tau_i dtheta_i = dK/dt + dU/dt - P_ext.
 * Positions along kMotion on default.json's machine: R from phi; per chain r = R a,
 * s = h + r - b - d, q = e.s - sqrt((e.s)^2 - s.s + l^2), C = b + d + q e, w = (h + r - C)/l,
 * strut centre G = C + l_g w. Velocities by central differences in time (step 1e-6 s, error
 * ~1e-10 relative); the platform's omega from [omega]x = dR/dt R^T, the strut's (no spin) from
 * w x dw/dt. Then
 *   K = 1/2 omega.(R I R^T omega) + sum_i [1/2 m_s |dG/dt|^2 + 1/2 I_t |omega_s|^2
 *       + 1/2 m_sl qd^2 + 1/2 (I_screw + I_rotor) (2 pi qd/p)^2],
 *   U = -sum_i (m_s g.G + m_sl g.C) (the platform's centre does not move),
 *   P_ext = omega.((R point) x F + M),
 * and dE/dt by a central difference of E = K + U (step 1e-4 s: truncation ~1e-7 W, rounding
 * ~1e-10 W). The float core's sum of powers must match to 1e-5 of the trajectory's peak
 * sum_i |tau_i dtheta_i| (its torques are good to ~1e-6 of their peak; a missing body term,
 * such as the struts' rotary inertia, is some percent of the torque). Gyroscopic moments such as
 * omega x I omega do no work, so this balance cannot see them: test_vectors_f32 does. */
typedef struct geometry {
    double a[3][3], bd[3][3]; /* m: a_i (platform frame), b_i + d_i (base) */
} geometry;

static geometry geometry_json(void)
{
    geometry g;
    for (int i = 0; i < 3; ++i) {
        const double gam = (90.0 + 120.0 * i) * kPi / 180.0;
        const double n[3] = { cos(gam), sin(gam), 0.0 }, t[3] = { -sin(gam), cos(gam), 0.0 };
        for (int k = 0; k < 3; ++k) {
            g.a[i][k] = 0.12 * n[k];
            g.bd[i][k] = 0.20 * n[k] + (-0.08 * n[k] + 0.05 * t[k]);
        }
    }
    return g;
}

static void rotation(const double phi[3], double R[3][3])
{
    const double cx = cos(phi[0]), sx = sin(phi[0]), cy = cos(phi[1]), sy = sin(phi[1]);
    const double cz = cos(phi[2]), sz = sin(phi[2]);
    const double Rv[3][3] = { { cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx },
                              { sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx },
                              { -sy, cy * sx, cy * cx } };
    memcpy(R, Rv, sizeof Rv);
}

typedef struct body_pos {
    double R[3][3];
    double q[3], C[3][3], G[3][3], w[3][3];
} body_pos;

static void positions(const geometry *geo, double t, body_pos *b)
{
    double phi[3];
    for (int k = 0; k < 3; ++k) {
        phi[k] = kMotion.amp[k] * sin(kMotion.w[k] * t + kMotion.ph[k]);
    }
    rotation(phi, b->R);
    for (int i = 0; i < 3; ++i) {
        double r[3], s[3];
        for (int k = 0; k < 3; ++k) {
            r[k] = b->R[k][0] * geo->a[i][0] + b->R[k][1] * geo->a[i][1] + b->R[k][2] * geo->a[i][2];
        }
        for (int k = 0; k < 3; ++k) {
            s[k] = (k == 2 ? 0.30 : 0.0) + r[k] - geo->bd[i][k];
        }
        const double es = s[2], ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2];
        b->q[i] = es - sqrt(es * es - ss + 0.25 * 0.25);
        for (int k = 0; k < 3; ++k) {
            b->C[i][k] = geo->bd[i][k] + (k == 2 ? b->q[i] : 0.0);
            b->w[i][k] = ((k == 2 ? 0.30 : 0.0) + r[k] - b->C[i][k]) / 0.25;
            b->G[i][k] = b->C[i][k] + 0.125 * b->w[i][k];
        }
    }
}

static double energy(const geometry *geo, double t, const pm3r_wrench_f32 *wr, double *p_ext)
{
    const double dt = 1e-6;
    body_pos b0, bm, bp;
    positions(geo, t, &b0);
    positions(geo, t - dt, &bm);
    positions(geo, t + dt, &bp);
    /* [omega]x = dR/dt R^T */
    double W[3][3];
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            W[r][c] = 0.0;
            for (int k = 0; k < 3; ++k) {
                W[r][c] += (bp.R[r][k] - bm.R[r][k]) / (2.0 * dt) * b0.R[c][k];
            }
        }
    }
    const double om[3] = { W[2][1], W[0][2], W[1][0] };
    /* platform: omega in platform axes, R^T omega; I = diag(0.05, 0.05, 0.09) there */
    double ob[3];
    for (int k = 0; k < 3; ++k) {
        ob[k] = b0.R[0][k] * om[0] + b0.R[1][k] * om[1] + b0.R[2][k] * om[2];
    }
    double K = 0.5 * (0.05 * ob[0] * ob[0] + 0.05 * ob[1] * ob[1] + 0.09 * ob[2] * ob[2]);
    double U = 0.0;
    for (int i = 0; i < 3; ++i) {
        double vg2 = 0.0, ws2 = 0.0, wd[3];
        for (int k = 0; k < 3; ++k) {
            const double vg = (bp.G[i][k] - bm.G[i][k]) / (2.0 * dt);
            vg2 += vg * vg;
            wd[k] = (bp.w[i][k] - bm.w[i][k]) / (2.0 * dt);
        }
        const double *w = b0.w[i];
        const double os[3] = { w[1] * wd[2] - w[2] * wd[1], w[2] * wd[0] - w[0] * wd[2],
                               w[0] * wd[1] - w[1] * wd[0] };
        ws2 = os[0] * os[0] + os[1] * os[1] + os[2] * os[2];
        const double qd = (bp.q[i] - bm.q[i]) / (2.0 * dt);
        const double th = 2.0 * kPi / kLead * qd;
        K += 0.5 * kMs * vg2 + 0.5 * 0.003125 * ws2 + 0.5 * kMsl * qd * qd
           + 0.5 * (2.0e-5 + 3.0e-5) * th * th;
        U += kG * (kMs * b0.G[i][2] + kMsl * b0.C[i][2]); /* g = -9.81 z */
    }
    /* external power: omega.((R point) x F + M) */
    double rp[3], mo[3];
    for (int k = 0; k < 3; ++k) {
        rp[k] = b0.R[k][0] * (double)wr->point[0] + b0.R[k][1] * (double)wr->point[1]
              + b0.R[k][2] * (double)wr->point[2];
    }
    const double *F = (const double[3]){ (double)wr->force[0], (double)wr->force[1], (double)wr->force[2] };
    mo[0] = rp[1] * F[2] - rp[2] * F[1] + (double)wr->moment[0];
    mo[1] = rp[2] * F[0] - rp[0] * F[2] + (double)wr->moment[1];
    mo[2] = rp[0] * F[1] - rp[1] * F[0] + (double)wr->moment[2];
    *p_ext = om[0] * mo[0] + om[1] * mo[1] + om[2] * mo[2];
    return K + U;
}

static void test_energy_rate(void **state)
{
    (void)state;
    const pm3r_params_f32 p = machine_json();
    const pm3r_instance_f32 S = instance(&p);
    const geometry geo = geometry_json();
    const pm3r_wrench_f32 wr = { .force = { 20.0f, -10.0f, 30.0f }, .point = { 0.04f, 0.02f, -0.01f },
                                 .moment = { 0.3f, -0.2f, 0.1f } };
    const double H = 1e-4;
    double peak = 0.0, worst = 0.0;
    double core_p[64], model_p[64];
    int n = 0;
    for (double t = 0.03; t < 2.0 && n < 64; t += 0.061, ++n) {
        const pm3r_setpoint_f32 sp = motion_at(&kMotion, t);
        pm3r_ff_full_f32 o;
        assert_int_equal(pm3r_ff_step_full_f32(&S, &sp, &wr, &o), PM3R_OK);
        double pe, pe_m, pe_p, sum = 0.0, mag = 0.0;
        for (int i = 0; i < 3; ++i) {
            sum += (double)o.power[i];
            mag += fabs((double)o.power[i]);
        }
        const double e_m = energy(&geo, t - H, &wr, &pe_m), e_p = energy(&geo, t + H, &wr, &pe_p);
        (void)energy(&geo, t, &wr, &pe);
        core_p[n] = sum;
        model_p[n] = (e_p - e_m) / (2.0 * H) - pe;
        peak = fmax(peak, mag);
    }
    for (int j = 0; j < n; ++j) {
        worst = fmax(worst, fabs(core_p[j] - model_p[j]));
    }
    printf("energy rate: worst |sum tau dtheta - (dE/dt - P_ext)| = %.3g W over %d poses, peak "
           "sum |tau dtheta| %.3g W\n", worst, n, peak);
    assert_true(peak > 1.0);
    assert_true(worst <= 1e-5 * peak);
}

/* Sentinel: every byte of an output is set to this before a call that must refuse, and must
 * still be after it. */
#define SENTINEL 0xA5

typedef struct outputs {
    pm3r_kin_f32 kin;
    pm3r_ff_f32 fast;
    pm3r_ff_full_f32 full;
} outputs;

/* All three step functions refuse with `want` and write nothing. */
static void expect_refusal(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *sp,
                           const pm3r_wrench_f32 *ext, pm3r_status want, const char *what)
{
    outputs o, blank;
    memset(&o, SENTINEL, sizeof o);
    memset(&blank, SENTINEL, sizeof blank);
    const pm3r_status s_full = pm3r_ff_step_full_f32(S, sp, ext, &o.full);
    const pm3r_status s_fast = pm3r_ff_step_f32(S, sp, ext, &o.fast);
    const pm3r_status s_ik = ext == NULL ? pm3r_ik_step_f32(S, sp, &o.kin) : want;
    check_refused(what, (int)want, (int)s_full, (int)s_fast, (int)s_ik, &o, &blank,
                  sizeof o);
}

/* All three accept. */
static void expect_accept(const pm3r_instance_f32 *S, const pm3r_setpoint_f32 *sp,
                          const pm3r_wrench_f32 *ext, const char *what)
{
    outputs o;
    const pm3r_status s_full = pm3r_ff_step_full_f32(S, sp, ext, &o.full);
    const pm3r_status s_fast = pm3r_ff_step_f32(S, sp, ext, &o.fast);
    const pm3r_status s_ik = pm3r_ik_step_f32(S, sp, &o.kin);
    if (s_full != PM3R_OK || s_fast != PM3R_OK || s_ik != PM3R_OK) {
        fail_msg("%s: statuses full %d fast %d ik %d, want 0", what, (int)s_full, (int)s_fast,
                 (int)s_ik);
    }
}

/* NaN and infinities in every component of every input, with and without the wrench: each is
 * NOT_FINITE, and ahead of an input beyond its limit elsewhere. */
static void test_not_finite_inputs(void **state)
{
    (void)state;
    const pm3r_params_f32 p = machine_json();
    const pm3r_instance_f32 S = instance(&p);
    const float bad[3] = { NAN, INFINITY, -INFINITY };
    const pm3r_wrench_f32 w0 = { .force = { 1.0f, 2.0f, 3.0f }, .point = { 0.01f, 0.0f, 0.02f },
                                 .moment = { 0.1f, 0.0f, 0.0f } };
    for (int b = 0; b < 3; ++b) {
        for (int g = 0; g < 4; ++g) {
            for (int k = 0; k < 3; ++k) {
                pm3r_setpoint_f32 sp = at_rest(0.1, 0.0, 0.0);
                float *grp[4] = { sp.phi, sp.dphi, sp.ddphi, sp.dddphi };
                grp[g][k] = bad[b];
                expect_refusal(&S, &sp, NULL, PM3R_ERR_NOT_FINITE, "setpoint not finite");
                expect_refusal(&S, &sp, &w0, PM3R_ERR_NOT_FINITE, "setpoint not finite, wrench");
                sp.phi[(k + 1) % 3] = 0.9f; /* beyond phi_max: NOT_FINITE still comes first */
                expect_refusal(&S, &sp, NULL, PM3R_ERR_NOT_FINITE, "not finite before limit");
            }
        }
        for (int g = 0; g < 3; ++g) {
            for (int k = 0; k < 3; ++k) {
                const pm3r_setpoint_f32 sp = at_rest(0.1, 0.0, 0.0);
                pm3r_wrench_f32 w = w0;
                float *grp[3] = { w.force, w.point, w.moment };
                grp[g][k] = bad[b];
                expect_refusal(&S, &sp, &w, PM3R_ERR_NOT_FINITE, "wrench not finite");
            }
        }
    }
}

/* Each input just beyond its limit (|x| > limit, either sign) is INPUT_LIMIT; exactly at the
 * limit it is accepted. The rates do not enter the guard, so at home any rate at its limit
 * passes; of the angles at +-0.5 rad, all pass (the smallest margin: yaw +0.5, direct index
 * 0.14, 0.105 rad past the 0.3948 singularity) but roll -0.5, which takes chain 1 below its
 * stroke (q1 = -0.0020 m by test_guard_codes' formula). */
static void test_input_limits(void **state)
{
    (void)state;
    const pm3r_params_f32 p = machine_json();
    const pm3r_instance_f32 S = instance(&p);
    const pm3r_limits_f32 *L = &p.limits;
    const float set_lim[4] = { L->phi_max, L->dphi_max, L->ddphi_max, L->dddphi_max };
    for (int g = 0; g < 4; ++g) {
        for (int k = 0; k < 3; ++k) {
            for (int sign = -1; sign <= 1; sign += 2) {
                pm3r_setpoint_f32 sp = at_rest(0.0, 0.0, 0.0);
                float *grp[4] = { sp.phi, sp.dphi, sp.ddphi, sp.dddphi };
                grp[g][k] = (float)sign * set_lim[g];
                if (!(g == 0 && k == 0 && sign < 0)) {
                    expect_accept(&S, &sp, NULL, "input at its limit");
                }
                grp[g][k] = (float)sign * nextafterf(set_lim[g], INFINITY);
                expect_refusal(&S, &sp, NULL, PM3R_ERR_INPUT_LIMIT, "input beyond its limit");
            }
        }
    }
    const float w_lim[3] = { L->force_max, L->point_max, L->moment_max };
    for (int g = 0; g < 3; ++g) {
        for (int k = 0; k < 3; ++k) {
            const pm3r_setpoint_f32 sp = at_rest(0.0, 0.0, 0.1);
            pm3r_wrench_f32 w;
            memset(&w, 0, sizeof w);
            float *grp[3] = { w.force, w.point, w.moment };
            grp[g][k] = -w_lim[g];
            expect_accept(&S, &sp, &w, "wrench at its limit");
            grp[g][k] = -nextafterf(w_lim[g], INFINITY);
            expect_refusal(&S, &sp, &w, PM3R_ERR_INPUT_LIMIT, "wrench beyond its limit");
        }
    }
}

/* Every guard verdict, derived by hand, with the outputs left untouched:
 *  - UNREACHABLE: struts shortened to l = 0.2 m and phi_max raised to 3 rad; at pure yaw
 *    psi = 2.6 rad, |s_xy|^2 = 0.0313 - 0.0312 cos(psi - 0.3948) = 0.0498 m^2 > l^2 = 0.04 on
 *    every chain (test_pure_yaw's formula with c_n = 0.12, c_t = 0.05: 0.12^2 + 0.13^2 = 0.0313,
 *    2 0.12 0.13 = 0.0312).
 *  - STROKE: roll phi_x = -0.49 rad. Chain 1 (n = y, t = -x, b + d = (-0.05, 0.12, 0)):
 *    r = 0.12 (0, cos phi, sin phi), s = (0.05, 0.12 (cos phi - 1), 0.30 + 0.12 sin phi),
 *    q = 0.30 + 0.12 sin phi - sqrt(0.06 - 0.0144 (1 - cos phi)^2)
 *      = 0.24353 - 0.24454 = -0.0010 m < stroke_min = 0.
 *  - INVERSE_SINGULAR: home with inverse_index_min = 0.99 > w.e = 0.9798 (test_home_pose);
 *    with 0.97 it passes.
 *  - DIRECT_SINGULAR: home with direct_index_min = 0.55 > 0.4988 (test_home_pose); with 0.45 it
 *    passes; and the radial layout at home (det M = 0).
 * The order: at the STROKE pose with inverse_index_min = 0.99 the verdict stays STROKE; at home
 * with both index thresholds raised it is INVERSE_SINGULAR; beyond phi_max at the UNREACHABLE
 * pose it is INPUT_LIMIT. */
static void test_guard_codes(void **state)
{
    (void)state;
    {
        pm3r_params_f32 p = machine_json();
        for (int i = 0; i < 3; ++i) {
            p.chain[i].strut_length = 0.2f;
            p.chain[i].strut_com = 0.1f;
        }
        p.limits.phi_max = 3.0f;
        const pm3r_instance_f32 S = instance(&p);
        const double sxy2 = 0.0313 - 0.0312 * cos(2.6 - atan(0.05 / 0.12));
        assert_true(sxy2 > 0.045);
        pm3r_setpoint_f32 sp = at_rest(0.0, 0.0, 2.6);
        expect_refusal(&S, &sp, NULL, PM3R_ERR_UNREACHABLE, "unreachable");
        sp.dphi[0] = 11.0f;
        expect_refusal(&S, &sp, NULL, PM3R_ERR_INPUT_LIMIT, "input limit before unreachable");
        expect_accept(&S, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL, "short struts at home");
    }
    {
        const pm3r_params_f32 p = machine_json();
        const pm3r_instance_f32 S = instance(&p);
        const double phi = -0.49;
        const double q1 = 0.30 + 0.12 * sin(phi) - sqrt(0.06 - 0.0144 * pow(1.0 - cos(phi), 2));
        assert_true(q1 < -0.0009);
        expect_refusal(&S, &(pm3r_setpoint_f32){ .phi = { (float)phi, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_STROKE, "below the stroke");
        expect_accept(&S, &(pm3r_setpoint_f32){ .phi = { -0.45f, 0.0f, 0.0f } }, NULL,
                      "roll -0.45 keeps chain 1 inside"); /* q1 = +0.0031 m by the same formula */
    }
    {
        pm3r_params_f32 p = machine_json();
        p.limits.inverse_index_min = 0.99f;
        const pm3r_instance_f32 S = instance(&p);
        expect_refusal(&S, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_INVERSE_SINGULAR, "inverse index 0.9798 < 0.99");
        expect_refusal(&S, &(pm3r_setpoint_f32){ .phi = { -0.49f, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_STROKE, "stroke before inverse");
        p.limits.inverse_index_min = 0.97f;
        const pm3r_instance_f32 S2 = instance(&p);
        expect_accept(&S2, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                      "inverse index 0.9798 >= 0.97");
    }
    {
        pm3r_params_f32 p = machine_json();
        p.limits.direct_index_min = 0.55f;
        const pm3r_instance_f32 S = instance(&p);
        expect_refusal(&S, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_DIRECT_SINGULAR, "direct index 0.4988 < 0.55");
        p.limits.inverse_index_min = 0.99f;
        const pm3r_instance_f32 S2 = instance(&p);
        expect_refusal(&S2, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_INVERSE_SINGULAR, "inverse before direct");
        p.limits.inverse_index_min = 0.5f;
        p.limits.direct_index_min = 0.45f;
        const pm3r_instance_f32 S3 = instance(&p);
        expect_accept(&S3, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                      "direct index 0.4988 >= 0.45");
    }
    {
        const pm3r_params_f32 p = machine_table();
        const pm3r_instance_f32 S = instance(&p);
        expect_refusal(&S, &(pm3r_setpoint_f32){ .phi = { 0.0f, 0.0f, 0.0f } }, NULL,
                       PM3R_ERR_DIRECT_SINGULAR, "radial layout at home");
    }
}

/* pm3r_init_f32 refuses each kind of bad parameter and leaves S as it was. */
typedef void (*mutation)(pm3r_params_f32 *p);
static void m_lead0(pm3r_params_f32 *p) { p->chain[1].lead = 0.0f; }
static void m_lead_neg(pm3r_params_f32 *p) { p->chain[0].lead = -0.005f; }
static void m_length0(pm3r_params_f32 *p) { p->chain[2].strut_length = 0.0f; }
static void m_length_nan(pm3r_params_f32 *p) { p->chain[0].strut_length = NAN; }
static void m_length_inf(pm3r_params_f32 *p) { p->chain[0].strut_length = INFINITY; }
static void m_strut_mass(pm3r_params_f32 *p) { p->chain[1].strut_mass = 0.0f; }
static void m_slider_mass(pm3r_params_f32 *p) { p->chain[2].slider_mass = -1.2f; }
static void m_it(pm3r_params_f32 *p) { p->chain[0].strut_inertia_t = 0.0f; }
static void m_ia(pm3r_params_f32 *p) { p->chain[0].strut_inertia_a = -1e-5f; }
static void m_screw(pm3r_params_f32 *p) { p->chain[1].screw_inertia = 0.0f; }
static void m_rotor(pm3r_params_f32 *p) { p->chain[2].rotor_inertia = NAN; }
static void m_com0(pm3r_params_f32 *p) { p->chain[0].strut_com = 0.0f; }
static void m_com_l(pm3r_params_f32 *p) { p->chain[0].strut_com = p->chain[0].strut_length; }
static void m_e_long(pm3r_params_f32 *p) { p->chain[1].e[2] = 1.001f; }
static void m_e_zero(pm3r_params_f32 *p) { p->chain[1].e[2] = 0.0f; }
static void m_a_zero(pm3r_params_f32 *p) { memset(p->chain[2].a, 0, sizeof p->chain[2].a); }
static void m_b_nan(pm3r_params_f32 *p) { p->chain[2].b[0] = NAN; }
static void m_d_inf(pm3r_params_f32 *p) { p->chain[1].d[1] = -INFINITY; }
static void m_stroke_empty(pm3r_params_f32 *p) { p->chain[0].stroke_max = p->chain[0].stroke_min; }
static void m_stroke_nan(pm3r_params_f32 *p) { p->chain[0].stroke_min = NAN; }
static void m_h_nan(pm3r_params_f32 *p) { p->h[2] = NAN; }
static void m_g_inf(pm3r_params_f32 *p) { p->gravity[2] = -INFINITY; }
static void m_inertia_asym(pm3r_params_f32 *p) { p->platform_inertia[0][1] = 0.001f; }
static void m_inertia_neg(pm3r_params_f32 *p) { p->platform_inertia[1][1] = -0.05f; }
static void m_inertia_triangle(pm3r_params_f32 *p) { p->platform_inertia[2][2] = 0.11f; } /* 0.05 + 0.05 < 0.11 */
static void m_inertia_indef(pm3r_params_f32 *p)
{
    p->platform_inertia[0][1] = p->platform_inertia[1][0] = 0.06f; /* minor 0.05^2 - 0.06^2 < 0 */
}
static void m_inv0(pm3r_params_f32 *p) { p->limits.inverse_index_min = 0.0f; }
static void m_inv1(pm3r_params_f32 *p) { p->limits.inverse_index_min = 1.0f; }
static void m_dir_neg(pm3r_params_f32 *p) { p->limits.direct_index_min = -0.1f; }
static void m_dir_nan(pm3r_params_f32 *p) { p->limits.direct_index_min = NAN; }
static void m_phi0(pm3r_params_f32 *p) { p->limits.phi_max = 0.0f; }
static void m_phi_big(pm3r_params_f32 *p) { p->limits.phi_max = 65.0f; } /* beyond the sincos range */
static void m_dphi(pm3r_params_f32 *p) { p->limits.dphi_max = -1.0f; }
static void m_ddphi(pm3r_params_f32 *p) { p->limits.ddphi_max = INFINITY; }
static void m_dddphi(pm3r_params_f32 *p) { p->limits.dddphi_max = 0.0f; }
static void m_force(pm3r_params_f32 *p) { p->limits.force_max = NAN; }
static void m_moment(pm3r_params_f32 *p) { p->limits.moment_max = 0.0f; }
static void m_point(pm3r_params_f32 *p) { p->limits.point_max = -0.5f; }

static void test_init_refuses_bad_parameters(void **state)
{
    (void)state;
    const mutation muts[] = {
        m_lead0, m_lead_neg, m_length0, m_length_nan, m_length_inf, m_strut_mass, m_slider_mass,
        m_it, m_ia, m_screw, m_rotor, m_com0, m_com_l, m_e_long, m_e_zero, m_a_zero, m_b_nan,
        m_d_inf, m_stroke_empty, m_stroke_nan, m_h_nan, m_g_inf, m_inertia_asym, m_inertia_neg,
        m_inertia_triangle, m_inertia_indef, m_inv0, m_inv1, m_dir_neg, m_dir_nan, m_phi0,
        m_phi_big, m_dphi, m_ddphi, m_dddphi, m_force, m_moment, m_point,
    };
    const pm3r_params_f32 good = machine_json();
    pm3r_instance_f32 S, before;
    memset(&S, SENTINEL, sizeof S);
    memcpy(&before, &S, sizeof S);
    for (size_t j = 0; j < sizeof muts / sizeof muts[0]; ++j) {
        pm3r_params_f32 p = good;
        muts[j](&p);
        if (pm3r_init_f32(&S, &p) != PM3R_ERR_PARAM) {
            fail_msg("mutation %zu accepted", j);
        }
        if (memcmp(&S, &before, sizeof S) != 0) {
            fail_msg("mutation %zu changed S", j);
        }
    }
    assert_int_equal(pm3r_init_f32(NULL, &good), PM3R_ERR_PARAM);
    assert_int_equal(pm3r_init_f32(&S, NULL), PM3R_ERR_PARAM);
    assert_memory_equal(&S, &before, sizeof S);
    /* the same parameters unmutated are accepted: the refusals above are the mutations' doing,
     * and a flat platform (I_zz = I_xx + I_yy, the triangle inequality's edge) is physical */
    assert_int_equal(pm3r_init_f32(&S, &good), PM3R_OK);
    pm3r_params_f32 flat = good;
    flat.platform_inertia[2][2] = 0.1f;
    assert_int_equal(pm3r_init_f32(&S, &flat), PM3R_OK);
    /* the strut's centre of mass in (0, l), open (docs/params.md): the ends are refused above
     * (m_com0, m_com_l); 1 um inside each end is taken */
    pm3r_params_f32 inside = good;
    inside.chain[0].strut_com = 1e-6f;
    assert_int_equal(pm3r_init_f32(&S, &inside), PM3R_OK);
    inside.chain[0].strut_com = inside.chain[0].strut_length - 1e-6f;
    assert_int_equal(pm3r_init_f32(&S, &inside), PM3R_OK);
}

/* The core's sine and cosine against the C library's in double, over the whole range it
 * accepts (|x| <= 64 rad): absolute error within 2 ulp of 1 (2.4e-7) everywhere, and on
 * |x| <= pi/4, where no reduction happens, relative error within 2 ulp. */
static void test_sincos_accuracy(void **state)
{
    (void)state;
    double worst_abs = 0.0, worst_rel = 0.0;
    for (double x = -64.0; x <= 64.0; x += 0.000731) {
        float s, c;
        const float xf = (float)x;
        float xs[3] = { xf, -xf, 0.5f * xf }, ss[3], cc[3];
        pm3r_sincos3_f32(xs, ss, cc);
        s = ss[0];
        c = cc[0];
        const double es = fabs((double)s - sin((double)xf)), ec = fabs((double)c - cos((double)xf));
        worst_abs = fmax(worst_abs, fmax(es, ec));
        assert_true(ss[1] == -s && cc[1] == c); /* odd and even, exactly */
        if (fabs(x) <= kPi / 4.0 && xf != 0.0f) {
            worst_rel = fmax(worst_rel, es / fabs(sin((double)xf)));
            worst_rel = fmax(worst_rel, ec / fabs(cos((double)xf)));
        }
    }
    printf("sincos: worst absolute error %.3g, worst relative error on |x| <= pi/4 %.3g\n",
           worst_abs, worst_rel);
    assert_true(worst_abs <= 2.0 * 1.1920929e-7);
    assert_true(worst_rel <= 2.0 * 1.1920929e-7);
}

static void test_status_texts(void **state)
{
    (void)state;
    const pm3r_status all[] = { PM3R_OK, PM3R_ERR_PARAM, PM3R_ERR_NOT_FINITE, PM3R_ERR_INPUT_LIMIT,
                                PM3R_ERR_UNREACHABLE, PM3R_ERR_STROKE, PM3R_ERR_INVERSE_SINGULAR,
                                PM3R_ERR_DIRECT_SINGULAR, PM3R_ERR_OVERFLOW };
    const size_t n = sizeof all / sizeof all[0];
    for (size_t i = 0; i < n; ++i) {
        const char *s = pm3r_status_str(all[i]);
        assert_non_null(s);
        assert_true(strlen(s) > 1);
        assert_string_not_equal(s, "unknown status");
        for (size_t j = 0; j < i; ++j) {
            assert_string_not_equal(s, pm3r_status_str(all[j]));
        }
    }
    assert_string_equal(pm3r_status_str((pm3r_status)-99), "unknown status");
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_home_pose),
               cmocka_unit_test(test_home_of_model_table_is_direct_singular),
               cmocka_unit_test(test_pure_yaw),
               cmocka_unit_test(test_static_torque_is_gravity),
               cmocka_unit_test(test_parts_sum_to_total),
               cmocka_unit_test(test_finite_differences),
               cmocka_unit_test(test_energy_rate),
               cmocka_unit_test(test_not_finite_inputs),
               cmocka_unit_test(test_input_limits),
               cmocka_unit_test(test_guard_codes),
               cmocka_unit_test(test_init_refuses_bad_parameters),
               cmocka_unit_test(test_sincos_accuracy),
               cmocka_unit_test(test_status_texts))
