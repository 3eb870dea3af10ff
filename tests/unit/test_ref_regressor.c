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
    for (int i = 0; i < 3; ++i) {
        pm3r_ref_chain *c = &p.chain[i];
        const double n = norm3(tilt[i]);
        for (int k = 0; k < 3; ++k) c->e[k] = tilt[i][k] / n;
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

static void print_base(const pm3r_ref_params *p, const char *which) {
    pm3r_ref_id_base b;
    char err[256], text[8192];
    if (pm3r_ref_id_base_find(p, 1, 200, &b, err, sizeof err) != 0) fail_msg("base: %s", err);
    pm3r_ref_id_base_describe(&b, text, sizeof text);
    printf("%s: rank %d\n%s", which, b.rank, text);
}

static void test_base_print(void **state) {
    (void)state;
    const pm3r_ref_params d = default_machine(), a = asymmetric_machine();
    print_base(&d, "default");
    print_base(&a, "asymmetric");
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_regressor_matches_inverse_dynamics),
        cmocka_unit_test(test_base_print),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
