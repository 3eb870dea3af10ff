/* test_vectors_f32.c: the float core against the reference model over every built-in trajectory
 * of the default machine, through both paths, in-process; plus an external wrench, and the raw
 * vector files the QEMU runner uses, written and read back through a host stand-in for it.
 *
 * Every expected value is the reference's (host/include/pm3r_ref.h, evaluated in double at the
 * same inputs); the tolerances are pm3r_vec_tol_f32 (tests/support/vectors.c). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "params_f32.h"
#include "pm3r/pm3r_core_f32.h"
#include "test_main.h"
#include "vec_case.h"
#include "vectors.h"

/* Sampling rate of the trajectories: 1 kHz, a drive's feedforward rate, fine enough to pass
 * close to every guard threshold the trajectories approach. */
#define RATE_HZ 1000.0

typedef struct fixture {
    pm3r_ref_params ref;
    pm3r_instance_f32 S;
    const char *file_stem; /* where the vector files go: next to this program */
} fixture;

static int setup(void **state)
{
    fixture *fx = calloc(1, sizeof *fx);
    if (fx == NULL) {
        return -1;
    }
    if (pm3r_vec_load_params(PM3R_TOP, PM3R_VEC_DEFAULT_PARAMS, &fx->ref) != 0) {
        free(fx);
        return -1;
    }
    pm3r_params_f32 p;
    pm3r_params_f32_from_ref(&fx->ref, &p);
    if (pm3r_init_f32(&fx->S, &p) != PM3R_OK) {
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

/* Both paths of the float core on one vector record (vec_case.h). */
static void step(const void *core, const void *input, int has_wrench, void *output)
{
    const pm3r_vec_input_f32 *in = input;
    pm3r_vec_output_f32 *out = output;
    const pm3r_wrench_f32 *ext = has_wrench ? &in->wrench : NULL;
    out->status_full = pm3r_ff_step_full_f32(core, &in->setpoint, ext, &out->full);
    out->status_fast = pm3r_ff_step_f32(core, &in->setpoint, ext, &out->fast);
}

static const pm3r_vec_variant variant = {
    .tol = &pm3r_vec_tol_f32, .input_size = sizeof(pm3r_vec_input_f32),
    .output_size = sizeof(pm3r_vec_output_f32), .to_input = pm3r_vec_to_input_f32,
    .step = step, .from_output = pm3r_vec_from_output_f32,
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

/* A constant force at a point of the platform and a moment, within the default limits
 * (|F| components <= 5000 N, |M| <= 500 N*m, |point| <= 0.5 m), chosen so that the external
 * part is of the order of the inertial one. */
static void test_external_wrench(void **state)
{
    const fixture *fx = *state;
    const pm3r_vec_wrench w = {
        .force = { 40.0, -25.0, 60.0 },
        .point = { 0.05, -0.03, 0.02 },
        .moment = { 1.5, -0.8, 0.6 },
    };
    check_trajectory(fx, "coning", &w);
    check_trajectory(fx, "random_sines", &w);
}

/* The QEMU runner's files, exercised on the host: the params and inputs files written by
 * pm3r_vec_write_files_f32 are read back as raw structs by a stand-in for the runner that
 * calls the core and writes the outputs file, which pm3r_vec_files_round_trip then judges. */
static size_t run_files(const char *params_path, const char *inputs_path,
                        const char *outputs_path)
{
    pm3r_params_f32 p;
    pm3r_vec_read_exact(params_path, &p, sizeof p);
    pm3r_instance_f32 S;
    assert_int_equal(pm3r_init_f32(&S, &p), PM3R_OK);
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
                                             pm3r_vec_write_files_f32, run_files,
                                             &pm3r_vec_tol_f32, sizeof(pm3r_vec_output_f32),
                                             pm3r_vec_from_output_f32);
    pm3r_vec_free(&set);
    assert_int_equal(rc, 0);
}

/* The comparator itself must be able to fail: a candidate that is the reference rounded to
 * float passes, the same with a torque off by 2 bounds fails on that row, and one that
 * accepts a step the reference refuses fails on the status. */
static void test_comparator_can_fail(void **state)
{
    const fixture *fx = *state;
    pm3r_vec_set set;
    assert_int_equal(pm3r_vec_build(&fx->ref, "singularity_approach", 100.0, NULL, &set), 0);
    pm3r_vec_cmp good, bad_tau, bad_status;
    pm3r_vec_cmp_init(&good, &set, &pm3r_vec_tol_f32, 1, "reference as candidate");
    pm3r_vec_cmp_init(&bad_tau, &set, &pm3r_vec_tol_f32, 1, "torque off");
    pm3r_vec_cmp_init(&bad_status, &set, &pm3r_vec_tol_f32, 1, "accepts everything");
    size_t refused = 0;
    for (size_t k = 0; k < set.n; ++k) {
        pm3r_vec_result r;
        const pm3r_ref_output *o = &set.ref[k];
        memset(&r, 0, sizeof r);
        for (int i = 0; i < 3; ++i) {
            r.q[i] = (double)(float)o->q[i];
            r.qd[i] = (double)(float)o->qd[i];
            r.qdd[i] = (double)(float)o->qdd[i];
            r.qddd[i] = (double)(float)o->qddd[i];
            r.tau[i] = (double)(float)o->tau[i];
            r.power[i] = (double)(float)o->power[i];
            for (int c = 0; c < PM3R_VEC_CAUSES; ++c) {
                r.tau_cause[c][i] = o->tau_cause[c][i];
                r.power_cause[c][i] = o->power_cause[c][i];
            }
            for (int b = 0; b < PM3R_VEC_BODIES; ++b) {
                r.tau_body[b][i] = o->tau_body[b][i];
                r.power_body[b][i] = o->power_body[b][i];
            }
        }
        pm3r_vec_cmp_step(&good, k, set.expect[k], &r);
        pm3r_vec_result off = r;
        off.tau[1] += 2.0 * good.row[PM3R_VEC_ROW_TAU].bound;
        pm3r_vec_cmp_step(&bad_tau, k, set.expect[k], &off);
        pm3r_vec_cmp_step(&bad_status, k, 0, &r);
        refused += set.expect[k] != 0;
    }
    assert_true(refused > 0);
    assert_true(pm3r_vec_cmp_passed(&good));
    assert_false(pm3r_vec_cmp_passed(&bad_tau));
    assert_true(bad_tau.row[PM3R_VEC_ROW_TAU].worst > bad_tau.row[PM3R_VEC_ROW_TAU].bound);
    assert_true(bad_tau.row[PM3R_VEC_ROW_Q].worst <= bad_tau.row[PM3R_VEC_ROW_Q].bound);
    assert_false(pm3r_vec_cmp_passed(&bad_status));
    assert_true(bad_status.status_mismatch > 0);
    pm3r_vec_free(&set);
}

PM3R_TEST_MAIN(setup, teardown,
               cmocka_unit_test(test_comparator_can_fail),
               cmocka_unit_test(test_every_builtin_trajectory),
               cmocka_unit_test(test_external_wrench),
               cmocka_unit_test(test_vector_files_round_trip))
