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

/* The core's outputs in SI units, in the comparator's struct (vectors.h): the kinematics alone
 * (returned, the rest zeroed); the fast path's kinematics, tau and power (the rest zeroed); the full
 * path's every field. */
pm3r_vec_result pm3r_result_from_kin_q31(const pm3r_kin_q31 *in);
void pm3r_result_from_full_q31(const pm3r_ff_full_q31 *in, pm3r_vec_result *out);
void pm3r_result_from_fast_q31(const pm3r_ff_q31 *in, pm3r_vec_result *out);

/* Raw records of the q31 vector files (layout in vectors.h; every field 4 bytes). */
typedef struct pm3r_vec_input_q31 {
    pm3r_setpoint_q31 setpoint;
    pm3r_wrench_q31 wrench;
} pm3r_vec_input_q31;

typedef struct pm3r_vec_output_q31 {
    int32_t status_full;
    pm3r_ff_full_q31 full;
    int32_t status_fast;
    pm3r_ff_q31 fast;
} pm3r_vec_output_q31;

/* Converters for pm3r_vec_write_inputs and pm3r_vec_read_outputs (ctx unused). to_input fails
 * (nonzero) when an input does not fit its Q format; a set without a wrench gets a zero one. */
int pm3r_vec_to_input_q31(const pm3r_ref_input *in, int has_wrench, void *record, void *ctx);
int pm3r_vec_from_output_q31(const void *record, int *status_full, pm3r_vec_result *full,
                             int *status_fast, pm3r_vec_result *fast, void *ctx);

/* Writes the q31 params file (the raw pm3r_params_q31 of ref) and inputs file of set.
 * Returns 0 or -1 (message on stderr). */
int pm3r_vec_write_files_q31(const char *params_path, const char *inputs_path,
                             const pm3r_ref_params *ref, const pm3r_vec_set *set);

#endif
