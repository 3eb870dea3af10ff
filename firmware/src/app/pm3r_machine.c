/* pm3r_machine.c: the machine description in SI doubles (pm3r_machine, pm3r_drive.h) as the
 * parameters of either core variant, and the content hash that ties a JSON file to its entry
 * of the generated table. Runs once, at drive init. */
#include "pm3r/pm3r_drive.h"

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

uint64_t pm3r_machine_fnv1a(const void *bytes, size_t n)
{
    const unsigned char *p = bytes;
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    for (size_t i = 0; i < n; ++i) {
        h ^= p[i];
        h *= UINT64_C(0x100000001b3);
    }
    return h;
}

const pm3r_machine_entry *pm3r_machine_by_name(const char *name)
{
    if (name == NULL) {
        return NULL;
    }
    for (size_t i = 0; i < pm3r_machine_table_len; ++i) {
        if (strcmp(pm3r_machine_table[i].name, name) == 0) {
            return &pm3r_machine_table[i];
        }
    }
    return NULL;
}

/* x as a float, or 0 (and *ok cleared) when not finite or beyond float's range (a plain
 * conversion would be undefined there). */
static float to_f32(double x, int *ok)
{
    if (!(fabs(x) <= (double)FLT_MAX)) {
        *ok = 0;
        return 0.0f;
    }
    return (float)x;
}

/* The cores' structs hold exactly the schema's fields (pm3r_machine.h): one that is missing
 * fails to compile below, one too many fails here. */
_Static_assert(sizeof(pm3r_chain_params_f32) == PM3R_CORE_CHAIN_SCALARS * sizeof(float),
               "pm3r_chain_params_f32 and tools/machine_schema.py disagree");
_Static_assert(sizeof(pm3r_limits_f32) == PM3R_CORE_LIMITS_SCALARS * sizeof(float),
               "pm3r_limits_f32 and tools/machine_schema.py disagree");
_Static_assert(sizeof(pm3r_params_f32) == PM3R_CORE_PARAMS_SCALARS * sizeof(float),
               "pm3r_params_f32 and tools/machine_schema.py disagree");

/* count values of a field (a scalar, vector or row-major matrix: contiguous doubles). */
static void field_f32(const double *in, float *out, int count, int *ok)
{
    for (int k = 0; k < count; ++k) {
        out[k] = to_f32(in[k], ok);
    }
}

pm3r_drive_err pm3r_machine_to_f32(const pm3r_machine *m, pm3r_params_f32 *out)
{
    if (m == NULL || out == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    pm3r_params_f32 p;
    int ok = 1;
#define PM3R_TO_F32(src, dst, member, count) \
    field_f32((const double *)(const void *)&(src)->member, (float *)(void *)&(dst)->member, count, &ok);
#define PM3R_TOP_F32(member, count, dims, fb) PM3R_TO_F32(m, &p, member, count)
#define PM3R_CHAIN_F32(member, count, dims, fb) PM3R_TO_F32(&m->chain[i], &p.chain[i], member, count)
#define PM3R_LIMITS_F32(member, count, dims, fb) PM3R_TO_F32(&m->limits, &p.limits, member, count)
    PM3R_CORE_PARAMS_FIELDS(PM3R_TOP_F32)
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        PM3R_CORE_CHAIN_FIELDS(PM3R_CHAIN_F32)
    }
    PM3R_CORE_LIMITS_FIELDS(PM3R_LIMITS_F32)
#undef PM3R_TO_F32
#undef PM3R_TOP_F32
#undef PM3R_CHAIN_F32
#undef PM3R_LIMITS_F32
    if (!ok) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    *out = p;
    return PM3R_DRIVE_OK;
}

#if PM3R_DRIVE_HAVE_Q31
/* x * 2^fb rounded to nearest (half away from zero), or 0 (and *ok cleared) when not finite
 * or outside int32. */
static int32_t to_q(double x, int fb, int *ok)
{
    const double y = x * (double)(UINT32_C(1) << fb);
    if (!(y > -2147483648.5 && y < 2147483647.5)) {
        *ok = 0;
        return 0;
    }
    return (int32_t)lround(y);
}

_Static_assert(sizeof(pm3r_params_q31) == PM3R_CORE_PARAMS_SCALARS * sizeof(int32_t),
               "pm3r_params_q31 and tools/machine_schema.py disagree");

static void field_q(const double *in, int32_t *out, int count, int fb, int *ok)
{
    for (int k = 0; k < count; ++k) {
        out[k] = to_q(in[k], fb, ok);
    }
}

/* Each field in the Q format of its kind (pm3r_machine.h's lists, from the schema). */
pm3r_drive_err pm3r_machine_to_q31(const pm3r_machine *m, pm3r_params_q31 *out)
{
    if (m == NULL || out == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    pm3r_params_q31 p;
    int ok = 1;
#define PM3R_TO_Q(src, dst, member, count, fb) \
    field_q((const double *)(const void *)&(src)->member, (int32_t *)(void *)&(dst)->member, count, fb, &ok);
#define PM3R_TOP_Q(member, count, dims, fb) PM3R_TO_Q(m, &p, member, count, fb)
#define PM3R_CHAIN_Q(member, count, dims, fb) PM3R_TO_Q(&m->chain[i], &p.chain[i], member, count, fb)
#define PM3R_LIMITS_Q(member, count, dims, fb) PM3R_TO_Q(&m->limits, &p.limits, member, count, fb)
    PM3R_CORE_PARAMS_FIELDS(PM3R_TOP_Q)
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        PM3R_CORE_CHAIN_FIELDS(PM3R_CHAIN_Q)
    }
    PM3R_CORE_LIMITS_FIELDS(PM3R_LIMITS_Q)
#undef PM3R_TO_Q
#undef PM3R_TOP_Q
#undef PM3R_CHAIN_Q
#undef PM3R_LIMITS_Q
    if (!ok) {
        return PM3R_DRIVE_ERR_MACHINE;
    }
    *out = p;
    return PM3R_DRIVE_OK;
}
#endif

double pm3r_machine_axis_inertia(const pm3r_machine *m, unsigned axis)
{
    if (m == NULL || axis >= PM3R_NUM_CHAINS) {
        return 0.0;
    }
    const pm3r_machine_chain *c = &m->chain[axis];
    /* The slider moves lead / 2 pi per radian of the shaft; the strut's mass is counted whole
     * (its slider end moves with the slider, its platform end less): an upper bound. */
    const double r = c->lead / 6.283185307179586;
    return c->rotor_inertia + c->screw_inertia + r * r * (c->slider_mass + c->strut_mass);
}
