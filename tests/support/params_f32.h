/* params_f32.h: the float core's side of the shared test support: converting the reference's
 * double structs (host/include/pm3r_ref.h) to the float core's (pm3r_core_f32.h) and back into
 * the comparator's double results (vectors.h), and the raw vector-file records of the f32
 * variant. */
#ifndef PM3R_TEST_PARAMS_F32_H
#define PM3R_TEST_PARAMS_F32_H

#include <stdint.h>

#include "pm3r/pm3r_core_f32.h"
#include "pm3r_ref.h"
#include "vectors.h"

/* Rounds every parameter to float by the drive's own conversion (pm3r_machine_from_ref, then
 * pm3r_machine_to_f32); a machine it refuses (a value beyond float) leaves out zeroed, which
 * the core's init refuses. */
void pm3r_params_f32_from_ref(const pm3r_ref_params *ref, pm3r_params_f32 *out);

/* Rounds a reference input to the float core's setpoint and wrench. */
void pm3r_input_f32_from_ref(const pm3r_ref_input *in, pm3r_setpoint_f32 *sp,
                             pm3r_wrench_f32 *wrench);

/* The float core's outputs in the comparator's double struct (the fast path fills kinematics,
 * tau and power, and zeroes the rest). */
void pm3r_result_from_full_f32(const pm3r_ff_full_f32 *in, pm3r_vec_result *out);
void pm3r_result_from_fast_f32(const pm3r_ff_f32 *in, pm3r_vec_result *out);

/* Raw records of the f32 vector files (layout in vectors.h). */
typedef struct pm3r_vec_input_f32 {
    pm3r_setpoint_f32 setpoint;
    pm3r_wrench_f32 wrench;
} pm3r_vec_input_f32;

typedef struct pm3r_vec_output_f32 {
    int32_t status_full;
    pm3r_ff_full_f32 full;
    int32_t status_fast;
    pm3r_ff_f32 fast;
} pm3r_vec_output_f32;

/* Converters for pm3r_vec_write_inputs and pm3r_vec_read_outputs (ctx unused). */
int pm3r_vec_to_input_f32(const pm3r_ref_input *in, int has_wrench, void *record, void *ctx);
int pm3r_vec_from_output_f32(const void *record, int *status_full, pm3r_vec_result *full,
                             int *status_fast, pm3r_vec_result *fast, void *ctx);

/* Writes the f32 params file (the raw pm3r_params_f32 of ref) and inputs file of set.
 * Returns 0 or -1. */
int pm3r_vec_write_files_f32(const char *params_path, const char *inputs_path,
                             const pm3r_ref_params *ref, const pm3r_vec_set *set);

#endif
