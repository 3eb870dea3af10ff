/* pm3r_linux_file.h: a small file read whole, for pm3r-drive's --params and --param-store
 * (pm3r_linux_params.c, pm3r_linux_store.c). Inline so that each of them links alone (the
 * LinuxCNC component takes the parameter loader without the store). */
#ifndef PM3R_LINUX_FILE_H
#define PM3R_LINUX_FILE_H

#include <errno.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

/* Reads at most cap bytes of path into buf, their count into *n. Returns 0, 1 if the file does
 * not exist and missing_ok is set (*n then 0), or -1 with a message naming the file in err. A
 * file longer than cap reads as its first cap bytes: the caller sizes buf one byte more than
 * the longest file it takes, so that n == cap says "too long". */
static inline int pm3r_linux_read_file(const char *path, void *buf, size_t cap, size_t *n, int missing_ok,
                                       char *err, size_t err_len)
{
    *n = 0u;
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        if (missing_ok && errno == ENOENT) {
            return 1;
        }
        snprintf(err, err_len, "%s: %s", path, strerror(errno));
        return -1;
    }
    *n = fread(buf, 1u, cap, f);
    const int read_error = ferror(f);
    (void)fclose(f);
    if (read_error) {
        snprintf(err, err_len, "%s: read error", path);
        return -1;
    }
    return 0;
}

#endif
