/* test_vectors_q31.c: the fixed-point core against the reference model over every built-in
 * trajectory of the default machine, through both paths, in-process; plus an external wrench,
 * and the raw vector files the QEMU runner uses, written and read back through a host stand-in
 * for it.
 *
 * Every expected value is the reference's (host/include/pm3r_ref.h, evaluated in double at the
 * same inputs); the comparator and the q31 tolerances are tests/support/vectors.c's
 * (pm3r_vec_tol_q31: q within 5e-7 m, rates within 1e-4 of their peak, torques and every part
 * within 1e-3 of the peak torque). The inputs reach the core rounded to its Q formats, as they
 * would on a target. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "params_q31.h"
#include "pm3r/pm3r_core_q31.h"
#include "test_main.h"
#include "vec_case.h"
#include "vectors.h"

/* 1 kHz, a drive's feedforward rate, as for the float core. */
#define RATE_HZ 1000.0

typedef struct fixture {
    pm3r_ref_params ref;
    pm3r_instance_q31 S;
    const char *file_stem; /* where the vector files go: next to this program */
} fixture;

static int setup(void **state)
{
    fixture *fx = calloc(1, sizeof *fx);
    if (fx == NULL) {
        return -1;
    }
    pm3r_params_q31 p;
    char err[256];
    if (pm3r_vec_load_params(PM3R_TOP, PM3R_VEC_DEFAULT_PARAMS, &fx->ref) != 0
        || pm3r_params_q31_from_ref(&fx->ref, &p, err, sizeof err) != 0
        || pm3r_init_q31(&fx->S, &p) != PM3R_OK) {
        free(fx);
        return -1;
    }
    fx->file_stem = pm3r_test_argv0;
    *state = fx;
    return 0;
}

static int teardown(void **state)
{
    free(*state);
    return 0;
}

/* Both paths of the fixed-point core on one vector record (vec_case.h). */
static void step(const void *core, const void *input, int has_wrench, void *output)
{
    const pm3r_vec_input_q31 *in = input;
    pm3r_vec_output_q31 *out = output;
    const pm3r_wrench_q31 *ext = has_wrench ? &in->wrench : NULL;
    out->status_full = pm3r_ff_step_full_q31(core, &in->setpoint, ext, &out->full);
    out->status_fast = pm3r_ff_step_q31(core, &in->setpoint, ext, &out->fast);
}

static const pm3r_vec_variant variant = {
    .tol = &pm3r_vec_tol_q31, .input_size = sizeof(pm3r_vec_input_q31),
    .output_size = sizeof(pm3r_vec_output_q31), .to_input = pm3r_vec_to_input_q31,
    .step = step, .from_output = pm3r_vec_from_output_q31,
};

static void check_trajectory(const fixture *fx, const char *name, const pm3r_vec_wrench *w)
{
    pm3r_vec_check_trajectory(&variant, &fx->S, &fx->ref, name, RATE_HZ, w);
}

static void test_every_builtin_trajectory(void **state)
{
    const fixture *fx = *state;
    const int count = pm3r_ref_trajectory_count();
    assert_true(count >= 5);
    for (int t = 0; t < count; ++t) {
        check_trajectory(fx, pm3r_ref_trajectory_name(t), NULL);
    }
}

/* A constant force at a point of the platform and a moment, within the default limits, of the
 * order of the inertial torques (the float core's case), and one near the limits' scale, where
 * the external part dominates. */
static void test_external_wrench(void **state)
{
    const fixture *fx = *state;
    const pm3r_vec_wrench small = {
        .force = { 40.0, -25.0, 60.0 },
        .point = { 0.05, -0.03, 0.02 },
        .moment = { 1.5, -0.8, 0.6 },
    };
    check_trajectory(fx, "coning", &small);
    check_trajectory(fx, "random_sines", &small);
    const pm3r_vec_wrench large = {
        .force = { 2000.0, -1500.0, 3000.0 },
        .point = { 0.3, -0.2, 0.1 },
        .moment = { 200.0, -150.0, 100.0 },
    };
    check_trajectory(fx, "point_to_point", &large);
}

/* The QEMU runner's files, exercised on the host: the params and inputs files written by
 * pm3r_vec_write_files_q31 are read back as raw structs by a stand-in for the runner that
 * calls the core and writes the outputs file, which pm3r_vec_files_round_trip then judges. */
static size_t run_files(const char *params_path, const char *inputs_path,
                        const char *outputs_path)
{
    pm3r_params_q31 p;
    pm3r_vec_read_exact(params_path, &p, sizeof p);
    pm3r_instance_q31 S;
    assert_int_equal(pm3r_init_q31(&S, &p), PM3R_OK);
    return pm3r_vec_run_records(&variant, &S, inputs_path, outputs_path);
}

static void test_vector_files_round_trip(void **state)
{
    const fixture *fx = *state;
    const pm3r_vec_wrench w = { .force = { 10.0, 0.0, -5.0 }, .point = { 0.0, 0.04, 0.0 },
                                .moment = { 0.0, 0.2, 0.0 } };
    pm3r_vec_set set;
    assert_int_equal(pm3r_vec_build(&fx->ref, "point_to_point", 200.0, &w, &set), 0);
    const int rc = pm3r_vec_files_round_trip(&fx->ref, &set, fx->file_stem,
                                             pm3r_vec_write_files_q31, run_files,
                                             &pm3r_vec_tol_q31, sizeof(pm3r_vec_output_q31),
                                             pm3r_vec_from_output_q31);
    pm3r_vec_free(&set);
    assert_int_equal(rc, 0);
}

PM3R_TEST_MAIN(setup, teardown,
               cmocka_unit_test(test_every_builtin_trajectory),
               cmocka_unit_test(test_external_wrench),
               cmocka_unit_test(test_vector_files_round_trip))
