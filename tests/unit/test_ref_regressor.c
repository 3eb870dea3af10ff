/* test_ref_regressor.c: the identification side of the reference (regressor form, base
 * parameters, weighted least squares, excitation), through its C ABI. Expected torques come from
 * pm3r_ref_evaluate (the inverse dynamics, written without the regressor) plus the friction law
 * of pm3r_ref.h written out here; expected parameters are those the synthetic torques were made
 * with. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r_ref.h"
#include "test_main.h"

#define NP PM3R_REF_ID_PARAMS

static pm3r_ref_params load(const char *path) {
    pm3r_ref_params p;
    char err[256];
    if (pm3r_ref_params_load(path, &p, err, sizeof err) != 0) fail_msg("%s: %s", path, err);
    return p;
}

/* The machine files before friction leave it 0: both test machines carry the contract's default
 * friction (or their own), set here, whatever the file said. */
static void set_friction(pm3r_ref_params *p, double coulomb, double viscous, double omega_s) {
    for (int i = 0; i < 3; ++i) {
        p->chain[i].friction_coulomb = coulomb;
        p->chain[i].friction_viscous = viscous;
        p->chain[i].friction_omega_s = omega_s;
    }
}

static pm3r_ref_params default_machine(void) {
    pm3r_ref_params p = load(PM3R_TOP "/host/params/default.json");
    set_friction(&p, 0.04, 2e-4, 0.5);
    return p;
}

static void assert_close_rel(double got, double want, double rel) {
    if (!(fabs(got - want) <= rel * fabs(want))) fail_msg("got %.17g, want %.17g (rel %.3g)", got, want, fabs(got - want) / fabs(want));
}

static double norm3(const double v[3]) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

/* A second machine unlike the default in every way the file allows: screw axes tilted (each its
 * own way), unequal struts, leads, masses and inertias, a full platform inertia, gravity off -z. */
static pm3r_ref_params asymmetric_machine(void) {
    pm3r_ref_params p = default_machine();
    const double g[3] = {0.9, -0.6, -9.75};
    memcpy(p.gravity, g, sizeof g);
    const double ip[3][3] = {{0.052, 0.004, -0.003}, {0.004, 0.061, 0.002}, {-0.003, 0.002, 0.088}};
    memcpy(p.platform_inertia, ip, sizeof ip);
    const double tilt[3][3] = {{0.08, -0.05, 1.0}, {-0.06, 0.03, 1.0}, {0.02, 0.09, 1.0}};
    const double length[3] = {0.25, 0.262, 0.243}, lead[3] = {0.005, 0.004, 0.006};
    /* unequal attachment points, in the platform's plane z = 0 through O' (see test_base_set) */
    const double a[3][3] = {{0.004, 0.121, 0.0}, {-0.101, -0.062, 0.0}, {0.112, -0.055, 0.0}};
    for (int i = 0; i < 3; ++i) {
        pm3r_ref_chain *c = &p.chain[i];
        const double n = norm3(tilt[i]);
        for (int k = 0; k < 3; ++k) {
            c->e[k] = tilt[i][k] / n;
            c->a[k] = a[i][k];
        }
        c->strut_length = length[i];
        c->strut_mass = 0.6 + 0.07 * i;
        c->strut_com = 0.11 + 0.012 * i;
        c->strut_inertia_t = 0.0029 + 0.0004 * i;
        c->slider_mass = 1.2 - 0.15 * i;
        c->lead = lead[i];
        c->screw_inertia = 2.0e-5 + 4e-6 * i;
        c->rotor_inertia = 3.0e-5 - 5e-6 * i;
        c->friction_coulomb = 0.04 + 0.01 * i;
        c->friction_viscous = 2e-4 + 1e-4 * i;
        c->friction_omega_s = 0.5 + 0.25 * i;
    }
    char err[256];
    if (pm3r_ref_params_check(&p, err, sizeof err) != 0) fail_msg("asymmetric machine: %s", err);
    return p;
}

/* What the motors supply: the inverse dynamics plus the friction they overcome. */
static int reference_torque(const pm3r_ref_params *p, const double phi[3], const double dphi[3],
                            const double ddphi[3], double tau[3]) {
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    memcpy(in.phi, phi, sizeof in.phi);
    memcpy(in.dphi, dphi, sizeof in.dphi);
    memcpy(in.ddphi, ddphi, sizeof in.ddphi);
    pm3r_ref_output out;
    char err[256];
    const int rc = pm3r_ref_evaluate(p, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err);
    if (rc != 0) return rc;
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain *c = &p->chain[i];
        tau[i] = out.tau[i] + c->friction_coulomb * tanh(out.dtheta[i] / c->friction_omega_s) +
                 c->friction_viscous * out.dtheta[i];
    }
    return 0;
}

static void regressor_at(const pm3r_ref_params *p, const double phi[3], const double dphi[3],
                         const double ddphi[3], double y[3][NP]) {
    char err[256];
    if (pm3r_ref_id_regressor(p, phi, dphi, ddphi, y, err, sizeof err) != 0) fail_msg("regressor: %s", err);
}

/* Y p against the inverse dynamics along every built-in trajectory that stays assembled. */
static void check_regressor_machine(const pm3r_ref_params *p, const char *which) {
    double pv[NP];
    assert_int_equal(pm3r_ref_id_vector(p, pv), 0);
    int compared = 0;
    for (int t = 0; t < pm3r_ref_trajectory_count(); ++t) {
        pm3r_ref_trajectory *traj = NULL;
        char err[256];
        if (pm3r_ref_trajectory_new(pm3r_ref_trajectory_name(t), &traj, err, sizeof err) != 0) fail_msg("%s", err);
        const double dur = pm3r_ref_trajectory_duration(traj);
        for (int s = 0; s <= 200; ++s) {
            double phi[3], dphi[3], ddphi[3], dddphi[3], tau[3], y[3][NP];
            pm3r_ref_trajectory_sample(traj, dur * s / 200.0, phi, dphi, ddphi, dddphi);
            if (reference_torque(p, phi, dphi, ddphi, tau) != 0) continue; /* no value there */
            regressor_at(p, phi, dphi, ddphi, y);
            const double scale = fmax(fabs(tau[0]), fmax(fabs(tau[1]), fabs(tau[2])));
            for (int i = 0; i < 3; ++i) {
                double yp = 0.0;
                for (int j = 0; j < NP; ++j) yp += y[i][j] * pv[j];
                if (!(fabs(yp - tau[i]) <= 1e-12 * scale))
                    fail_msg("%s, %s t = %g motor %d: Y p = %.17g, inverse dynamics %.17g (rel %.3g)", which,
                             pm3r_ref_trajectory_name(t), dur * s / 200.0, i + 1, yp, tau[i],
                             fabs(yp - tau[i]) / scale);
            }
            ++compared;
        }
        pm3r_ref_trajectory_free(traj);
    }
    /* most of the samples (the singularity approach ends beyond the default's singularity) */
    assert_true(compared > 800);
}

static void test_regressor_matches_inverse_dynamics(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    check_regressor_machine(&d, "default");
    check_regressor_machine(&a, "asymmetric");
}

/* ---- synthetic measurements ---- */

static uint64_t g_rng = 12345; /* splitmix64: the same draws everywhere */
static double uniform01(void) {
    uint64_t z = (g_rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * 0x1.0p-53;
}
static double gaussian(void) { /* Box-Muller */
    const double u = 1.0 - uniform01(), v = uniform01();
    return sqrt(-2.0 * log(u)) * cos(2.0 * 3.14159265358979323846 * v);
}

/* The plant the fit must find: every mass, inertia and friction coefficient of the nominal
 * machine changed by up to 20% (fixed factors), the platform inertia made full. */
static pm3r_ref_params perturbed(const pm3r_ref_params *nominal) {
    pm3r_ref_params p = *nominal;
    const double f[3][8] = {{1.15, 0.85, 1.2, 0.9, 1.18, 0.82, 1.12, 0.88},
                            {0.83, 1.17, 0.9, 1.19, 0.86, 1.14, 0.81, 1.2},
                            {1.1, 0.92, 0.84, 1.06, 1.13, 0.87, 1.19, 0.95}};
    for (int i = 0; i < 3; ++i) {
        pm3r_ref_chain *c = &p.chain[i];
        c->strut_mass *= f[i][0];
        c->strut_com *= f[i][1];
        c->strut_inertia_t *= f[i][2];
        c->slider_mass *= f[i][3];
        c->screw_inertia *= f[i][4];
        c->rotor_inertia *= f[i][5];
        c->friction_coulomb *= f[i][6];
        c->friction_viscous *= f[i][7];
    }
    const double d[3] = {1.08, 0.95, 1.02}; /* inertia x 1.17, 0.90, 1.04 on the diagonal */
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) p.platform_inertia[a][b] *= d[a] * d[b];
    p.platform_inertia[0][1] += 0.002;
    p.platform_inertia[1][0] += 0.002;
    p.platform_inertia[0][2] += 0.001;
    p.platform_inertia[2][0] += 0.001;
    p.platform_inertia[1][2] -= 0.0015;
    p.platform_inertia[2][1] -= 0.0015;
    char err[256];
    if (pm3r_ref_params_check(&p, err, sizeof err) != 0) fail_msg("perturbed machine: %s", err);
    return p;
}

/* n + 1 samples of traj over [0, duration], torques from the reference on `truth`, plus
 * Gaussian noise of noise[i] N*m on motor i. Returns the count (samples where the model has a
 * value). */
static size_t measure(const pm3r_ref_params *truth, pm3r_ref_trajectory *traj, int n, const double noise[3],
                      pm3r_ref_id_sample *out) {
    const double dur = pm3r_ref_trajectory_duration(traj);
    size_t m = 0;
    for (int s = 0; s <= n; ++s) {
        pm3r_ref_id_sample x;
        double dddphi[3];
        pm3r_ref_trajectory_sample(traj, dur * s / n, x.phi, x.dphi, x.ddphi, dddphi);
        if (reference_torque(truth, x.phi, x.dphi, x.ddphi, x.tau) != 0) continue;
        for (int i = 0; i < 3; ++i) x.tau[i] += noise[i] * gaussian();
        out[m++] = x;
    }
    return m;
}

static pm3r_ref_trajectory *excitation(const pm3r_ref_params *p, int evaluations, double *condition) {
    pm3r_ref_excitation_options o = {5.0, 5, 1, evaluations};
    pm3r_ref_trajectory *t = NULL;
    char err[256];
    if (pm3r_ref_excitation_new(p, &o, &t, condition, err, sizeof err) != 0) fail_msg("excitation: %s", err);
    return t;
}

static pm3r_ref_id_fit run_fit(const pm3r_ref_params *nominal, const pm3r_ref_id_sample *x, size_t n) {
    pm3r_ref_id_fit f;
    char err[512];
    if (pm3r_ref_id_fit_run(nominal, x, n, 0.0, &f, err, sizeof err) != 0) fail_msg("fit: %s", err);
    return f;
}

/* The base parameters of a machine: K p. */
static void base_values(const pm3r_ref_id_base *b, const pm3r_ref_params *p, double out[NP]) {
    double pv[NP];
    assert_int_equal(pm3r_ref_id_vector(p, pv), 0);
    for (int k = 0; k < b->rank; ++k) {
        out[k] = 0.0;
        for (int j = 0; j < NP; ++j) out[k] += b->combination[k][j] * pv[j];
    }
}

enum { kSamples = 1000 };

/* Noise-free torques of a perturbed machine along the excitation: the fit returns the perturbed
 * machine's base parameters to round-off. */
static void check_exact_recovery(const pm3r_ref_params *nominal, const char *which) {
    const pm3r_ref_params truth = perturbed(nominal);
    double cond = 0.0;
    pm3r_ref_trajectory *t = excitation(nominal, 300, &cond);
    static pm3r_ref_id_sample x[kSamples + 1];
    const double quiet[3] = {0.0, 0.0, 0.0};
    const size_t n = measure(&truth, t, kSamples, quiet, x);
    assert_int_equal(n, kSamples + 1); /* the excitation stays where the model has values */
    pm3r_ref_trajectory_free(t);
    const pm3r_ref_id_fit f = run_fit(nominal, x, n);
    double want[NP];
    base_values(&f.base, &truth, want);
    for (int k = 0; k < f.base.rank; ++k)
        if (!(fabs(f.estimate[k] - want[k]) <= 1e-8 * fabs(want[k])))
            fail_msg("%s: base parameter %d (%s): fitted %.15g, true %.15g (rel %.3g)", which, k + 1,
                     pm3r_ref_id_name(f.base.column[k]), f.estimate[k], want[k],
                     fabs(f.estimate[k] - want[k]) / fabs(want[k]));
    printf("%s: condition %.4g (design %.4g), residual rms %.3g %.3g %.3g N*m\n", which, f.condition, cond,
           f.residual_rms[0], f.residual_rms[1], f.residual_rms[2]);
}

static void test_exact_recovery(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    check_exact_recovery(&d, "default");
    check_exact_recovery(&a, "asymmetric");
}

/* ---- the base parameters ---- */

static pm3r_ref_id_base find_base(const pm3r_ref_params *p) {
    pm3r_ref_id_base b;
    char err[256];
    if (pm3r_ref_id_base_find(p, 1, 200, &b, err, sizeof err) != 0) fail_msg("base: %s", err);
    return b;
}

static int chain_col(int i, int k) { return PM3R_REF_ID_CHAIN + 6 * i + k; }

/* Y v at a state, the largest |entry| relative to the largest |Y_ij v_j|. */
static double y_times(const double y[3][NP], const double v[NP]) {
    double worst = 0.0, scale = 0.0;
    for (int i = 0; i < 3; ++i) {
        double sum = 0.0;
        for (int j = 0; j < NP; ++j) {
            sum += y[i][j] * v[j];
            scale = fmax(scale, fabs(y[i][j] * v[j]));
        }
        worst = fmax(worst, fabs(sum));
    }
    return scale > 0.0 ? worst / scale : 0.0;
}

/* The directions of p that no motion reveals, derived by hand:
 *  - per chain, the screw and rotor turn together at 2 pi/lead: e_screw - e_rotor;
 *  - per chain, the strut's mass acts at C_i like the slider's (its first moment and inertia
 *    about C_i hold the rest): e_strut_mass - e_slider_mass;
 *  - a point mass mu_i at each A_i, carried by the strut (mass mu_i, first moment mu_i l_i,
 *    inertia about C_i mu_i l_i^2) or by the platform (inertia mu_i (|a_i|^2 1 - a_i a_i^T))
 *    moves alike, but on the platform its weight acts unless sum mu_i a_i = 0 (the model's
 *    platform has its centre at O'). With the a_i in one plane through O' (the default machine)
 *    mu_i = (a_j x a_k).n for the cyclic (i, j, k) solves it; with the a_i independent (the
 *    asymmetric machine) only mu = 0 does.
 * Returns the count; each has Y v = 0, so K v = 0 for the base set and rank = 30 - count. */
static int null_directions(const pm3r_ref_params *p, double v[8][NP]) {
    int n = 0;
    memset(v, 0, 8 * sizeof v[0]);
    for (int i = 0; i < 3; ++i) {
        v[n][chain_col(i, PM3R_REF_ID_SCREW_INERTIA)] = 1.0;
        v[n++][chain_col(i, PM3R_REF_ID_ROTOR_INERTIA)] = -1.0;
        v[n][chain_col(i, PM3R_REF_ID_STRUT_MASS)] = 1.0;
        v[n++][chain_col(i, PM3R_REF_ID_SLIDER_MASS)] = -1.0;
    }
    const double *a[3] = {p->chain[0].a, p->chain[1].a, p->chain[2].a};
    double nrm[3] = {a[0][1] * a[1][2] - a[0][2] * a[1][1], a[0][2] * a[1][0] - a[0][0] * a[1][2],
                     a[0][0] * a[1][1] - a[0][1] * a[1][0]};
    const double nn = norm3(nrm);
    for (int k = 0; k < 3; ++k) nrm[k] /= nn;
    const double off_plane = fabs(a[2][0] * nrm[0] + a[2][1] * nrm[1] + a[2][2] * nrm[2]);
    if (off_plane > 1e-12) return n;
    double *w = v[n++];
    for (int i = 0; i < 3; ++i) {
        const double *aj = a[(i + 1) % 3], *ak = a[(i + 2) % 3];
        const double c[3] = {aj[1] * ak[2] - aj[2] * ak[1], aj[2] * ak[0] - aj[0] * ak[2], aj[0] * ak[1] - aj[1] * ak[0]};
        const double mu = c[0] * nrm[0] + c[1] * nrm[1] + c[2] * nrm[2];
        const double l = p->chain[i].strut_length, r2 = a[i][0] * a[i][0] + a[i][1] * a[i][1] + a[i][2] * a[i][2];
        w[chain_col(i, PM3R_REF_ID_STRUT_MASS)] = mu;
        w[chain_col(i, PM3R_REF_ID_STRUT_MOMENT)] = mu * l;
        w[chain_col(i, PM3R_REF_ID_STRUT_INERTIA_C)] = mu * l * l;
        /* platform inertia components Ixx, Ixy, Ixz, Iyy, Iyz, Izz of -mu (|a|^2 1 - a a^T) */
        w[0] -= mu * (r2 - a[i][0] * a[i][0]);
        w[1] += mu * a[i][0] * a[i][1];
        w[2] += mu * a[i][0] * a[i][2];
        w[3] -= mu * (r2 - a[i][1] * a[i][1]);
        w[4] += mu * a[i][1] * a[i][2];
        w[5] -= mu * (r2 - a[i][2] * a[i][2]);
    }
    return n;
}

static void check_base_set(const pm3r_ref_params *p, int want_rank, const char *which) {
    const pm3r_ref_id_base b = find_base(p);
    double v[8][NP];
    const int nulls = null_directions(p, v);
    assert_int_equal(nulls, NP - want_rank);
    if (b.rank != want_rank) fail_msg("%s: rank %d, want %d", which, b.rank, want_rank);
    /* Each hand-derived direction is invisible in the torques and in the base parameters. */
    g_rng = 99;
    for (int s = 0; s < 20; ++s) {
        double phi[3], dphi[3], ddphi[3], y[3][NP];
        for (int k = 0; k < 3; ++k) {
            phi[k] = 0.1 * (2.0 * uniform01() - 1.0);
            dphi[k] = 2.0 * (2.0 * uniform01() - 1.0);
            ddphi[k] = 20.0 * (2.0 * uniform01() - 1.0);
        }
        regressor_at(p, phi, dphi, ddphi, y);
        for (int n = 0; n < nulls; ++n)
            if (!(y_times(y, v[n]) < 1e-12)) fail_msg("%s: null direction %d: |Y v| %.3g", which, n, y_times(y, v[n]));
        /* Y p = Y_base (K p) at states the base set was not found from. */
        double pv[NP], base[NP];
        pm3r_ref_id_vector(p, pv);
        base_values(&b, p, base);
        for (int i = 0; i < 3; ++i) {
            double full = 0.0, reduced = 0.0, scale = 0.0;
            for (int j = 0; j < NP; ++j) {
                full += y[i][j] * pv[j];
                scale = fmax(scale, fabs(y[i][j] * pv[j]));
            }
            for (int k = 0; k < b.rank; ++k) reduced += y[i][b.column[k]] * base[k];
            if (!(fabs(full - reduced) <= 1e-12 * scale)) fail_msg("%s: Y p %.17g, Y_base K p %.17g", which, full, reduced);
        }
    }
    for (int n = 0; n < nulls; ++n)
        for (int k = 0; k < b.rank; ++k) {
            double kv = 0.0, scale = 0.0;
            for (int j = 0; j < NP; ++j) {
                kv += b.combination[k][j] * v[n][j];
                scale = fmax(scale, fabs(b.combination[k][j] * v[n][j]));
            }
            if (!(fabs(kv) <= 1e-9 * scale)) fail_msg("%s: base parameter %d sees null direction %d", which, k + 1, n);
        }
    /* The merged partners: the rotor carries screw + rotor and the slider carries the strut's
     * mass (base_set's stated preference), so neither the screw nor a strut mass is a column. */
    for (int i = 0; i < 3; ++i)
        for (int k = 0; k < b.rank; ++k) {
            assert_int_not_equal(b.column[k], chain_col(i, PM3R_REF_ID_SCREW_INERTIA));
            assert_int_not_equal(b.column[k], chain_col(i, PM3R_REF_ID_STRUT_MASS));
        }
    char text[8192];
    assert_true(pm3r_ref_id_base_describe(&b, text, sizeof text) > 0);
    printf("%s: %d base parameters\n%s", which, b.rank, text);
}

static void test_base_set(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    check_base_set(&d, 23, "default");
    check_base_set(&a, 23, "asymmetric");
    /* The asymmetric machine with its attachment points out of one plane through O': the point
     * masses at the A_i can no longer balance, the 24th combination shows (through gravity). */
    pm3r_ref_params b = a;
    b.chain[0].a[2] = 0.03;
    b.chain[1].a[2] = -0.025;
    char err[256];
    if (pm3r_ref_params_check(&b, err, sizeof err) != 0) fail_msg("out of plane: %s", err);
    check_base_set(&b, 24, "asymmetric, A_i out of plane");
}

/* ---- refusals ---- */

static void test_refuses_poor_excitation(void **state) {
    (void)state;
    const pm3r_ref_params p = default_machine();
    pm3r_ref_trajectory *t = NULL;
    char err[512];
    /* yaw only: the tilt inertias are never excited */
    assert_int_equal(pm3r_ref_trajectory_new("yaw_sweep", &t, err, sizeof err), 0);
    static pm3r_ref_id_sample x[kSamples + 1];
    const double quiet[3] = {0.0, 0.0, 0.0};
    const size_t n = measure(&p, t, kSamples, quiet, x);
    pm3r_ref_trajectory_free(t);
    pm3r_ref_id_fit f;
    memset(&f, 0x5a, sizeof f);
    const pm3r_ref_id_fit before = f;
    assert_int_equal(pm3r_ref_id_fit_run(&p, x, n, 0.0, &f, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "condition number"));
    assert_memory_equal(&f, &before, sizeof f); /* nothing written */
    /* coning moves two axes, but yaw only as their by-product: also refused */
    assert_int_equal(pm3r_ref_trajectory_new("coning", &t, err, sizeof err), 0);
    const size_t m = measure(&p, t, kSamples, quiet, x);
    pm3r_ref_trajectory_free(t);
    assert_int_equal(pm3r_ref_id_fit_run(&p, x, m, 0.0, &f, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "condition number"));
    /* too few samples of a good excitation */
    t = excitation(&p, 100, NULL);
    const size_t k = measure(&p, t, 40, quiet, x);
    pm3r_ref_trajectory_free(t);
    assert_int_equal(pm3r_ref_id_fit_run(&p, x, k, 0.0, &f, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "samples"));
    /* a sample the model has no value at, named */
    t = excitation(&p, 100, NULL);
    const size_t j = measure(&p, t, kSamples, quiet, x);
    pm3r_ref_trajectory_free(t);
    /* no torque at all: nothing to weigh the motors by */
    static pm3r_ref_id_sample zero[kSamples + 1];
    memcpy(zero, x, sizeof zero);
    for (size_t s = 0; s < j; ++s) memset(zero[s].tau, 0, sizeof zero[s].tau);
    assert_int_equal(pm3r_ref_id_fit_run(&p, zero, j, 0.0, &f, err, sizeof err), PM3R_REF_ERR_ARG);
    assert_non_null(strstr(err, "all zero"));
    x[17].phi[0] = nan("");
    assert_int_equal(pm3r_ref_id_fit_run(&p, x, j, 0.0, &f, err, sizeof err), PM3R_REF_ERR_NOT_FINITE);
    assert_non_null(strstr(err, "sample 17"));
    x[17].phi[0] = 0.0;
    x[17].tau[1] = HUGE_VAL;
    assert_int_equal(pm3r_ref_id_fit_run(&p, x, j, 0.0, &f, err, sizeof err), PM3R_REF_ERR_NOT_FINITE);
    assert_non_null(strstr(err, "sample 17"));
    assert_memory_equal(&f, &before, sizeof f);
}

/* ---- statistics and prediction ---- */

/* RMS over the coning trajectory of (machine's torque - truth's torque) on each motor, relative
 * to the truth's peak |torque| on that motor; the worst motor. */
static double prediction_error(const pm3r_ref_params *model, const pm3r_ref_params *truth) {
    pm3r_ref_trajectory *t = NULL;
    char err[256];
    assert_int_equal(pm3r_ref_trajectory_new("coning", &t, err, sizeof err), 0);
    const double dur = pm3r_ref_trajectory_duration(t);
    double ss[3] = {0}, peak[3] = {0};
    const int n = 1000;
    for (int s = 0; s <= n; ++s) {
        double phi[3], dphi[3], ddphi[3], dddphi[3], a[3], b[3];
        pm3r_ref_trajectory_sample(t, dur * s / n, phi, dphi, ddphi, dddphi);
        assert_int_equal(reference_torque(model, phi, dphi, ddphi, a), 0);
        assert_int_equal(reference_torque(truth, phi, dphi, ddphi, b), 0);
        for (int i = 0; i < 3; ++i) {
            ss[i] += (a[i] - b[i]) * (a[i] - b[i]);
            peak[i] = fmax(peak[i], fabs(b[i]));
        }
    }
    pm3r_ref_trajectory_free(t);
    double worst = 0.0;
    for (int i = 0; i < 3; ++i) worst = fmax(worst, sqrt(ss[i] / (n + 1)) / peak[i]);
    return worst;
}

/* Torque noise on the excitation's samples: every base parameter's error lies within 4 of its
 * standard deviations, and the identified machine predicts another trajectory's torques within
 * 0.5% of peak (RMS) and at least 5 times closer than the nominal machine. */
static void check_noisy_fit(const pm3r_ref_params *nominal, const char *which) {
    const pm3r_ref_params truth = perturbed(nominal);
    pm3r_ref_trajectory *t = excitation(nominal, 300, NULL);
    enum { kNoisy = 4000 };
    static pm3r_ref_id_sample x[kNoisy + 1];
    const double noise[3] = {0.001, 0.0015, 0.002}; /* N*m (to 0.05% of the 3.8 N*m peak), unequal so that the weights matter */
    g_rng = 2024;
    const size_t n = measure(&truth, t, kNoisy, noise, x);
    pm3r_ref_trajectory_free(t);
    const pm3r_ref_id_fit f = run_fit(nominal, x, n);
    double want[NP];
    base_values(&f.base, &truth, want);
    double worst = 0.0;
    int held = 0;
    for (int k = 0; k < f.base.rank; ++k) {
        if (getenv("PM3R_IDENT_VERBOSE") != NULL)
            printf("  %-28s true %12.5g fitted %12.5g sd %10.3g (%.2f%%)%s\n", pm3r_ref_id_name(f.base.column[k]), want[k],
                   f.estimate[k], f.std_dev[k], 100.0 * f.std_dev[k] / fabs(want[k]), f.held[k] ? " held" : "");
        if (f.held[k]) {
            /* held at nominal because its std dev is too large for its size */
            assert_true(f.estimate[k] == f.nominal[k]);
            assert_true(f.std_dev[k] > PM3R_REF_ID_HELD_RATIO * (fabs(f.nominal[k])));
            ++held;
            continue;
        }
        const double z = fabs(f.estimate[k] - want[k]) / f.std_dev[k];
        worst = fmax(worst, z);
        if (!(z <= 4.0))
            fail_msg("%s: %s: error %.3g = %.2f sigma", which, pm3r_ref_id_name(f.base.column[k]),
                     f.estimate[k] - want[k], z);
    }
    /* The first pass's residual is the noise: sigma within 10% of what was added. */
    for (int i = 0; i < 3; ++i) assert_true(fabs(f.sigma[i] / noise[i] - 1.0) < 0.1);
    pm3r_ref_params model;
    int identified[NP];
    char err[512];
    if (pm3r_ref_id_physical(nominal, &f, &model, identified, err, sizeof err) != 0) fail_msg("physical: %s", err);
    const double e_id = prediction_error(&model, &truth), e_nom = prediction_error(nominal, &truth);
    printf("%s: %d of %d base parameters held at nominal\n", which, held, f.base.rank);
    printf("%s: condition %.4g, worst error %.2f sigma, coning torque error (RMS / peak): identified %.4f%%, "
           "nominal %.4f%% (%.1fx)\n", which, f.condition, worst, 100.0 * e_id, 100.0 * e_nom, e_nom / e_id);
    assert_true(e_id <= 0.005);
    assert_true(e_nom >= 5.0 * e_id);
}

static void test_noisy_fit(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    check_noisy_fit(&d, "default");
    check_noisy_fit(&a, "asymmetric");
}

/* ---- back to a machine ---- */

static void test_physical_and_file(void **state) {
    (void)state;
    const pm3r_ref_params file = load(PM3R_TOP "/host/params/default.json");
    const pm3r_ref_params nominal = default_machine(), truth = perturbed(&nominal);
    pm3r_ref_trajectory *t = excitation(&nominal, 100, NULL);
    static pm3r_ref_id_sample x[kSamples + 1];
    const double quiet[3] = {0.0, 0.0, 0.0};
    const size_t n = measure(&truth, t, kSamples, quiet, x);
    pm3r_ref_trajectory_free(t);
    const pm3r_ref_id_fit f = run_fit(&nominal, x, n);
    pm3r_ref_params m;
    int identified[NP];
    char err[512];
    if (pm3r_ref_id_physical(&nominal, &f, &m, identified, err, sizeof err) != 0) fail_msg("physical: %s", err);
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain *c = &m.chain[i], *cn = &nominal.chain[i], *ct = &truth.chain[i];
        /* the partners keep their nominal values, the carriers take the rest */
        assert_true(c->screw_inertia == cn->screw_inertia);
        assert_int_equal(identified[chain_col(i, PM3R_REF_ID_SCREW_INERTIA)], 0);
        assert_int_equal(identified[chain_col(i, PM3R_REF_ID_ROTOR_INERTIA)], 1);
        assert_close_rel(c->rotor_inertia, ct->screw_inertia + ct->rotor_inertia - cn->screw_inertia, 1e-8);
        assert_true(c->strut_mass == cn->strut_mass);
        assert_int_equal(identified[chain_col(i, PM3R_REF_ID_STRUT_MASS)], 0);
        /* friction is identified on its own */
        assert_close_rel(c->friction_coulomb, ct->friction_coulomb, 1e-8);
        assert_close_rel(c->friction_viscous, ct->friction_viscous, 1e-8);
        /* the geometry is never touched */
        assert_memory_equal(c->a, cn->a, sizeof c->a);
        assert_true(c->lead == cn->lead && c->strut_length == cn->strut_length);
    }
    /* Whatever the split, the physical machine's torques are the truth's. */
    assert_true(prediction_error(&m, &truth) < 1e-9);

    /* The machine file: reloads with the identified values, the rest as the nominal file. */
    const char *out = PM3R_TOP "/build/tests/test_ref_regressor_identified.json";
    if (pm3r_ref_id_write_machine(PM3R_TOP "/host/params/default.json", &m, out, err, sizeof err) != 0)
        fail_msg("write: %s", err);
    const pm3r_ref_params back = load(out);
    assert_memory_equal(back.platform_inertia, m.platform_inertia, sizeof m.platform_inertia);
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain *c = &back.chain[i], *cm = &m.chain[i];
        assert_true(c->strut_mass == cm->strut_mass && c->strut_com == cm->strut_com);
        assert_true(c->strut_inertia_t == cm->strut_inertia_t && c->slider_mass == cm->slider_mass);
        assert_true(c->screw_inertia == cm->screw_inertia && c->rotor_inertia == cm->rotor_inertia);
        assert_true(c->strut_inertia_a == file.chain[i].strut_inertia_a);
        /* A file with friction gets the identified friction; one of the format before it has
         * nowhere to keep it and stays as it was. */
        if (file.chain[i].friction_omega_s > 0.0) assert_true(c->friction_coulomb == cm->friction_coulomb);
        else assert_true(c->friction_coulomb == file.chain[i].friction_coulomb);
    }
    assert_true(back.limits.phi_max == file.limits.phi_max && back.home[2] == file.home[2]);

    /* Non-physical sets are refused with the reason, and nothing is written out. */
    pm3r_ref_id_fit bad = f;
    int slider = -1, ixx = -1;
    for (int k = 0; k < f.base.rank; ++k) {
        if (f.base.column[k] == chain_col(1, PM3R_REF_ID_SLIDER_MASS)) slider = k;
        if (f.base.column[k] == 0) ixx = k;
    }
    assert_true(slider >= 0 && ixx >= 0);
    bad.estimate[slider] = -1.0;
    pm3r_ref_params untouched;
    memset(&untouched, 0x33, sizeof untouched);
    pm3r_ref_params got = untouched;
    assert_int_equal(pm3r_ref_id_physical(&nominal, &bad, &got, identified, err, sizeof err), PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "chains[1].slider.mass"));
    assert_memory_equal(&got, &untouched, sizeof got);
    bad = f;
    bad.estimate[ixx] = -0.01;
    assert_int_equal(pm3r_ref_id_physical(&nominal, &bad, &got, identified, err, sizeof err), PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "platform inertia"));
    /* a machine refused by the parameter checks is not written */
    pm3r_ref_params broken = m;
    broken.chain[2].slider_mass = -0.5;
    assert_int_equal(pm3r_ref_id_write_machine(PM3R_TOP "/host/params/default.json", &broken,
                                               PM3R_TOP "/build/tests/test_ref_regressor_broken.json", err, sizeof err),
                     PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "slider.mass"));
    FILE *fp = fopen(PM3R_TOP "/build/tests/test_ref_regressor_broken.json", "r");
    assert_null(fp);
}

/* ---- the excitation ---- */

static void check_excitation(const pm3r_ref_params *p, const char *which) {
    double c_start = 0.0, c_opt = 0.0;
    pm3r_ref_trajectory *t0 = excitation(p, 1, &c_start), *t = excitation(p, 300, &c_opt);
    /* the search improves on its start and stays below the fit's bound */
    assert_true(c_opt < c_start);
    assert_true(c_opt < PM3R_REF_ID_CONDITION_MAX);
    const double dur = pm3r_ref_trajectory_duration(t);
    assert_true(fabs(dur - 5.0) < 1e-12);
    /* at rest at home at both ends */
    for (int e = 0; e < 2; ++e) {
        double phi[3], dphi[3], ddphi[3], dddphi[3];
        pm3r_ref_trajectory_sample(t, e * dur, phi, dphi, ddphi, dddphi);
        for (int k = 0; k < 3; ++k) {
            assert_true(fabs(phi[k] - p->home[k]) < 1e-12);
            assert_true(fabs(dphi[k]) < 1e-12 && fabs(ddphi[k]) < 1e-12 && fabs(dddphi[k]) < 1e-12);
        }
    }
    /* the same just inside the ends (continuity: the series itself is at rest there) */
    double phi[3], dphi[3], ddphi[3], dddphi[3];
    pm3r_ref_trajectory_sample(t, 1e-6, phi, dphi, ddphi, dddphi);
    for (int k = 0; k < 3; ++k) assert_true(fabs(phi[k] - p->home[k]) < 1e-9 && fabs(dphi[k]) < 1e-6);
    /* every 0.5 ms: the guard accepts (limits, strokes, indices) and the torques stay within peak */
    double moved[3] = {0};
    for (int s = 0; s <= 10000; ++s) {
        pm3r_ref_input in;
        memset(&in, 0, sizeof in);
        pm3r_ref_trajectory_sample(t, dur * s / 10000, in.phi, in.dphi, in.ddphi, in.dddphi);
        pm3r_ref_output o;
        char err[256];
        if (pm3r_ref_evaluate(p, PM3R_REF_MAP_EXACT, &in, &o, err, sizeof err) != 0) fail_msg("%s: %s", which, err);
        if (o.guard != 0) fail_msg("%s: t = %g: guard %d", which, dur * s / 10000, o.guard);
        double tau[3];
        assert_int_equal(reference_torque(p, in.phi, in.dphi, in.ddphi, tau), 0);
        for (int i = 0; i < 3; ++i) {
            assert_true(fabs(tau[i]) <= p->chain[i].torque_peak);
            moved[i] = fmax(moved[i], fabs(in.phi[i] - p->home[i]));
        }
    }
    for (int k = 0; k < 3; ++k) assert_true(moved[k] > 0.02); /* every axis moves */
    /* deterministic: the same options give the same trajectory */
    pm3r_ref_trajectory *again = excitation(p, 300, NULL);
    double a[4][3], b[4][3];
    pm3r_ref_trajectory_sample(t, 1.2345, a[0], a[1], a[2], a[3]);
    pm3r_ref_trajectory_sample(again, 1.2345, b[0], b[1], b[2], b[3]);
    assert_memory_equal(a, b, sizeof a);
    printf("%s: excitation condition %.4g (start %.4g), largest |phi - home| %.3f %.3f %.3f rad\n", which, c_opt,
           c_start, moved[0], moved[1], moved[2]);
    pm3r_ref_trajectory_free(again);
    pm3r_ref_trajectory_free(t);
    pm3r_ref_trajectory_free(t0);
}

static void test_excitation(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    check_excitation(&d, "default");
    check_excitation(&a, "asymmetric");
    /* bad options are refused */
    pm3r_ref_excitation_options o = {5.0, 2, 1, 10};
    pm3r_ref_trajectory *t = NULL;
    char err[256];
    assert_int_not_equal(pm3r_ref_excitation_new(&d, &o, &t, NULL, err, sizeof err), 0);
    assert_null(t);
    assert_non_null(strstr(err, "harmonics"));
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_regressor_matches_inverse_dynamics),
               cmocka_unit_test(test_base_set),
               cmocka_unit_test(test_exact_recovery),
               cmocka_unit_test(test_refuses_poor_excitation),
               cmocka_unit_test(test_noisy_fit),
               cmocka_unit_test(test_physical_and_file),
               cmocka_unit_test(test_excitation))
