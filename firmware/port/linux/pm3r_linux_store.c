/* pm3r_linux_store.c: the parameter set's file (pm3r_linux_store.h). */
#define _POSIX_C_SOURCE 200809L
#include "pm3r_linux_store.h"
#include "pm3r_linux_file.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

static const char *store_path;
static const char magic[8] = {'P', 'M', '3', 'R', 'S', 'E', 'T', '1'};

void pm3r_linux_store_use(const char *path)
{
    store_path = path;
}

static void put32(uint8_t *p, uint32_t v)
{
    for (unsigned b = 0; b < 4u; ++b) {
        p[b] = (uint8_t)(v >> (8u * b));
    }
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

int pm3r_linux_store_load(const char *path, pm3r_machine *out, pm3r_drive_config *gains, uint32_t *id,
                          char *err, size_t err_len)
{
    uint8_t b[PM3R_LINUX_STORE_BYTES + 1u];
    size_t n;
    const int got = pm3r_linux_read_file(path, b, sizeof b, &n, 1, err, err_len);
    if (got != 0) {
        return got > 0 ? 0 : -1; /* no store yet: nothing loaded */
    }
    if (n != PM3R_LINUX_STORE_BYTES || memcmp(b, magic, sizeof magic) != 0) {
        snprintf(err, err_len, "%s: not a parameter set (%zu bytes, expected %u starting \"PM3RSET1\")",
                 path, n, (unsigned)PM3R_LINUX_STORE_BYTES);
        return -1;
    }
    if (get32(b + 8) != PM3R_PARAM_SET_COUNT) {
        snprintf(err, err_len, "%s: a set of %u scalars, this drive's have %u", path,
                 (unsigned)get32(b + 8), (unsigned)PM3R_PARAM_SET_COUNT);
        return -1;
    }
    const uint32_t crc = pm3r_param_crc32(0u, b + 16, PM3R_PARAM_SET_BYTES);
    if (crc != get32(b + 12)) {
        snprintf(err, err_len, "%s: corrupt (CRC-32 0x%08x, the header says 0x%08x)", path,
                 (unsigned)crc, (unsigned)get32(b + 12));
        return -1;
    }
    pm3r_machine m;
    pm3r_drive_config g = *gains;
    pm3r_param_decode(b + 16, &m, &g);
    pm3r_param_verdict v;
    if (pm3r_param_check(&m, &v) != 0 || pm3r_param_check_gains(&g, &v) != 0) {
        snprintf(err, err_len, "%s: %s %s", path, pm3r_param_name(v.index), pm3r_param_reason_str(v.reason));
        return -1;
    }
    *out = m;
    *gains = g;
    *id = crc;
    return 1;
}

static int write_all(int fd, const uint8_t *p, size_t n)
{
    while (n > 0u) {
        const ssize_t w = write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR) {
                continue;
            }
            return -1;
        }
        p += w;
        n -= (size_t)w;
    }
    return 0;
}

int pm3r_linux_store_write(void *context, const uint8_t *set, size_t n, uint32_t id)
{
    (void)context;
    if (store_path == NULL || n != PM3R_PARAM_SET_BYTES) {
        errno = EINVAL;
        return -1;
    }
    uint8_t b[PM3R_LINUX_STORE_BYTES];
    memcpy(b, magic, sizeof magic);
    put32(b + 8, PM3R_PARAM_SET_COUNT);
    put32(b + 12, id);
    memcpy(b + 16, set, n);
    char tmp[4096];
    if (snprintf(tmp, sizeof tmp, "%s.tmp", store_path) >= (int)sizeof tmp) {
        errno = ENAMETOOLONG;
        return -1;
    }
    const int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) {
        return -1;
    }
    if (write_all(fd, b, sizeof b) != 0 || fsync(fd) != 0) {
        const int e = errno;
        (void)close(fd);
        (void)unlink(tmp);
        errno = e;
        return -1;
    }
    if (close(fd) != 0 || rename(tmp, store_path) != 0) {
        const int e = errno;
        (void)unlink(tmp);
        errno = e;
        return -1;
    }
    /* The rename itself reaches the disk with the directory. */
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", store_path);
    char *slash = strrchr(dir, '/');
    if (slash == NULL) {
        snprintf(dir, sizeof dir, ".");
    } else {
        slash[slash == dir ? 1 : 0] = '\0';
    }
    const int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        (void)fsync(dfd);
        (void)close(dfd);
    }
    return 0;
}
