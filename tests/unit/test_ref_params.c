/* test_ref_params.c: the reference's parameter files, trajectory files and energy quadrature:
 * each bad input refused with a message that names the key (or the line) and the reason. */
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

#include "pm3r_ref.h"

static char *read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    if (f == NULL) fail_msg("cannot read %s", path);
    static char buf[1 << 16];
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = '\0';
    return buf;
}

/* `text` with the first occurrence of `from` replaced by `to` (in a static buffer). */
static const char *replaced(const char *text, const char *from, const char *to) {
    static char out[2][1 << 16];
    static int which;
    char *dst = out[which ^= 1];
    const char *hit = strstr(text, from);
    if (hit == NULL) fail_msg("'%s' is not in the text", from);
    size_t head = (size_t)(hit - text);
    snprintf(dst, sizeof out[0], "%.*s%s%s", (int)head, text, to, hit + strlen(from));
    return dst;
}

/* The default file with the first occurrence of `from` replaced by `to`. */
static const char *edited(const char *from, const char *to) {
    return replaced(read_text(PM3R_TOP "/host/params/default.json"), from, to);
}

/* Refused with PM3R_REF_ERR_PARAM, a message holding each of the given fragments, and the
 * output struct untouched. */
static void assert_refused(const char *json, const char *key, const char *why) {
    pm3r_ref_params p;
    memset(&p, 0x5a, sizeof p);
    pm3r_ref_params before = p;
    char err[512];
    int rc = pm3r_ref_params_parse(json, &p, err, sizeof err);
    if (rc != PM3R_REF_ERR_PARAM) fail_msg("expected a refusal for %s (%s), got %d", key, why, rc);
    if (strstr(err, key) == NULL || strstr(err, why) == NULL)
        fail_msg("message '%s' should name '%s' and say '%s'", err, key, why);
    assert_memory_equal(&p, &before, sizeof p);
}

static void test_default_file_loads(void **state) {
    (void)state;
    pm3r_ref_params p;
    char err[256];
    assert_int_equal(pm3r_ref_params_load(PM3R_TOP "/host/params/default.json", &p, err, sizeof err), 0);
    /* spot checks against docs/model.md's default machine */
    assert_true(p.h[2] == 0.30 && p.chain[1].strut_length == 0.25 && p.chain[2].lead == 0.005);
    assert_true(p.gravity[2] == -9.81 && p.platform_inertia[2][2] == 0.09);
    assert_int_equal(pm3r_ref_params_check(&p, err, sizeof err), 0);
}

static void test_bad_files(void **state) {
    (void)state;
    assert_refused("{ not json", "not valid JSON", "parse");
    assert_refused(edited("\"mass\": 8.0", "\"mas\": 8.0"), "platform.mas", "unknown key");
    /* A key with a NUL (JSON \u0000) is named escaped, not cut to an empty message (found by
     * tests/fuzz/fuzz_params). */
    assert_refused(edited("\"mass\": 8.0", "\"mass\": 8.0, \"\\u0000x\": 1"), "platform.\\u0000x: unknown key",
                   "unknown key");
    assert_refused(edited("\"gravity\": [0.0, 0.0, -9.81],", ""), "gravity", "missing");
    assert_refused(edited("\"mass\": 8.0", "\"mass\": \"8\""), "platform.mass", "expected a number");
    assert_refused(edited("\"mass\": 8.0", "\"mass\": 0"), "platform.mass", "must be positive");
    assert_refused(edited("\"mass\": 1.2", "\"mass\": -1.2"), "chains[0].slider.mass", "must be positive");
    assert_refused(edited("\"length\": 0.25", "\"length\": 0"), "chains[0].strut.length", "must be positive");
    assert_refused(edited("\"lead\": 0.005", "\"lead\": -0.005"), "chains[0].screw.lead", "must be positive");
    assert_refused(edited("\"center\": [0.0, 0.0, 0.30]", "\"center\": [0.0, 0.30]"), "platform.center",
                   "array of 3");
    assert_refused(edited("\"e\": [0.0, 0.0, 1.0]", "\"e\": [0.0, 0.1, 1.0]"), "chains[0].e", "unit vector");
    assert_refused(edited("\"stroke\": [0.0, 0.12]", "\"stroke\": [0.12, 0.0]"), "chains[0].slider.stroke",
                   "min < max");
    assert_refused(edited("\"com\": 0.125", "\"com\": 0.3"), "chains[0].strut.com", "between");
    /* (0, l), open, as the cores require: both ends refused (l = 0.25 m), 1 um inside each
     * taken */
    for (int k = 0; k < 2; ++k) {
        pm3r_ref_params p;
        char err[512];
        const char *json = edited("\"com\": 0.125", k ? "\"com\": 0.249999" : "\"com\": 0.000001");
        assert_int_equal(pm3r_ref_params_parse(json, &p, err, sizeof err), 0);
    }
    assert_refused(edited("\"com\": 0.125", "\"com\": 0.25"), "chains[0].strut.com", "between");
    assert_refused(edited("\"com\": 0.125", "\"com\": 0.0"), "chains[0].strut.com", "positive");
    assert_refused(edited("\"inertia\": [[0.05, 0.0, 0.0]", "\"inertia\": [[0.05, 0.01, 0.0]"),
                   "platform.inertia", "symmetric");
    assert_refused(edited("\"direct_index_min\": 0.1", "\"direct_index_min\": 1.5"),
                   "limits.direct_index_min", "(0, 1)");
    /* A strut too short to span chain 1's 0.05 m gap at home: the home pose cannot be assembled. */
    assert_refused(edited("\"length\": 0.25, \"mass\": 0.6, \"com\": 0.125", "\"length\": 0.04, \"mass\": 0.6, \"com\": 0.02"),
                   "home", "cannot be assembled");
    /* The home pose is reachable but its slider is past a stroke set too short. */
    assert_refused(edited("\"stroke\": [0.0, 0.12]", "\"stroke\": [0.06, 0.12]"), "home", "stroke");
    /* docs/model.md's radial layout, with the joints C_i offset radially (d_1 = -0.03 n_1): every
     * strut then lies in a plane through the z axis at home, and yaw is a direct singularity. */
    const char *radial = edited("\"d\": [-0.05, -0.08, 0.0]", "\"d\": [0.0, -0.03, 0.0]");
    radial = replaced(radial, "\"d\": [0.094282032302755, -0.003301270189222, 0.0]",
                      "\"d\": [0.025980762113533, 0.015, 0.0]");
    radial = replaced(radial, "\"d\": [-0.044282032302755, 0.083301270189222, 0.0]",
                      "\"d\": [-0.025980762113533, 0.015, 0.0]");
    assert_refused(radial, "home", "direct singularity");
    assert_refused(edited("\"chains\": [", "\"chains\": 3, \"x\": ["), "x", "unknown key");
    /* friction (the first chain's): the block replaced, what the error names, what it says */
    const char *fr = "\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5}";
    static const struct {
        const char *to, *path, *said;
    } friction[] = {
        {"\"friction\": {\"coulomb\": -0.01, \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5}",
         "chains[0].friction.coulomb", "must not be negative"},
        {"\"friction\": {\"coulomb\": 0.04, \"viscous\": -1e-6, \"smoothing_speed\": 0.5}",
         "chains[0].friction.viscous", "must not be negative"},
        {"\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 0}",
         "chains[0].friction.smoothing_speed", "must be positive"},
        {"\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 1e999}",
         "not valid JSON", "1e999"}, /* JSON has no infinity: an overflow is refused as text */
        {"\"friction\": {\"coulomb\": \"0.04\", \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5}",
         "chains[0].friction.coulomb", "expected a number"},
        {"\"friction\": {\"coulomb\": 0.04, \"smoothing_speed\": 0.5}",
         "chains[0].friction.viscous", "missing"},
        {"\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5, \"stiction\": 0.1}",
         "chains[0].friction.stiction", "unknown key"},
        {"\"friction\": [0.04, 2.0e-4, 0.5]", "chains[0].friction", "expected an object"},
    };
    for (size_t k = 0; k < sizeof friction / sizeof friction[0]; ++k) {
        assert_refused(edited(fr, friction[k].to), friction[k].path, friction[k].said);
    }
    assert_refused(edited(",\n      " "\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5}", ""), "chains[0].friction", "missing");
}

/* Frictionless chains are a machine the format allows (coulomb = viscous = 0). */
static void test_zero_friction_allowed(void **state) {
    (void)state;
    pm3r_ref_params p;
    char err[256];
    const char *json = edited("\"friction\": {\"coulomb\": 0.04, \"viscous\": 2.0e-4, \"smoothing_speed\": 0.5}",
                              "\"friction\": {\"coulomb\": 0, \"viscous\": 0, \"smoothing_speed\": 2.5}");
    assert_int_equal(pm3r_ref_params_parse(json, &p, err, sizeof err), 0);
    assert_true(p.chain[0].friction_coulomb == 0.0 && p.chain[0].friction_viscous == 0.0 &&
                p.chain[0].friction_omega_s == 2.5);
    assert_true(p.chain[1].friction_coulomb == 0.04 && p.chain[1].friction_viscous == 2.0e-4 &&
                p.chain[1].friction_omega_s == 0.5);
    /* and by hand: a negative or non-finite value is refused by the check as well */
    p.chain[2].friction_viscous = -1.0;
    assert_int_equal(pm3r_ref_params_check(&p, err, sizeof err), PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "chains[2].friction.viscous"));
    p.chain[2].friction_viscous = 2.0e-4;
    p.chain[2].friction_omega_s = HUGE_VAL;
    assert_int_equal(pm3r_ref_params_check(&p, err, sizeof err), PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "not finite"));
}

static void test_missing_file(void **state) {
    (void)state;
    pm3r_ref_params p;
    char err[256];
    assert_int_equal(pm3r_ref_params_load("/nonexistent/machine.json", &p, err, sizeof err), PM3R_REF_ERR_PARAM);
    assert_non_null(strstr(err, "/nonexistent/machine.json"));
}

/* Trajectory files: a coning trajectory written at 200 Hz and read back is the same curve to the
 * interpolation error between rows (septic Hermite: error ~ h^8 phi^(8), here < 1e-12 rad), with
 * derivatives that are those of the interpolated curve. */
static void write_coning_file(const char *path, double rate, double duration) {
    pm3r_ref_trajectory *t = NULL;
    assert_int_equal(pm3r_ref_trajectory_new("coning", &t, NULL, 0), 0);
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f, "t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,dddphi_x,dddphi_y,dddphi_z\n");
    for (int k = 0; k <= (int)(rate * duration); ++k) {
        double d[4][3];
        double time = k / rate;
        pm3r_ref_trajectory_sample(t, time, d[0], d[1], d[2], d[3]);
        fprintf(f, "%.17g", time);
        for (int n = 0; n < 4; ++n)
            for (int c = 0; c < 3; ++c) fprintf(f, ",%.17g", d[n][c]);
        fprintf(f, "\n");
    }
    fclose(f);
    pm3r_ref_trajectory_free(t);
}

static void test_trajectory_file_round_trip(void **state) {
    (void)state;
    char path[] = "/tmp/pm3r-traj-XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    write_coning_file(path, 200.0, 1.0);
    pm3r_ref_trajectory *file = NULL, *exact = NULL;
    char err[256];
    assert_int_equal(pm3r_ref_trajectory_new(path, &file, err, sizeof err), 0);
    assert_int_equal(pm3r_ref_trajectory_new("coning", &exact, NULL, 0), 0);
    assert_true(fabs(pm3r_ref_trajectory_duration(file) - 1.0) < 1e-12);
    double worst[4] = {0};
    for (int k = 0; k < 997; ++k) {
        double time = 0.001 * k + 0.0003; /* off the rows */
        double a[4][3], b[4][3];
        pm3r_ref_trajectory_sample(file, time, a[0], a[1], a[2], a[3]);
        pm3r_ref_trajectory_sample(exact, time, b[0], b[1], b[2], b[3]);
        for (int n = 0; n < 4; ++n)
            for (int c = 0; c < 3; ++c) worst[n] = fmax(worst[n], fabs(a[n][c] - b[n][c]));
    }
    /* derivative n of a 0.15 rad, 2 pi rad/s sine is at most 0.15 (2 pi)^n */
    assert_true(worst[0] < 1e-12);
    assert_true(worst[1] < 1e-9);
    assert_true(worst[2] < 1e-7);
    assert_true(worst[3] < 1e-5);
    pm3r_ref_trajectory_free(file);
    pm3r_ref_trajectory_free(exact);
    remove(path);
}

static void assert_bad_trajectory(const char *content, const char *fragment) {
    char path[] = "/tmp/pm3r-bad-XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    FILE *f = fdopen(fd, "w");
    fputs(content, f);
    fclose(f);
    pm3r_ref_trajectory *t = (pm3r_ref_trajectory *)&fd; /* must be reset to NULL on failure */
    char err[512];
    assert_int_equal(pm3r_ref_trajectory_new(path, &t, err, sizeof err), PM3R_REF_ERR_TRAJECTORY);
    assert_null(t);
    if (strstr(err, fragment) == NULL) fail_msg("message '%s' should say '%s'", err, fragment);
    remove(path);
}

static void test_bad_trajectory_files(void **state) {
    (void)state;
    const char *head = "t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,dddphi_x,dddphi_y,dddphi_z\n";
    const char *row0 = "0,0,0,0,0,0,0,0,0,0,0,0,0\n";
    char buf[1024];
    assert_bad_trajectory("", "empty file");
    assert_bad_trajectory("t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,dddphi_x,dddphi_y,jerk\n",
                          ":1: header");
    /* The header and a first row of zeros, then this third row (none: "") and what the error
     * says. */
    static const struct {
        const char *third, *said;
    } rows[] = {
        {"0.01,0,0,0,0,0,0,0,0,0,0,0\n", ":3: expected 13"},
        {"0.01,0,zero,0,0,0,0,0,0,0,0,0,0\n", ":3: column phi_y is not a finite number"},
        {"0.01,0,nan,0,0,0,0,0,0,0,0,0,0\n", ":3: column phi_y"},
        {"0,0,0,0,0,0,0,0,0,0,0,0,0\n", ":3: t must increase"}, /* the first row again */
        {"", "at least two rows"},
        /* Bounds under which every sample is finite (found by tests/fuzz/fuzz_trajectory). */
        {"1e200,0,0,0,0,0,0,0,0,0,0,0,0\n", ":3: column t is beyond +-1e6 s"},
        {"1,0,0,0,0,0,0,0,0,-2e9,0,0,0\n", ":3: column ddphi_z is beyond +-1e9"},
        {"1e-7,0,0,0,0,0,0,0,0,0,0,0,0\n", ":3: rows less than 1 us apart"},
    };
    for (size_t k = 0; k < sizeof rows / sizeof rows[0]; ++k) {
        snprintf(buf, sizeof buf, "%s%s%s", head, row0, rows[k].third);
        assert_bad_trajectory(buf, rows[k].said);
    }
    pm3r_ref_trajectory *t = NULL;
    char err[512];
    assert_int_equal(pm3r_ref_trajectory_new("wobble", &t, err, sizeof err), PM3R_REF_ERR_TRAJECTORY);
    assert_non_null(strstr(err, "unknown trajectory 'wobble'"));
    assert_int_equal(pm3r_ref_trajectory_new("random_sines:x1", &t, err, sizeof err), PM3R_REF_ERR_TRAJECTORY);
}

/* Seeds: the same seed gives the same trajectory, another seed another one. */
static void test_random_sines_seeded(void **state) {
    (void)state;
    pm3r_ref_trajectory *a = NULL, *b = NULL, *c = NULL;
    assert_int_equal(pm3r_ref_trajectory_new("random_sines:42", &a, NULL, 0), 0);
    assert_int_equal(pm3r_ref_trajectory_new("random_sines:42", &b, NULL, 0), 0);
    assert_int_equal(pm3r_ref_trajectory_new("random_sines:43", &c, NULL, 0), 0);
    double pa[4][3], pb[4][3], pc[4][3];
    pm3r_ref_trajectory_sample(a, 1.234, pa[0], pa[1], pa[2], pa[3]);
    pm3r_ref_trajectory_sample(b, 1.234, pb[0], pb[1], pb[2], pb[3]);
    pm3r_ref_trajectory_sample(c, 1.234, pc[0], pc[1], pc[2], pc[3]);
    assert_memory_equal(pa, pb, sizeof pa);
    assert_true(fabs(pa[0][0] - pc[0][0]) > 1e-6);
    pm3r_ref_trajectory_free(a);
    pm3r_ref_trajectory_free(b);
    pm3r_ref_trajectory_free(c);
}

/* Energy by the trapezoid rule, on cases integrated by hand: P = t on [0, 1] (exact for a linear
 * integrand): 1/2 J; P = t - 1/2 with the node at the crossing: no-regeneration work 1/8 J;
 * a constant torque of -2 N*m has peak and RMS 2 N*m. */
static void test_energy_quadrature(void **state) {
    (void)state;
    enum { N = 11 };
    double t[N], power[3 * N], tau[3 * N];
    for (int k = 0; k < N; ++k) {
        t[k] = k / 10.0;
        power[3 * k + 0] = t[k];
        power[3 * k + 1] = t[k] - 0.5;
        power[3 * k + 2] = -3.0;
        tau[3 * k + 0] = -2.0;
        tau[3 * k + 1] = t[k];
        tau[3 * k + 2] = 0.0;
    }
    pm3r_ref_energy e;
    assert_int_equal(pm3r_ref_energy_compute(t, power, tau, N, &e), 0);
    assert_true(fabs(e.work[0] - 0.5) < 1e-15 && fabs(e.work_no_regen[0] - 0.5) < 1e-15);
    assert_true(fabs(e.work[1] - 0.0) < 1e-15 && fabs(e.work_no_regen[1] - 0.125) < 1e-15);
    assert_true(fabs(e.work[2] + 3.0) < 1e-15 && e.work_no_regen[2] == 0.0);
    assert_true(e.tau_peak[0] == 2.0 && fabs(e.tau_rms[0] - 2.0) < 1e-15);
    /* RMS of tau = t on [0, 1] by the trapezoid rule on t^2 with h = 0.1: 1/3 + h^2/6 */
    assert_true(fabs(e.tau_rms[1] - sqrt(1.0 / 3.0 + 0.01 / 6.0)) < 1e-14);
    assert_true(e.power_peak[2] == 3.0);
    assert_int_equal(pm3r_ref_energy_compute(t, power, tau, 0, &e), PM3R_REF_ERR_ARG);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_default_file_loads),
        cmocka_unit_test(test_bad_files),
        cmocka_unit_test(test_zero_friction_allowed),
        cmocka_unit_test(test_missing_file),
        cmocka_unit_test(test_trajectory_file_round_trip),
        cmocka_unit_test(test_bad_trajectory_files),
        cmocka_unit_test(test_random_sines_seeded),
        cmocka_unit_test(test_energy_quadrature),
    };
    return cmocka_run_group_tests_name("reference inputs", tests, NULL, NULL);
}
