/* params_q31.h: host-side conversion between double (SI units) and the q31 core's Q formats,
 * for tests and for generating a target image's const parameter table. Never in the firmware.
 *
 * double -> Q rounds to nearest (half away from zero, the drive's rule) and refuses a value that
 * is not finite or does not fit its format; Q -> double is exact (every int32 is a double). */
#ifndef PM3R_TEST_PARAMS_Q31_H
#define PM3R_TEST_PARAMS_Q31_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_core_q31.h"
#include "pm3r_ref.h"
#include "vectors.h"

/* round(v 2^frac) into *out. Returns 0, or -1 (out untouched) when v is NaN, infinite, or
 * rounds outside [-INT32_MAX, INT32_MAX]. */
int pm3r_q_from_double(double v, int frac, int32_t *out);

/* raw 2^-frac */
double pm3r_q_to_double(int32_t raw, int frac);

/* A reference parameter set in Q formats by the drive's own conversion (pm3r_machine_from_ref,
 * then pm3r_machine_to_q31). Returns 0, or -1 with a message when a value does not fit. */
int pm3r_params_q31_from_ref(const pm3r_ref_params *ref, pm3r_params_q31 *out, char *err,
                             size_t err_len);

/* One input in Q formats. Returns 0, or -1 when a value does not fit its format. */
int pm3r_setpoint_q31_from_ref(const pm3r_ref_input *in, pm3r_setpoint_q31 *out);
int pm3r_wrench_q31_from_ref(const pm3r_ref_input *in, pm3r_wrench_q31 *out);

/* The kinematics in SI units in the comparator's struct (vectors.h), the rest zeroed. */
pm3r_vec_result pm3r_result_from_kin_q31(const pm3r_kin_q31 *in);

/* pm3r_result_from_full_q31, _fast_q31; the q31 vector-file records pm3r_vec_input_q31 and
 * pm3r_vec_output_q31 (every field 4 bytes) and their converters (to_input fails when an input
 * does not fit its Q format); pm3r_vec_write_files_q31 (vectors.h says what each is). */
PM3R_VEC_VARIANT_DECLS(q31);

#endif
