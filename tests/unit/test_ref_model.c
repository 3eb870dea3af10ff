/* test_ref_model.c: the reference model (through its C ABI) against hand-derived cases and
 * docs/model.md's invariants. Nothing here compares the model with its own earlier output: each
 * expected value is derived in the comment beside it, or is an invariant (finite differences,
 * sums of parts, the energy balance) that holds for the true model whatever its numbers. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r_ref.h"

static const double kPi = 3.14159265358979323846;
static const double kG = 9.81; /* m/s^2, the default machine's |g| */

static pm3r_ref_params default_params(void) {
    pm3r_ref_params p;
    char err[256];
    int rc = pm3r_ref_params_load(PM3R_TOP "/host/params/default.json", &p, err, sizeof err);
    if (rc != 0) fail_msg("default.json: %s", err);
    return p;
}

static pm3r_ref_output eval(const pm3r_ref_params *p, int map, const pm3r_ref_input *in) {
    pm3r_ref_output out;
    char err[256];
    int rc = pm3r_ref_evaluate(p, map, in, &out, err, sizeof err);
    if (rc != 0) fail_msg("evaluate: %s", err);
    return out;
}

static void assert_close(double got, double want, double tol, const char *what) {
    if (!(fabs(got - want) <= tol))
        fail_msg("%s: got %.15g, want %.15g (|diff| %.3g > %.3g)", what, got, want, fabs(got - want), tol);
}

/* Home of the default machine: s = h + a - b - d. With b + d = 0.12 n + 0.05 t (n radial, t
 * tangential: the chain's C_i is offset tangentially by 0.05 m), s = (-0.05 t, 0.30), so
 * e.s = 0.30, s.s = 0.0925, disc = 0.09 - 0.0925 + 0.0625 = 0.06 and
 * q = 0.30 - sqrt(0.06) = 0.0550510257 m for all three chains; w.e = sqrt(0.06)/0.25 = 0.9798. */
static void test_home_pose(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    const pm3r_ref_input in = {0};
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    for (int i = 0; i < 3; ++i) {
        assert_close(o.q[i], 0.30 - sqrt(0.06), 1e-15, "home q");
        assert_close(o.qd[i], 0.0, 0.0, "home qd");
        assert_close(o.w[i][2], sqrt(0.06) / 0.25, 1e-15, "home w.e");
    }
    assert_close(o.inverse_index, sqrt(0.06) / 0.25, 1e-15, "home inverse index");
    assert_int_equal(o.guard, 0);
}

/* Pure yaw psi keeps the three chains alike. n(psi) = cos(psi) n + sin(psi) t, so
 * s_xy = 0.12 (cos psi - 1) n + (0.12 sin psi - 0.05) t and
 * |s_xy|^2 = 0.0288 (1 - cos psi) - 0.012 sin psi + 0.0025; s_z = 0.30 and e = z give
 * q = 0.30 - sqrt(l^2 - |s_xy|^2). */
static double yaw_q(double psi) {
    const double sxy2 = 0.0288 * (1.0 - cos(psi)) - 0.012 * sin(psi) + 0.0025;
    return 0.30 - sqrt(0.0625 - sxy2);
}

static void test_pure_yaw_positions(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    for (double psi = -0.5; psi <= 0.3; psi += 0.1) {
        pm3r_ref_input in = {0};
        in.phi[2] = psi;
        const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
        for (int i = 0; i < 3; ++i) assert_close(o.q[i], yaw_q(psi), 1e-14, "yaw q");
    }
}

/* Pure yaw at a constant rate r: qd = dq/dpsi r, from the closed form above differentiated by
 * hand: d|s_xy|^2/dpsi = 0.0288 sin psi - 0.012 cos psi, dq/dpsi = (d|s_xy|^2/dpsi) / (2 sqrt(l^2 -
 * |s_xy|^2)). */
static void test_pure_yaw_velocity(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    const double psi = -0.25, rate = 1.7;
    pm3r_ref_input in = {0};
    in.phi[2] = psi;
    in.dphi[2] = rate;
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    const double sxy2 = 0.0288 * (1.0 - cos(psi)) - 0.012 * sin(psi) + 0.0025;
    const double dq = (0.0288 * sin(psi) - 0.012 * cos(psi)) / (2.0 * sqrt(0.0625 - sxy2));
    for (int i = 0; i < 3; ++i) assert_close(o.qd[i], dq * rate, 1e-14, "yaw qd");
}

/* Static pure-yaw pose: only gravity does work. Along the yaw direction the three chains move
 * alike and the torques are equal by symmetry, so 3 tau (2 pi/p) dq = dU, with
 * U = 3 g (m_slider q + m_strut (q + l_g (0.30 - q)/l)) (e = z, the strut's centre at
 * height q + l_g w_z and w_z = (0.30 - q)/l). Hence
 * tau = g (p/2 pi) (m_slider + m_strut (1 - l_g/l)) = 9.81 * 0.005/(2 pi) * (1.2 + 0.3),
 * wherever dq/dpsi != 0, and at home by continuity. */
static void test_static_yaw_torque(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    const double want = kG * 0.005 / (2.0 * kPi) * (1.2 + 0.6 * (1.0 - 0.125 / 0.25));
    for (double psi = -0.4; psi <= 0.2; psi += 0.2) {
        pm3r_ref_input in = {0};
        in.phi[2] = psi;
        const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
        for (int i = 0; i < 3; ++i) {
            assert_close(o.tau[i], want, 1e-15, "static yaw tau");
            assert_close(o.tau_cause[2][i], o.tau[i], 1e-16, "static: tau = gravity part");
            assert_close(o.tau_cause[0][i], 0.0, 0.0, "static: no acceleration part");
            assert_close(o.tau_cause[1][i], 0.0, 0.0, "static: no velocity part");
        }
    }
}

/* A moment M_z about z at home: with omega = z the three chains move alike, so by symmetry the
 * external torques are equal and virtual work gives 3 tau (2 pi/p) (Jq_i . z) = -M_z.
 * Jq_i . z = ((r x u) . z)/(u.e), r = 0.12 n, u = (-0.05 t, sqrt(0.06)): (r x u).z = 0.12 *
 * (-0.05) (n x t).z = -0.006, so tau = M_z p / (2 pi * 3 * 0.006 / sqrt(0.06)).
 * A force through O' (point = 0) has no moment about O' and loads no motor. */
static void test_external_wrench_home(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    pm3r_ref_input in = {0};
    in.moment[2] = 2.0;
    in.force[0] = 30.0;
    in.force[2] = -500.0;
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    const double want = 2.0 * 0.005 / (2.0 * kPi * 3.0 * 0.006 / sqrt(0.06));
    for (int i = 0; i < 3; ++i) {
        assert_close(o.tau_cause[3][i], want, 1e-14, "external moment");
        assert_close(o.tau_body[5][i], want, 1e-14, "external body part");
    }
}

/* The exact angular-velocity map against the definition [omega]x = dR/dt R^T, with dR/dt by a
 * central difference of R along a motion; alpha and jerk against differences of omega and alpha.
 * The paper's map (omega = dphi) must agree at phi = 0 and part from the exact one away from it. */
static void rot(const double phi[3], double R[3][3]) {
    const double cx = cos(phi[0]), sx = sin(phi[0]), cy = cos(phi[1]), sy = sin(phi[1]);
    const double cz = cos(phi[2]), sz = sin(phi[2]);
    /* Rz Ry Rx, multiplied out by hand */
    R[0][0] = cz * cy; R[0][1] = cz * sy * sx - sz * cx; R[0][2] = cz * sy * cx + sz * sx;
    R[1][0] = sz * cy; R[1][1] = sz * sy * sx + cz * cx; R[1][2] = sz * sy * cx - cz * sx;
    R[2][0] = -sy;     R[2][1] = cy * sx;                R[2][2] = cy * cx;
}

static void test_angular_velocity_map(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    /* phi(t) = p0 + v t + a t^2/2 + j t^3/6 around t = 0 */
    const double p0[3] = {0.21, -0.17, 0.33}, v[3] = {0.9, -1.3, 0.7}, a[3] = {2.0, 1.1, -3.0}, j[3] = {-5.0, 4.0, 7.0};
    const double h = 1e-5;
    double Rp[3][3], Rm[3][3], R0[3][3];
    double pp[3], pm[3];
    for (int k = 0; k < 3; ++k) {
        pp[k] = p0[k] + v[k] * h + a[k] * h * h / 2 + j[k] * h * h * h / 6;
        pm[k] = p0[k] - v[k] * h + a[k] * h * h / 2 - j[k] * h * h * h / 6;
    }
    rot(pp, Rp);
    rot(pm, Rm);
    rot(p0, R0);
    double W[3][3] = {{0}};
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k) W[r][c] += (Rp[r][k] - Rm[r][k]) / (2 * h) * R0[c][k];
    pm3r_ref_input in = {0};
    memcpy(in.phi, p0, sizeof p0);
    memcpy(in.dphi, v, sizeof v);
    memcpy(in.ddphi, a, sizeof a);
    memcpy(in.dddphi, j, sizeof j);
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    assert_close(o.omega[0], W[2][1], 1e-8, "omega_x from dR/dt R^T");
    assert_close(o.omega[1], W[0][2], 1e-8, "omega_y from dR/dt R^T");
    assert_close(o.omega[2], W[1][0], 1e-8, "omega_z from dR/dt R^T");

    /* alpha = d omega/dt, jerk = d alpha/dt, by central differences of the map itself along the
     * same motion (the derivatives of phi shifted consistently). */
    pm3r_ref_input ip = in, im = in;
    for (int k = 0; k < 3; ++k) {
        memcpy(ip.phi, pp, sizeof pp);
        memcpy(im.phi, pm, sizeof pm);
        ip.dphi[k] = v[k] + a[k] * h + j[k] * h * h / 2;
        im.dphi[k] = v[k] - a[k] * h + j[k] * h * h / 2;
        ip.ddphi[k] = a[k] + j[k] * h;
        im.ddphi[k] = a[k] - j[k] * h;
    }
    const pm3r_ref_output op = eval(&p, PM3R_REF_MAP_EXACT, &ip), om = eval(&p, PM3R_REF_MAP_EXACT, &im);
    for (int k = 0; k < 3; ++k) {
        assert_close(o.alpha[k], (op.omega[k] - om.omega[k]) / (2 * h), 1e-7, "alpha = d omega/dt");
        assert_close(o.jerk[k], (op.alpha[k] - om.alpha[k]) / (2 * h), 1e-6, "jerk = d alpha/dt");
    }

    /* The paper's Eq. 2: equal to the exact map at phi = 0, not at the pose above. */
    pm3r_ref_input zero = in;
    memset(zero.phi, 0, sizeof zero.phi);
    const pm3r_ref_output ex0 = eval(&p, PM3R_REF_MAP_EXACT, &zero), pa0 = eval(&p, PM3R_REF_MAP_PAPER, &zero);
    const pm3r_ref_output pa = eval(&p, PM3R_REF_MAP_PAPER, &in);
    double gap0 = 0, gap = 0;
    for (int k = 0; k < 3; ++k) {
        gap0 = fmax(gap0, fabs(ex0.omega[k] - pa0.omega[k]));
        gap = fmax(gap, fabs(o.omega[k] - pa.omega[k]));
    }
    assert_true(gap0 < 1e-15);
    assert_true(gap > 0.1); /* |dphi| ~ 1.7 rad/s at phi ~ 0.4 rad: the maps part by tenths */
}

/* Eq. 5: the strut's Euler angles give back w through Eq. 4; qd = Jq omega. */
static void test_strut_angles_and_jacobian(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    pm3r_ref_input in = {0};
    const double phi[3] = {0.12, -0.2, -0.3}, dphi[3] = {0.5, 0.4, -0.8};
    memcpy(in.phi, phi, sizeof phi);
    memcpy(in.dphi, dphi, sizeof dphi);
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    for (int i = 0; i < 3; ++i) {
        const double az = o.strut_euler[i][0], ay = o.strut_euler[i][1];
        assert_close(cos(az) * sin(ay), o.w[i][0], 1e-15, "Eq. 4 x");
        assert_close(sin(az) * sin(ay), o.w[i][1], 1e-15, "Eq. 4 y");
        assert_close(cos(ay), o.w[i][2], 1e-15, "Eq. 4 z");
        double qd = 0;
        for (int k = 0; k < 3; ++k) qd += o.jq[i][k] * o.omega[k];
        assert_close(qd, o.qd[i], 1e-15, "qd = Jq omega");
    }
}

/* Invariants 1-3 along every built-in trajectory. */
typedef struct {
    double tmax;
    double peak_qd, peak_qdd, peak_qddd, peak_power, peak_tau;
    double err_qd, err_qdd, err_qddd, err_q2, err_sum, err_energy;
} traj_check;

static pm3r_ref_output at(const pm3r_ref_params *p, const pm3r_ref_trajectory *t, double time,
                          const pm3r_ref_input *wrench) {
    pm3r_ref_input in = *wrench;
    pm3r_ref_trajectory_sample(t, time, in.phi, in.dphi, in.ddphi, in.dddphi);
    return eval(p, PM3R_REF_MAP_EXACT, &in);
}

static traj_check check_trajectory(const pm3r_ref_params *p, const char *name, const pm3r_ref_input *wrench) {
    pm3r_ref_trajectory *t = NULL;
    char err[256];
    if (pm3r_ref_trajectory_new(name, &t, err, sizeof err) != 0) fail_msg("%s: %s", name, err);
    traj_check c = {0};
    c.tmax = pm3r_ref_trajectory_duration(t);
    if (strcmp(name, "singularity_approach") == 0) c.tmax = 0.9; /* before the guard trips */
    const double h = 1e-4, he = 1e-5; /* s: steps for the kinematic and the energy differences */
    const int n = 200;
    for (int s = 1; s < n; ++s) {
        const double time = c.tmax * s / n;
        const pm3r_ref_output o = at(p, t, time, wrench);
        const pm3r_ref_output op = at(p, t, time + h, wrench), om = at(p, t, time - h, wrench);
        const pm3r_ref_output ep = at(p, t, time + he, wrench), em = at(p, t, time - he, wrench);
        for (int i = 0; i < 3; ++i) {
            c.peak_qd = fmax(c.peak_qd, fabs(o.qd[i]));
            c.peak_qdd = fmax(c.peak_qdd, fabs(o.qdd[i]));
            c.peak_qddd = fmax(c.peak_qddd, fabs(o.qddd[i]));
            c.peak_tau = fmax(c.peak_tau, fabs(o.tau[i]));
            c.peak_power = fmax(c.peak_power, fabs(o.power[i]));
            c.err_qd = fmax(c.err_qd, fabs((op.q[i] - om.q[i]) / (2 * h) - o.qd[i]));
            c.err_q2 = fmax(c.err_q2, fabs((op.q[i] - 2 * o.q[i] + om.q[i]) / (h * h) - o.qdd[i]));
            c.err_qdd = fmax(c.err_qdd, fabs((op.qd[i] - om.qd[i]) / (2 * h) - o.qdd[i]));
            c.err_qddd = fmax(c.err_qddd, fabs((op.qdd[i] - om.qdd[i]) / (2 * h) - o.qddd[i]));
            /* The reference's total is its body parts' sum by construction, so only the causes
             * (each the model with the others switched off) test the decomposition here. */
            double by_cause = 0;
            for (int k = 0; k < PM3R_REF_CAUSES; ++k) by_cause += o.tau_cause[k][i];
            c.err_sum = fmax(c.err_sum, fabs(by_cause - o.tau[i]));
        }
        /* sum tau_i dtheta_i = dK/dt + dU/dt - P_ext */
        const double motor = o.power[0] + o.power[1] + o.power[2];
        const double dE = (ep.kinetic_energy + ep.potential_energy - em.kinetic_energy - em.potential_energy) / (2 * he);
        c.err_energy = fmax(c.err_energy, fabs(motor - (dE - o.external_power)));
    }
    pm3r_ref_trajectory_free(t);
    return c;
}

static void check_all_trajectories(const pm3r_ref_input *wrench) {
    const pm3r_ref_params p = default_params();
    assert_true(pm3r_ref_trajectory_count() >= 5);
    for (int k = 0; k < pm3r_ref_trajectory_count(); ++k) {
        const char *name = pm3r_ref_trajectory_name(k);
        const traj_check c = check_trajectory(&p, name, wrench);
        printf("  %-22s rel err: qd %.1e qdd %.1e (2nd diff %.1e) qddd %.1e  sums %.1e  energy rate %.1e\n", name,
               c.err_qd / c.peak_qd, c.err_qdd / c.peak_qdd, c.err_q2 / c.peak_qdd, c.err_qddd / c.peak_qddd,
               c.err_sum / c.peak_tau, c.err_energy / c.peak_power);
        assert_true(c.peak_qd > 0 && c.peak_power > 0);
        assert_true(c.err_qd <= 1e-6 * c.peak_qd);
        assert_true(c.err_qdd <= 1e-6 * c.peak_qdd);
        assert_true(c.err_q2 <= 1e-6 * c.peak_qdd);
        assert_true(c.err_qddd <= 1e-6 * c.peak_qddd);
        assert_true(c.err_sum <= 1e-12 * c.peak_tau);
        assert_true(c.err_energy <= 1e-6 * c.peak_power);
    }
}

static void test_invariants_along_trajectories(void **state) {
    (void)state;
    const pm3r_ref_input none = {0};
    check_all_trajectories(&none);
}

/* The same with an external wrench: a force at a point off O' and a moment, so that P_ext != 0. */
static void test_invariants_with_wrench(void **state) {
    (void)state;
    /* N, m, N*m */
    const pm3r_ref_input w = {.force = {40.0, -25.0, -300.0}, .point = {0.05, -0.02, 0.08},
                              .moment = {1.5, -0.5, 2.0}};
    check_all_trajectories(&w);
}

/* Invariant 4 at poses away from home: with omega = alpha = 0, tau is its gravity part. */
static void test_static_equals_gravity(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    const double poses[][3] = {{0.1, 0.05, -0.2}, {-0.15, 0.1, 0.1}, {0.0, -0.2, -0.4}};
    for (size_t k = 0; k < sizeof poses / sizeof poses[0]; ++k) {
        pm3r_ref_input in = {0};
        memcpy(in.phi, poses[k], sizeof poses[k]);
        const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
        for (int i = 0; i < 3; ++i) {
            assert_close(o.tau[i], o.tau_cause[2][i], 1e-17, "static tau = gravity part");
            assert_true(o.tau[i] > 0.0); /* the weights pull the sliders down: the motors lift */
        }
    }
}

/* The singularity approach (a yaw towards the default machine's direct singularity near
 * phi_z = atan(0.05/0.12) = 0.395 rad): the first sample the guard refuses is refused for the direct index, which
 * was above its threshold one sample before and is below it now. */
static void test_guard_on_singularity_approach(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    pm3r_ref_trajectory *t = NULL;
    assert_int_equal(pm3r_ref_trajectory_new("singularity_approach", &t, NULL, 0), 0);
    const double dur = pm3r_ref_trajectory_duration(t);
    int first_refusal = -1;
    double prev_index = 1.0;
    const pm3r_ref_input none = {0};
    for (int k = 0; k <= 1000; ++k) {
        pm3r_ref_input in = none;
        pm3r_ref_trajectory_sample(t, dur * k / 1000, in.phi, in.dphi, in.ddphi, in.dddphi);
        pm3r_ref_output o;
        int rc = pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, NULL, 0);
        int verdict = rc != 0 ? rc : o.guard;
        if (verdict != 0) {
            first_refusal = k;
            assert_int_equal(verdict, PM3R_REF_ERR_DIRECT_SINGULAR);
            assert_true(prev_index >= p.limits.direct_index_min);
            assert_true(o.direct_index < p.limits.direct_index_min);
            break;
        }
        prev_index = o.direct_index;
    }
    assert_true(first_refusal > 0);
    pm3r_ref_trajectory_free(t);
}

/* Hand-derived: at pure yaw psi the strut of chain i lies in a plane through the z axis when
 * s_xy is parallel to r_ai,xy = 0.12 n(psi): 0.12 (cos psi - 1) sin psi - (0.12 sin psi - 0.05)
 * cos psi = 0.05 cos psi - 0.12 sin psi = 0, psi* = atan(0.05/0.12). All three rows r_ai x u_i
 * are then horizontal, det M = 0: the model must refuse, or report an index that is 0 to
 * rounding, never a torque. */
static void test_direct_singularity_in_yaw(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    pm3r_ref_input in = {0};
    in.phi[2] = atan2(0.05, 0.12);
    in.ddphi[2] = 1.0;
    pm3r_ref_output o;
    int rc = pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, NULL, 0);
    assert_true(rc == PM3R_REF_ERR_DIRECT_SINGULAR || (rc == 0 && o.direct_index < 1e-12 &&
                                                       o.guard == PM3R_REF_ERR_DIRECT_SINGULAR));
    in.phi[2] = atan2(0.05, 0.12) - 0.01; /* near it: the index is small but the pose solvable */
    assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, NULL, 0), 0);
    assert_true(o.direct_index > 1e-3 && o.direct_index < p.limits.direct_index_min);
    assert_int_equal(o.guard, PM3R_REF_ERR_DIRECT_SINGULAR);
}

static void test_bad_evaluate_input(void **state) {
    (void)state;
    const pm3r_ref_params p = default_params();
    pm3r_ref_input in = {0};
    pm3r_ref_output o;
    char err[256];
    in.dphi[1] = nan("");
    assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, err, sizeof err), PM3R_REF_ERR_NOT_FINITE);
    assert_non_null(strstr(err, "not finite"));
    in.dphi[1] = 0;
    /* A strut of 0.04 m cannot span chain 1's 0.05 m horizontal gap at home (|s_xy| = 0.05). */
    pm3r_ref_params short_strut = p;
    short_strut.chain[0].strut_length = 0.04;
    assert_int_equal(pm3r_ref_evaluate(&short_strut, PM3R_REF_MAP_EXACT, &in, &o, err, sizeof err),
                     PM3R_REF_ERR_UNREACHABLE);
    assert_non_null(strstr(err, "chain 1 cannot be assembled"));
    in.phi[1] = 0.6; /* reachable but past limits.phi_max = 0.5 */
    assert_int_equal(pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, err, sizeof err), 0);
    assert_int_equal(o.guard, PM3R_REF_ERR_INPUT_LIMIT);
    assert_int_equal(pm3r_ref_evaluate(&p, 7, &in, &o, err, sizeof err), PM3R_REF_ERR_ARG);
}

static void test_abi_sizes(void **state) {
    (void)state;
    assert_int_equal(pm3r_ref_sizeof_params(), sizeof(pm3r_ref_params));
    assert_int_equal(pm3r_ref_sizeof_input(), sizeof(pm3r_ref_input));
    assert_int_equal(pm3r_ref_sizeof_output(), sizeof(pm3r_ref_output));
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_home_pose),
        cmocka_unit_test(test_pure_yaw_positions),
        cmocka_unit_test(test_pure_yaw_velocity),
        cmocka_unit_test(test_static_yaw_torque),
        cmocka_unit_test(test_external_wrench_home),
        cmocka_unit_test(test_angular_velocity_map),
        cmocka_unit_test(test_strut_angles_and_jacobian),
        cmocka_unit_test(test_invariants_along_trajectories),
        cmocka_unit_test(test_invariants_with_wrench),
        cmocka_unit_test(test_static_equals_gravity),
        cmocka_unit_test(test_guard_on_singularity_approach),
        cmocka_unit_test(test_direct_singularity_in_yaw),
        cmocka_unit_test(test_bad_evaluate_input),
        cmocka_unit_test(test_abi_sizes),
    };
    return cmocka_run_group_tests_name("reference model", tests, NULL, NULL);
}
