/* pm3r_linux_params.c: the machine of pm3r-drive --params (pm3r_linux_params.h). */
#include "pm3r_linux_params.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>

/* Machine files are a few kB; a file past this is not one. */
#define MAX_FILE_BYTES (1u << 20)

void pm3r_machine_from_ref(const pm3r_ref_params *ref, pm3r_machine *out)
{
    memset(out, 0, sizeof *out);
    memcpy(out->h, ref->h, sizeof out->h);
    memcpy(out->platform_inertia, ref->platform_inertia, sizeof out->platform_inertia);
    memcpy(out->gravity, ref->gravity, sizeof out->gravity);
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_ref_chain *r = &ref->chain[i];
        pm3r_machine_chain *c = &out->chain[i];
        memcpy(c->a, r->a, sizeof c->a);
        memcpy(c->b, r->b, sizeof c->b);
        memcpy(c->d, r->d, sizeof c->d);
        memcpy(c->e, r->e, sizeof c->e);
        c->strut_length = r->strut_length;
        c->strut_mass = r->strut_mass;
        c->strut_com = r->strut_com;
        c->strut_inertia_t = r->strut_inertia_t;
        c->strut_inertia_a = r->strut_inertia_a;
        c->slider_mass = r->slider_mass;
        c->lead = r->lead;
        c->screw_inertia = r->screw_inertia;
        c->rotor_inertia = r->rotor_inertia;
        c->stroke_min = r->stroke_min;
        c->stroke_max = r->stroke_max;
        c->friction_coulomb = r->friction_coulomb;
        c->friction_viscous = r->friction_viscous;
        c->friction_omega_s = r->friction_omega_s;
        c->torque_peak = r->torque_peak;
    }
    const pm3r_ref_limits *l = &ref->limits;
    out->limits.inverse_index_min = l->inverse_index_min;
    out->limits.direct_index_min = l->direct_index_min;
    out->limits.phi_max = l->phi_max;
    out->limits.dphi_max = l->dphi_max;
    out->limits.ddphi_max = l->ddphi_max;
    out->limits.dddphi_max = l->dddphi_max;
    out->limits.force_max = l->force_max;
    out->limits.moment_max = l->moment_max;
    out->limits.point_max = l->point_max;
}

const pm3r_machine_entry *pm3r_machine_find(const void *bytes, size_t n)
{
    const uint64_t hash = pm3r_machine_fnv1a(bytes, n);
    for (size_t i = 0; i < pm3r_machine_table_len; ++i) {
        const pm3r_machine_entry *e = &pm3r_machine_table[i];
        if (e->source_size == n && e->source_fnv1a == hash) {
            return e;
        }
    }
    return NULL;
}

int pm3r_linux_load_machine(const char *path, pm3r_machine *out, const pm3r_machine_entry **entry,
                            char *err, size_t err_len)
{
    static unsigned char bytes[MAX_FILE_BYTES];
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, err_len, "%s: %s", path, strerror(errno));
        return -1;
    }
    const size_t n = fread(bytes, 1u, sizeof bytes, f);
    const int read_error = ferror(f);
    (void)fclose(f);
    if (read_error) {
        snprintf(err, err_len, "%s: read error", path);
        return -1;
    }
    const pm3r_machine_entry *e = n < sizeof bytes ? pm3r_machine_find(bytes, n) : NULL;
    if (e != NULL) {
        *out = e->machine;
        *entry = e;
        return 0;
    }
    pm3r_ref_params ref;
    char msg[256];
    if (pm3r_ref_params_load(path, &ref, msg, sizeof msg) != 0) {
        snprintf(err, err_len, "%s: %s", path, msg);
        return -1;
    }
    pm3r_machine_from_ref(&ref, out);
    *entry = NULL;
    return 0;
}
