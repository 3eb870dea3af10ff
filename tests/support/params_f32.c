/* params_f32.c: conversions between the reference's doubles and the float core (params_f32.h);
 * the parameters through the drive's own conversion. */
#include "params_f32.h"

#include "pm3r/pm3r_drive.h"
#include "pm3r_linux_params.h"

#include <stddef.h>
#include <string.h>

/* The vector files are raw structs: every field is 4 bytes and none is padded, so the layout is
 * the same on x86-64 and on the Cortex-M targets. These sizes are counts of 4-byte fields. */
_Static_assert(sizeof(float) == 4, "float is IEEE 754 binary32");
_Static_assert(sizeof(pm3r_setpoint_f32) == 12 * 4, "pm3r_setpoint_f32 layout");
_Static_assert(sizeof(pm3r_wrench_f32) == 9 * 4, "pm3r_wrench_f32 layout");
_Static_assert(sizeof(pm3r_kin_f32) == 14 * 4, "pm3r_kin_f32 layout");
_Static_assert(sizeof(pm3r_ff_f32) == (14 + 3 + 3) * 4, "pm3r_ff_f32 layout");
_Static_assert(sizeof(pm3r_ff_full_f32) == (14 + 3 + 12 + 18 + 3 + 12 + 18) * 4,
               "pm3r_ff_full_f32 layout");
_Static_assert(sizeof(pm3r_chain_params_f32) == 23 * 4, "pm3r_chain_params_f32 layout");
_Static_assert(sizeof(pm3r_limits_f32) == 9 * 4, "pm3r_limits_f32 layout");
_Static_assert(sizeof(pm3r_params_f32) == (3 + 9 + 3 + 3 * 23 + 9) * 4, "pm3r_params_f32 layout");
_Static_assert(sizeof(pm3r_vec_input_f32) == (12 + 9) * 4, "inputs-file record");
_Static_assert(sizeof(pm3r_vec_output_f32) == (1 + 80 + 1 + 20) * 4, "outputs-file record");
_Static_assert(offsetof(pm3r_vec_output_f32, full) == 4 && offsetof(pm3r_vec_output_f32, fast) == 4 * 82,
               "outputs-file record order");

static void f3(float out[3], const double in[3])
{
    for (int k = 0; k < 3; ++k) {
        out[k] = (float)in[k];
    }
}

static void d3(double out[3], const float in[3])
{
    for (int k = 0; k < 3; ++k) {
        out[k] = (double)in[k];
    }
}

void pm3r_params_f32_from_ref(const pm3r_ref_params *ref, pm3r_params_f32 *out)
{
    pm3r_machine m;
    pm3r_machine_from_ref(ref, &m);
    memset(out, 0, sizeof *out);
    (void)pm3r_machine_to_f32(&m, out); /* refused (beyond float): out stays zero */
}

void pm3r_input_f32_from_ref(const pm3r_ref_input *in, pm3r_setpoint_f32 *sp,
                             pm3r_wrench_f32 *wrench)
{
    f3(sp->phi, in->phi);
    f3(sp->dphi, in->dphi);
    f3(sp->ddphi, in->ddphi);
    f3(sp->dddphi, in->dddphi);
    if (wrench != NULL) {
        f3(wrench->force, in->force);
        f3(wrench->point, in->point);
        f3(wrench->moment, in->moment);
    }
}

static void kin_to_result(const pm3r_kin_f32 *kin, pm3r_vec_result *out)
{
    d3(out->q, kin->q);
    d3(out->qd, kin->qd);
    d3(out->qdd, kin->qdd);
    d3(out->qddd, kin->qddd);
    out->inverse_index = (double)kin->inverse_index;
    out->direct_index = (double)kin->direct_index;
}

void pm3r_result_from_full_f32(const pm3r_ff_full_f32 *in, pm3r_vec_result *out)
{
    memset(out, 0, sizeof *out);
    kin_to_result(&in->kin, out);
    d3(out->tau, in->tau);
    d3(out->power, in->power);
    for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
        d3(out->tau_cause[c], in->tau_cause[c]);
        d3(out->power_cause[c], in->power_cause[c]);
    }
    for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
        d3(out->tau_body[b], in->tau_body[b]);
        d3(out->power_body[b], in->power_body[b]);
    }
}

void pm3r_result_from_fast_f32(const pm3r_ff_f32 *in, pm3r_vec_result *out)
{
    memset(out, 0, sizeof *out);
    kin_to_result(&in->kin, out);
    d3(out->tau, in->tau);
    d3(out->power, in->power);
}

int pm3r_vec_to_input_f32(const pm3r_ref_input *in, int has_wrench, void *record, void *ctx)
{
    (void)ctx;
    pm3r_vec_input_f32 rec;
    memset(&rec, 0, sizeof rec);
    pm3r_input_f32_from_ref(in, &rec.setpoint, has_wrench ? &rec.wrench : NULL);
    memcpy(record, &rec, sizeof rec);
    return 0;
}

int pm3r_vec_from_output_f32(const void *record, int *status_full, pm3r_vec_result *full,
                             int *status_fast, pm3r_vec_result *fast, void *ctx)
{
    (void)ctx;
    pm3r_vec_output_f32 rec;
    memcpy(&rec, record, sizeof rec);
    *status_full = (int)rec.status_full;
    *status_fast = (int)rec.status_fast;
    pm3r_result_from_full_f32(&rec.full, full);
    pm3r_result_from_fast_f32(&rec.fast, fast);
    return 0;
}

int pm3r_vec_write_files_f32(const char *params_path, const char *inputs_path,
                             const pm3r_ref_params *ref, const pm3r_vec_set *set)
{
    pm3r_params_f32 p;
    pm3r_params_f32_from_ref(ref, &p);
    if (pm3r_vec_write_raw(params_path, &p, sizeof p) != 0) {
        return -1;
    }
    return pm3r_vec_write_inputs(inputs_path, set, sizeof(pm3r_vec_input_f32),
                                 pm3r_vec_to_input_f32, NULL);
}
