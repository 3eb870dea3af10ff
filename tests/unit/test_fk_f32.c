/* test_fk_f32.c: the float core's forward kinematics (pm3r_fk_f32) against the reference's
 * (pm3r_ref_forward_kinematics, double precision, its own Newton on its own model) on the
 * default and the asymmetric machine. The slider travels q come from the reference's inverse
 * kinematics at known orientations, so the expected answer is that orientation, which both
 * forward solvers must find; the core must also agree with the reference's forward solution
 * from the same start. Tolerances: q to 1e-7 m (the float core's q tolerance), which through
 * dq/dphi of about 0.1 m/rad is about 1e-6 rad (see kTolPhi). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "params_f32.h"
#include "pm3r/pm3r_core_f32.h"
#include "pm3r_ref.h"
#include "test_main.h"

static const float kTolQ = 1e-7f;   /* m, the Newton tolerance given to the core */
/* rad: where q is least sensitive (pure yaw on asymmetric.json, about 0.02 m/rad) the q
 * tolerance allows about 5e-6 rad; the orientation check allows 2e-5 rad and the q check below
 * holds the core's answer to the reference's own model at 2e-7 m (tolerance plus rounding). */
static const double kTolPhi = 2e-5;
static const double kTolQResidual = 2e-7; /* m */

typedef struct fx {
    pm3r_ref_params ref;
    pm3r_instance_f32 S;
} fx;

static int load(fx *f, const char *name)
{
    char path[1024], err[256];
    snprintf(path, sizeof path, "%s/host/params/%s", PM3R_TOP, name);
    if (pm3r_ref_params_load(path, &f->ref, err, sizeof err) != 0) {
        fprintf(stderr, "%s\n", err);
        return -1;
    }
    pm3r_params_f32 p;
    pm3r_params_f32_from_ref(&f->ref, &p);
    return pm3r_init_f32(&f->S, &p) == PM3R_OK ? 0 : -1;
}

/* The reference's q at phi (its inverse kinematics). */
static void ref_q(const fx *f, const double phi[3], double q[3])
{
    pm3r_ref_input in;
    memset(&in, 0, sizeof in);
    memcpy(in.phi, phi, sizeof in.phi);
    pm3r_ref_output out;
    char err[256];
    assert_int_equal(pm3r_ref_evaluate(&f->ref, PM3R_REF_MAP_EXACT, &in, &out, err, sizeof err), 0);
    memcpy(q, out.q, sizeof out.q);
}

/* Orientations across the workspace: home, each axis alone, and mixed ones (rad). */
static const double kPoses[][3] = {
    {0.0, 0.0, 0.0},     {0.1, 0.0, 0.0},     {0.0, -0.1, 0.0},   {0.0, 0.0, 0.3},
    {0.05, 0.05, 0.05},  {-0.12, 0.08, -0.2}, {0.15, -0.1, 0.25}, {-0.02, -0.15, 0.1},
    {0.1, 0.1, -0.35},   {0.0, 0.12, 0.0},
};

static void check_machine(const char *name)
{
    fx f;
    assert_int_equal(load(&f, name), 0);
    int checked = 0;
    for (size_t k = 0; k < sizeof kPoses / sizeof kPoses[0]; ++k) {
        const double *phi_true = kPoses[k];
        double q[3];
        ref_q(&f, phi_true, q);
        /* the reference's forward kinematics from home */
        const double start[3] = {0.0, 0.0, 0.0};
        double phi_ref[3];
        int it_ref = 0;
        char err[256];
        const int rr = pm3r_ref_forward_kinematics(&f.ref, q, start, 1e-12, 50, phi_ref, &it_ref,
                                                   err, sizeof err);
        /* the core's, from home and from a start near the answer (as the component tracks) */
        const float qf[3] = {(float)q[0], (float)q[1], (float)q[2]};
        const float startf[3] = {0.0f, 0.0f, 0.0f};
        const float nearf[3] = {(float)(phi_true[0] + 1e-3), (float)(phi_true[1] - 1e-3),
                                (float)(phi_true[2] + 1e-3)};
        float phi_c[3], phi_n[3];
        int it_c = -1, it_n = -1;
        pm3r_status cs = PM3R_OK;
        const pm3r_fk_status rc = pm3r_fk_f32(&f.S, qf, startf, kTolQ, phi_c, &it_c, &cs);
        const pm3r_fk_status rn = pm3r_fk_f32(&f.S, qf, nearf, kTolQ, phi_n, &it_n, NULL);
        if (rr != 0) {
            /* a pose the reference's guard-free Newton cannot reach from home is no check of
             * the core; none of these poses is one (each case below must count) */
            fail_msg("%s pose %zu: reference FK failed: %s", name, k, err);
        }
        assert_int_equal(rc, PM3R_FK_OK);
        assert_int_equal(rn, PM3R_FK_OK);
        assert_int_equal(cs, PM3R_OK);
        assert_true(it_c >= 0 && it_c <= PM3R_FK_MAX_ITER);
        assert_true(it_n >= 1 && it_n <= it_c + 1); /* the near start needs some steps too */
        for (int i = 0; i < 3; ++i) {
            assert_true(fabs(phi_ref[i] - phi_true[i]) < 1e-9);
            if (fabs((double)phi_c[i] - phi_ref[i]) > kTolPhi ||
                fabs((double)phi_n[i] - phi_ref[i]) > kTolPhi) {
                fail_msg("%s pose %zu axis %d: core %.9g / %.9g, reference %.9g", name, k, i,
                         (double)phi_c[i], (double)phi_n[i], phi_ref[i]);
            }
        }
        /* the core's answer, put through the reference's inverse kinematics, gives q back */
        const double phi_cd[3] = {(double)phi_c[0], (double)phi_c[1], (double)phi_c[2]};
        double q_back[3];
        ref_q(&f, phi_cd, q_back);
        for (int i = 0; i < 3; ++i) {
            if (fabs(q_back[i] - q[i]) > kTolQResidual) {
                fail_msg("%s pose %zu chain %d: q(core's phi) %.10g, q %.10g", name, k, i,
                         q_back[i], q[i]);
            }
        }
        ++checked;
    }
    assert_int_equal(checked, (int)(sizeof kPoses / sizeof kPoses[0]));
}

static void test_default_against_reference(void **state)
{
    (void)state;
    check_machine("default.json");
}

static void test_asymmetric_against_reference(void **state)
{
    (void)state;
    check_machine("asymmetric.json");
}

/* Refusals: phi untouched, each with its code. */
static void test_refusals(void **state)
{
    (void)state;
    fx f;
    assert_int_equal(load(&f, "default.json"), 0);
    const double home[3] = {0.0, 0.0, 0.0};
    double qd[3];
    ref_q(&f, home, qd);
    const float q[3] = {(float)qd[0], (float)qd[1], (float)qd[2]};
    const float start[3] = {0.0f, 0.0f, 0.0f};
    float phi[3] = {7.0f, 7.0f, 7.0f};
    pm3r_status cs = PM3R_OK;
    const float nan_q[3] = {q[0], NAN, q[2]};
    assert_int_equal(pm3r_fk_f32(&f.S, nan_q, start, kTolQ, phi, NULL, &cs), PM3R_FK_BAD_INPUT);
    assert_int_equal(pm3r_fk_f32(&f.S, q, start, 0.0f, phi, NULL, &cs), PM3R_FK_BAD_INPUT);
    assert_int_equal(pm3r_fk_f32(&f.S, q, start, -1e-7f, phi, NULL, &cs), PM3R_FK_BAD_INPUT);
    /* a start beyond phi_max (0.5 rad): the inverse kinematics refuses the first iterate */
    const float far[3] = {0.6f, 0.0f, 0.0f};
    assert_int_equal(pm3r_fk_f32(&f.S, q, far, kTolQ, phi, NULL, &cs), PM3R_FK_REFUSED);
    assert_int_equal(cs, PM3R_ERR_INPUT_LIMIT);
    /* one slider beyond its stroke (stroke_max 0.12 m on the default machine): no orientation
     * gives it; Newton walks out of the workspace or fails to converge, never answers */
    const float out_q[3] = {q[0], 0.2f, q[2]};
    const pm3r_fk_status ro = pm3r_fk_f32(&f.S, out_q, start, kTolQ, phi, NULL, &cs);
    assert_true(ro == PM3R_FK_REFUSED || ro == PM3R_FK_NO_CONVERGENCE);
    /* a tolerance below what float can reach (1e-15 m against q's 7e-9 m ulp) at a pose off
     * home: the iteration cap ends it */
    const double pose[3] = {0.15, -0.1, 0.25};
    double qp[3];
    ref_q(&f, pose, qp);
    const float qpf[3] = {(float)qp[0], (float)qp[1], (float)qp[2]};
    assert_int_equal(pm3r_fk_f32(&f.S, qpf, start, 1e-15f, phi, NULL, &cs), PM3R_FK_NO_CONVERGENCE);
    for (int i = 0; i < 3; ++i) {
        assert_true(phi[i] == 7.0f);
    }
    assert_non_null(pm3r_fk_status_str(PM3R_FK_NO_CONVERGENCE));
    assert_string_equal(pm3r_fk_status_str((pm3r_fk_status)5), "unknown forward-kinematics status");
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_default_against_reference),
               cmocka_unit_test(test_asymmetric_against_reference),
               cmocka_unit_test(test_refusals))
