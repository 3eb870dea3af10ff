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

static void vec_f32(const double in[3], float out[3], int *ok)
{
    for (int k = 0; k < 3; ++k) {
        out[k] = to_f32(in[k], ok);
    }
}

int pm3r_machine_to_f32(const pm3r_machine *m, pm3r_params_f32 *out)
{
    if (m == NULL || out == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    pm3r_params_f32 p;
    int ok = 1;
    vec_f32(m->h, p.h, &ok);
    for (int r = 0; r < 3; ++r) {
        vec_f32(m->platform_inertia[r], p.platform_inertia[r], &ok);
    }
    vec_f32(m->gravity, p.gravity, &ok);
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_machine_chain *c = &m->chain[i];
        pm3r_chain_params_f32 *o = &p.chain[i];
        vec_f32(c->a, o->a, &ok);
        vec_f32(c->b, o->b, &ok);
        vec_f32(c->d, o->d, &ok);
        vec_f32(c->e, o->e, &ok);
        o->strut_length = to_f32(c->strut_length, &ok);
        o->strut_mass = to_f32(c->strut_mass, &ok);
        o->strut_com = to_f32(c->strut_com, &ok);
        o->strut_inertia_t = to_f32(c->strut_inertia_t, &ok);
        o->strut_inertia_a = to_f32(c->strut_inertia_a, &ok);
        o->slider_mass = to_f32(c->slider_mass, &ok);
        o->lead = to_f32(c->lead, &ok);
        o->screw_inertia = to_f32(c->screw_inertia, &ok);
        o->rotor_inertia = to_f32(c->rotor_inertia, &ok);
        o->stroke_min = to_f32(c->stroke_min, &ok);
        o->stroke_max = to_f32(c->stroke_max, &ok);
    }
    const pm3r_machine_limits *l = &m->limits;
    p.limits.inverse_index_min = to_f32(l->inverse_index_min, &ok);
    p.limits.direct_index_min = to_f32(l->direct_index_min, &ok);
    p.limits.phi_max = to_f32(l->phi_max, &ok);
    p.limits.dphi_max = to_f32(l->dphi_max, &ok);
    p.limits.ddphi_max = to_f32(l->ddphi_max, &ok);
    p.limits.dddphi_max = to_f32(l->dddphi_max, &ok);
    p.limits.force_max = to_f32(l->force_max, &ok);
    p.limits.moment_max = to_f32(l->moment_max, &ok);
    p.limits.point_max = to_f32(l->point_max, &ok);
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

static void vec_q(const double in[3], int32_t out[3], int fb, int *ok)
{
    for (int k = 0; k < 3; ++k) {
        out[k] = to_q(in[k], fb, ok);
    }
}

/* The Q format of every field, from the typedefs of pm3r_core_q31.h's params structs. */
int pm3r_machine_to_q31(const pm3r_machine *m, pm3r_params_q31 *out)
{
    if (m == NULL || out == NULL) {
        return PM3R_DRIVE_ERR_ARG;
    }
    pm3r_params_q31 p;
    int ok = 1;
    vec_q(m->h, p.h, PM3R_QF_LEN, &ok);
    for (int r = 0; r < 3; ++r) {
        vec_q(m->platform_inertia[r], p.platform_inertia[r], PM3R_QF_INERTIA, &ok);
    }
    vec_q(m->gravity, p.gravity, PM3R_QF_ACC, &ok);
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_machine_chain *c = &m->chain[i];
        pm3r_chain_params_q31 *o = &p.chain[i];
        vec_q(c->a, o->a, PM3R_QF_LEN, &ok);
        vec_q(c->b, o->b, PM3R_QF_LEN, &ok);
        vec_q(c->d, o->d, PM3R_QF_LEN, &ok);
        vec_q(c->e, o->e, PM3R_QF_UNIT, &ok);
        o->strut_length = to_q(c->strut_length, PM3R_QF_LEN, &ok);
        o->strut_mass = to_q(c->strut_mass, PM3R_QF_MASS, &ok);
        o->strut_com = to_q(c->strut_com, PM3R_QF_LEN, &ok);
        o->strut_inertia_t = to_q(c->strut_inertia_t, PM3R_QF_INERTIA, &ok);
        o->strut_inertia_a = to_q(c->strut_inertia_a, PM3R_QF_INERTIA, &ok);
        o->slider_mass = to_q(c->slider_mass, PM3R_QF_MASS, &ok);
        o->lead = to_q(c->lead, PM3R_QF_LEN, &ok);
        o->screw_inertia = to_q(c->screw_inertia, PM3R_QF_INERTIA, &ok);
        o->rotor_inertia = to_q(c->rotor_inertia, PM3R_QF_INERTIA, &ok);
        o->stroke_min = to_q(c->stroke_min, PM3R_QF_LEN, &ok);
        o->stroke_max = to_q(c->stroke_max, PM3R_QF_LEN, &ok);
    }
    const pm3r_machine_limits *l = &m->limits;
    p.limits.inverse_index_min = to_q(l->inverse_index_min, PM3R_QF_UNIT, &ok);
    p.limits.direct_index_min = to_q(l->direct_index_min, PM3R_QF_UNIT, &ok);
    p.limits.phi_max = to_q(l->phi_max, PM3R_QF_ANGLE, &ok);
    p.limits.dphi_max = to_q(l->dphi_max, PM3R_QF_RATE, &ok);
    p.limits.ddphi_max = to_q(l->ddphi_max, PM3R_QF_ANGACC, &ok);
    p.limits.dddphi_max = to_q(l->dddphi_max, PM3R_QF_ANGJERK, &ok);
    p.limits.force_max = to_q(l->force_max, PM3R_QF_FORCE, &ok);
    p.limits.moment_max = to_q(l->moment_max, PM3R_QF_MOMENT, &ok);
    p.limits.point_max = to_q(l->point_max, PM3R_QF_LEN, &ok);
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
