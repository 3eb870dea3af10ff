/* pm3r_linux_params.c: the machine of pm3r-drive --params (pm3r_linux_params.h). */
#include "pm3r_linux_params.h"
#include "pm3r_linux_file.h"

#include <stdio.h>
#include <string.h>

/* Machine files are a few kB; a file past this is not one. */
#define MAX_FILE_BYTES (1u << 20)

void pm3r_machine_from_ref(const pm3r_ref_params *ref, pm3r_machine *out)
{
    memset(out, 0, sizeof *out);
#define PM3R_COPY(src, dst, member) memcpy(&(dst)->member, &(src)->member, sizeof (dst)->member);
#define PM3R_TOP(member, count, dims, fb) PM3R_COPY(ref, out, member)
#define PM3R_CHAIN(member, count, dims, fb) PM3R_COPY(&ref->chain[i], &out->chain[i], member)
#define PM3R_LIMITS(member, count, dims, fb) PM3R_COPY(&ref->limits, &out->limits, member)
    PM3R_MACHINE_PARAMS_FIELDS(PM3R_TOP)
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        PM3R_MACHINE_CHAIN_FIELDS(PM3R_CHAIN)
    }
    PM3R_MACHINE_LIMITS_FIELDS(PM3R_LIMITS)
#undef PM3R_COPY
#undef PM3R_TOP
#undef PM3R_CHAIN
#undef PM3R_LIMITS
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
    size_t n;
    if (pm3r_linux_read_file(path, bytes, sizeof bytes, &n, 0, err, err_len) != 0) {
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
    if (pm3r_params_load(path, &ref, msg, sizeof msg) != 0) {
        snprintf(err, err_len, "%s", msg); /* the library's message starts with the path */
        return -1;
    }
    /* The drive's own rules, the ones a set from the bus meets (pm3r_param_check): the
     * library has applied its own, so a refusal here means the two disagree. */
    pm3r_machine m;
    pm3r_machine_from_ref(&ref, &m);
    pm3r_param_verdict v;
    if (pm3r_param_check(&m, &v) != 0) {
        snprintf(err, err_len, "%s: %s %s", path, pm3r_param_name(v.index), pm3r_param_reason_str(v.reason));
        return -1;
    }
    *out = m;
    *entry = NULL;
    return 0;
}
