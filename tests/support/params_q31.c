/* params_q31.c: double <-> Q conversion for the q31 core (see params_q31.h). */
#include "params_q31.h"

#include "pm3r/pm3r_drive.h"
#include "pm3r_linux_params.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

int pm3r_q_from_double(double v, int frac, int32_t *out)
{
    if (!isfinite(v)) {
        return -1;
    }
    const double r = round(ldexp(v, frac)); /* half away from zero, as the drive rounds */
    if (!(r >= -(double)INT32_MAX && r <= (double)INT32_MAX)) {
        return -1;
    }
    *out = (int32_t)r;
    return 0;
}

double pm3r_q_to_double(int32_t raw, int frac)
{
    return ldexp((double)raw, -frac);
}

/* Converts the three components of v to Q(frac): 0, or -1 when one does not fit. */
static int conv3(const double v[3], int frac, int32_t out[3])
{
    for (int k = 0; k < 3; ++k) {
        if (pm3r_q_from_double(v[k], frac, &out[k]) != 0) {
            return -1;
        }
    }
    return 0;
}

int pm3r_params_q31_from_ref(const pm3r_ref_params *ref, pm3r_params_q31 *out, char *err,
                             size_t err_len)
{
    pm3r_machine m;
    pm3r_machine_from_ref(ref, &m);
    if (pm3r_machine_to_q31(&m, out) != PM3R_DRIVE_OK) {
        if (err != NULL && err_len > 0) {
            snprintf(err, err_len, "a parameter does not fit its Q format (pm3r_machine_to_q31)");
        }
        return -1;
    }
    return 0;
}

int pm3r_setpoint_q31_from_ref(const pm3r_ref_input *in, pm3r_setpoint_q31 *out)
{
    pm3r_setpoint_q31 s;
    if (conv3(in->phi, PM3R_QF_ANGLE, s.phi)
        || conv3(in->dphi, PM3R_QF_RATE, s.dphi)
        || conv3(in->ddphi, PM3R_QF_ANGACC, s.ddphi)
        || conv3(in->dddphi, PM3R_QF_ANGJERK, s.dddphi)) {
        return -1;
    }
    *out = s;
    return 0;
}

int pm3r_wrench_q31_from_ref(const pm3r_ref_input *in, pm3r_wrench_q31 *out)
{
    pm3r_wrench_q31 w;
    if (conv3(in->force, PM3R_QF_FORCE, w.force)
        || conv3(in->point, PM3R_QF_LEN, w.point)
        || conv3(in->moment, PM3R_QF_MOMENT, w.moment)) {
        return -1;
    }
    *out = w;
    return 0;
}

static void vec_to_double(const int32_t *raw, int n, int frac, double *out)
{
    for (int k = 0; k < n; ++k) {
        out[k] = pm3r_q_to_double(raw[k], frac);
    }
}

_Static_assert(PM3R_VEC_CAUSES == PM3R_NUM_CAUSES && PM3R_VEC_BODIES == PM3R_NUM_BODIES,
               "the comparator's parts are the core's");

/* The kinematics into out's fields, the rest left as they are. */
static void kin_to_result(const pm3r_kin_q31 *in, pm3r_vec_result *out)
{
    vec_to_double(in->q, 3, PM3R_QF_LEN, out->q);
    vec_to_double(in->qd, 3, PM3R_QF_VEL, out->qd);
    vec_to_double(in->qdd, 3, PM3R_QF_ACC, out->qdd);
    vec_to_double(in->qddd, 3, PM3R_QF_JERK, out->qddd);
    out->inverse_index = pm3r_q_to_double(in->inverse_index, PM3R_QF_UNIT);
    out->direct_index = pm3r_q_to_double(in->direct_index, PM3R_QF_UNIT);
}

pm3r_vec_result pm3r_result_from_kin_q31(const pm3r_kin_q31 *in)
{
    pm3r_vec_result out;
    memset(&out, 0, sizeof out);
    kin_to_result(in, &out);
    return out;
}

void pm3r_result_from_fast_q31(const pm3r_ff_q31 *in, pm3r_vec_result *out)
{
    memset(out, 0, sizeof *out);
    kin_to_result(&in->kin, out);
    vec_to_double(in->tau, 3, PM3R_QF_TORQUE, out->tau);
    vec_to_double(in->power, 3, PM3R_QF_POWER, out->power);
}

void pm3r_result_from_full_q31(const pm3r_ff_full_q31 *in, pm3r_vec_result *out)
{
    kin_to_result(&in->kin, out);
    vec_to_double(in->tau, 3, PM3R_QF_TORQUE, out->tau);
    vec_to_double(&in->tau_cause[0][0], 3 * PM3R_NUM_CAUSES, PM3R_QF_TORQUE, &out->tau_cause[0][0]);
    vec_to_double(&in->tau_body[0][0], 3 * PM3R_NUM_BODIES, PM3R_QF_TORQUE, &out->tau_body[0][0]);
    vec_to_double(in->power, 3, PM3R_QF_POWER, out->power);
    vec_to_double(&in->power_cause[0][0], 3 * PM3R_NUM_CAUSES, PM3R_QF_POWER,
                  &out->power_cause[0][0]);
    vec_to_double(&in->power_body[0][0], 3 * PM3R_NUM_BODIES, PM3R_QF_POWER,
                  &out->power_body[0][0]);
}

_Static_assert(sizeof(pm3r_vec_input_q31) == sizeof(pm3r_setpoint_q31) + sizeof(pm3r_wrench_q31),
               "q31 input record has padding");
_Static_assert(sizeof(pm3r_vec_output_q31)
                   == 2 * sizeof(int32_t) + sizeof(pm3r_ff_full_q31) + sizeof(pm3r_ff_q31),
               "q31 output record has padding");
_Static_assert(sizeof(pm3r_params_q31) % 4 == 0 && sizeof(pm3r_ff_full_q31) % 4 == 0,
               "q31 structs are arrays of 4-byte fields");

int pm3r_vec_to_input_q31(const pm3r_ref_input *in, int has_wrench, void *record, void *ctx)
{
    (void)ctx;
    pm3r_vec_input_q31 *rec = record;
    if (pm3r_setpoint_q31_from_ref(in, &rec->setpoint) != 0) {
        return -1;
    }
    if (!has_wrench) {
        memset(&rec->wrench, 0, sizeof rec->wrench);
        return 0;
    }
    return pm3r_wrench_q31_from_ref(in, &rec->wrench);
}

int pm3r_vec_from_output_q31(const void *record, int *status_full, pm3r_vec_result *full,
                             int *status_fast, pm3r_vec_result *fast, void *ctx)
{
    (void)ctx;
    const pm3r_vec_output_q31 *rec = record;
    *status_full = rec->status_full;
    *status_fast = rec->status_fast;
    pm3r_result_from_full_q31(&rec->full, full);
    pm3r_result_from_fast_q31(&rec->fast, fast);
    return 0;
}

int pm3r_vec_write_files_q31(const char *params_path, const char *inputs_path,
                             const pm3r_ref_params *ref, const pm3r_vec_set *set)
{
    pm3r_params_q31 p;
    char err[256];
    if (pm3r_params_q31_from_ref(ref, &p, err, sizeof err) != 0) {
        fprintf(stderr, "q31 parameters: %s\n", err);
        return -1;
    }
    if (pm3r_vec_write_raw(params_path, &p, sizeof p) != 0) {
        return -1;
    }
    return pm3r_vec_write_inputs(inputs_path, set, sizeof(pm3r_vec_input_q31),
                                 pm3r_vec_to_input_q31, NULL);
}
