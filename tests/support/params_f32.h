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

/* pm3r_result_from_full_f32, _fast_f32; the f32 vector-file records pm3r_vec_input_f32 and
 * pm3r_vec_output_f32 and their converters (to_input never fails); pm3r_vec_write_files_f32
 * (vectors.h says what each is). */
PM3R_VEC_VARIANT_DECLS(f32);

#endif
