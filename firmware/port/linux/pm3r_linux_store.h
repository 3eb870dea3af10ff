/* pm3r_linux_store.h: pm3r-drive --param-store FILE, the Linux port's store of the parameter
 * set in force (pm3r_param.h). A set the drive puts in force over the bus is written to FILE
 * atomically (a temporary file beside it, fsync, rename, fsync of the directory): FILE holds
 * the old set or the new one whenever the power goes. At start a FILE that exists is loaded
 * and replaces the machine of --params (or the built-in one) and the command line's servo
 * gains; a FILE that does not exist is not an error (nothing pushed yet).
 *
 * The file: 16 bytes of header, "PM3RSET1", the set's scalar count (uint32 little-endian,
 * PM3R_PARAM_SET_COUNT: the machine's and the gains') and its ID (uint32 little-endian, the
 * CRC-32 of what follows), then the set (PM3R_PARAM_SET_BYTES: binary64 little-endian in
 * index order). A file of another count (an older drive's, of the machine alone) is refused
 * as such. */
#ifndef PM3R_LINUX_STORE_H
#define PM3R_LINUX_STORE_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_drive.h"

#define PM3R_LINUX_STORE_BYTES (16u + PM3R_PARAM_SET_BYTES)

/* Where pm3r_linux_store_write writes (the path is kept, not copied). */
void pm3r_linux_store_use(const char *path);

/* Loads the stored set: 1 with *out, the gains of *gains and *id filled, 0 when the file does
 * not exist, -1 with a message naming the file and what is wrong (unreadable, wrong size or
 * header, a CRC that does not match, a set against the rules) in err; *out and *gains
 * untouched unless 1. */
int pm3r_linux_store_load(const char *path, pm3r_machine *out, pm3r_drive_config *gains, uint32_t *id,
                          char *err, size_t err_len);

/* pm3r_port.store.write: writes the set to the path of pm3r_linux_store_use, atomically.
 * Returns 0, or -1 (errno set; the old file is intact). */
int pm3r_linux_store_write(void *context, const uint8_t *set, size_t n, uint32_t id);

#endif
