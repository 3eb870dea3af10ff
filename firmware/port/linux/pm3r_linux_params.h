/* pm3r_linux_params.h: the machine of pm3r-drive --params FILE. A file whose bytes are those
 * of one of the built-in machines (pm3r_machine_table, generated from the host/params JSON files at
 * build time) gets that entry, as a firmware image would carry it; any other file is read by
 * the parameter library (pm3r_params_load, host/include/pm3r_params.h: the reference's own
 * parser and rules, without the model), so the drive and the reference agree on the machine
 * and its refusals. The home pose, which the drive does not use, is the reference's to check. */
#ifndef PM3R_LINUX_PARAMS_H
#define PM3R_LINUX_PARAMS_H

#include <stddef.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_params.h"

/* The reference's parameters as the drive's machine (the fields the core uses). */
void pm3r_machine_from_ref(const pm3r_ref_params *ref, pm3r_machine *out);

/* The built-in entry whose source has exactly these bytes, or NULL. */
const pm3r_machine_entry *pm3r_machine_find(const void *bytes, size_t n);

/* Loads FILE as above. Returns 0 with *out filled and *entry the built-in entry used (NULL
 * when the reference loader read it), or -1 with a message naming the file in err. */
int pm3r_linux_load_machine(const char *path, pm3r_machine *out, const pm3r_machine_entry **entry,
                            char *err, size_t err_len);

#endif
