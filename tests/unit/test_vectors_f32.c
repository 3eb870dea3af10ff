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
#include <string.h>

#include <cmocka.h>

#include "test_main.h"
#include "vec_case.h"
#include "vectors.h"

/* A constant external wrench, of the order of the inertial torques (vec_case.h). */
static void test_external_wrench(void **state)
{
    pm3r_vec_check_inertial_wrench(*state);
}

/* The comparator itself must be able to fail: a candidate that is the reference rounded to
 * float passes, the same with a torque off by 2 bounds fails on that row, and one that
 * accepts a step the reference refuses fails on the status. */
static void test_comparator_can_fail(void **state)
{
    const pm3r_vec_fixture *fx = *state;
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

/* The trajectories, the vector files and the fixture (the default machine, the float core
 * built from it) are vec_case.c's, shared with the q31 program. */
PM3R_TEST_MAIN(pm3r_vec_setup_f32, pm3r_vec_teardown,
               cmocka_unit_test(test_comparator_can_fail),
               PM3R_VEC_CASE(test_every_builtin_trajectory),
               cmocka_unit_test(test_external_wrench),
               PM3R_VEC_CASE(test_vector_files_round_trip))
