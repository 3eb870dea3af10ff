/* vec_case.h: the cases test_vectors_f32.c and test_vectors_q31.c both run, written once for
 * either core variant (cmocka: link it into cmocka programs only).
 *
 * A variant is its tolerances, its raw record converters (params_f32.h, params_q31.h) and one
 * step: both paths of its core on one inputs-file record into one outputs-file record, as the
 * QEMU runner does it. The in-process run goes through the same records, so the in-process
 * check, the host stand-in for the runner and the runner itself feed the comparator the same
 * way. */
#ifndef PM3R_TEST_VEC_CASE_H
#define PM3R_TEST_VEC_CASE_H

#include <stddef.h>

#include "pm3r_ref.h"
#include "vectors.h"

/* The largest record either variant writes (bytes); vec_case.c holds one of each on its stack. */
#define PM3R_VEC_CASE_RECORD_MAX 1024u

/* Both paths of the core (a pm3r_instance_f32 or _q31) on one input record, into one output
 * record that the caller has zeroed; the wrench is passed when has_wrench, else NULL. */
typedef void (*pm3r_vec_step_fn)(const void *core, const void *input, int has_wrench,
                                 void *output);

typedef struct pm3r_vec_variant {
    const pm3r_vec_tol *tol;
    size_t input_size, output_size; /* bytes of one inputs-file and one outputs-file record */
    pm3r_vec_to_input_fn to_input;
    pm3r_vec_step_fn step;
    pm3r_vec_from_output_fn from_output;
} pm3r_vec_variant;

/* Samples trajectory `name` at rate Hz with the wrench w (NULL: none), runs both paths of the
 * core over it and asserts that every step was judged or skipped within a guard band, that most
 * were accepted, that both paths pass the comparator (tables printed), and on
 * singularity_approach that the reference refuses some steps and both paths refuse some too. */
void pm3r_vec_check_trajectory(const pm3r_vec_variant *v, const void *core,
                               const pm3r_ref_params *ref, const char *name, double rate,
                               const pm3r_vec_wrench *w);

/* The host stand-in for the QEMU runner's loop: every record of the inputs file through
 * v->step (the wrench always passed, as the runner does) into the outputs file. Returns the
 * number of records. */
size_t pm3r_vec_run_records(const pm3r_vec_variant *v, const void *core, const char *inputs_path,
                            const char *outputs_path);

/* Reads exactly size bytes from path into data (the raw params file), asserting that the file
 * holds no more and no less. */
void pm3r_vec_read_exact(const char *path, void *data, size_t size);

#endif
