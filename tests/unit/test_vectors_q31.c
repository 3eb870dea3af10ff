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

#include <cmocka.h>

#include "test_main.h"
#include "vec_case.h"
#include "vectors.h"

/* A constant external wrench of the order of the inertial torques (the float core's case,
 * vec_case.h), and one near the limits' scale, where the external part dominates. */
static void test_external_wrench(void **state)
{
    const pm3r_vec_fixture *fx = *state;
    pm3r_vec_check_inertial_wrench(fx);
    const pm3r_vec_wrench large = {
        .force = {2000.0, -1500.0, 3000.0},
        .point = {0.3, -0.2, 0.1},
        .moment = {200.0, -150.0, 100.0},
    };
    pm3r_vec_check_trajectory(fx, "point_to_point", &large);
}

/* The trajectories, the vector files and the fixture (the default machine, the fixed-point
 * core built from it) are vec_case.c's, shared with the f32 program. */
PM3R_TEST_MAIN(pm3r_vec_setup_q31, pm3r_vec_teardown,
               PM3R_VEC_CASE(test_every_builtin_trajectory),
               cmocka_unit_test(test_external_wrench),
               PM3R_VEC_CASE(test_vector_files_round_trip))
