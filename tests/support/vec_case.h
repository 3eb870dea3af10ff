/* vec_case.h: the cases test_vectors_f32.c and test_vectors_q31.c both run, written once for
 * either core variant (cmocka: link it into cmocka programs only).
 *
 * A variant is its tolerances, its raw record converters (params_f32.h, params_q31.h), its
 * core's set-up and one step: both paths of its core on one inputs-file record into one
 * outputs-file record, as the QEMU runner does it. The in-process run goes through the same
 * records, so the in-process check, the host stand-in for the runner and the runner itself feed
 * the comparator the same way. */
#ifndef PM3R_TEST_VEC_CASE_H
#define PM3R_TEST_VEC_CASE_H

#include <stddef.h>

#include "params_f32.h"
#include "params_q31.h"
#include "pm3r_ref.h"
#include "vectors.h"

/* The largest record either variant writes or reads (bytes); vec_case.c holds one of each on
 * its stack. */
#define PM3R_VEC_CASE_RECORD_MAX 1024u

/* Both paths of the core (a pm3r_instance_f32 or _q31) on one input record, into one output
 * record that the caller has zeroed; the wrench is passed when has_wrench, else NULL. */
typedef void (*pm3r_vec_step_fn)(const void *core, const void *input, int has_wrench,
                                 void *output);

typedef struct pm3r_vec_variant {
    const pm3r_vec_tol *tol;
    size_t params_size;             /* bytes of the raw params file */
    size_t input_size, output_size; /* bytes of one inputs-file and one outputs-file record */
    pm3r_vec_to_input_fn to_input;
    pm3r_vec_step_fn step;
    pm3r_vec_from_output_fn from_output;
    pm3r_vec_write_files_fn write_files;
    /* The core from the reference's parameters (by the drive's own conversion), or from the raw
     * params struct the QEMU runner reads; 0, or -1 when refused. */
    int (*init_ref)(void *core, const pm3r_ref_params *ref);
    int (*init_raw)(void *core, const void *params);
} pm3r_vec_variant;

extern const pm3r_vec_variant pm3r_vec_variant_f32;
extern const pm3r_vec_variant pm3r_vec_variant_q31;

/* The vector tests' fixture: the default machine and the variant's core built from it. */
typedef struct pm3r_vec_fixture {
    const pm3r_vec_variant *v;
    pm3r_ref_params ref;
    union {
        pm3r_instance_f32 f32;
        pm3r_instance_q31 q31;
    } core;
    const char *file_stem; /* where the vector files go: next to the program */
} pm3r_vec_fixture;

/* Group set-ups (the fixture of that variant) and the teardown of either. */
int pm3r_vec_setup_f32(void **state);
int pm3r_vec_setup_q31(void **state);
int pm3r_vec_teardown(void **state);

/* Samples trajectory `name` at 1 kHz (a drive's feedforward rate, fine enough to pass close to
 * every guard threshold the trajectories approach) with the wrench w (NULL: none), runs both
 * paths of the fixture's core over it and asserts that every step was judged or skipped within
 * a guard band, that most were accepted, that both paths pass the comparator (tables printed),
 * and on singularity_approach that the reference refuses some steps and both paths refuse some
 * too. */
void pm3r_vec_check_trajectory(const pm3r_vec_fixture *fx, const char *name,
                               const pm3r_vec_wrench *w);

/* coning and random_sines with a constant force at a point of the platform and a moment, within
 * the default limits (|F| components <= 5000 N, |M| <= 500 N*m, |point| <= 0.5 m), chosen so
 * that the external part is of the order of the inertial one. */
void pm3r_vec_check_inertial_wrench(const pm3r_vec_fixture *fx);

/* The cases both programs run (state: the fixture): every built-in trajectory without a wrench;
 * the QEMU runner's files exercised on the host (the params and inputs files written by the
 * variant's write_files are read back as raw structs by a stand-in for the runner that calls the
 * core and writes the outputs file, which pm3r_vec_files_round_trip then judges). */
void pm3r_vec_test_every_builtin_trajectory(void **state);
void pm3r_vec_test_vector_files_round_trip(void **state);

/* A cmocka entry for one of the shared cases, under the name it has in each program. */
#define PM3R_VEC_CASE(name) {#name, pm3r_vec_##name, NULL, NULL, NULL}

/* The host stand-in for the QEMU runner's loop: every record of the inputs file through
 * v->step (the wrench always passed, as the runner does) into the outputs file. Returns the
 * number of records. */
size_t pm3r_vec_run_records(const pm3r_vec_variant *v, const void *core, const char *inputs_path,
                            const char *outputs_path);

/* Reads exactly size bytes from path into data (the raw params file), asserting that the file
 * holds no more and no less. */
void pm3r_vec_read_exact(const char *path, void *data, size_t size);

#endif
