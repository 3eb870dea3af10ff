/* fuzz_trajectory.c: the trajectory CSV parser of the reference (pm3r_ref_trajectory_new on a
 * file, pm3r_ref.h), on any bytes, written to an anonymous memory file reached by its
 * /proc/self/fd path (a path with a '/', so never taken for a built-in's name).
 *
 * Invariants: the call returns 0 or PM3R_REF_ERR_TRAJECTORY; a refusal comes with a non-empty,
 * NUL-terminated message and no trajectory; an acceptance gives a trajectory whose duration is
 * finite and positive, and whose samples at its start, middle and end are finite. */
#define _GNU_SOURCE
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include "fuzz_common.h"
#include "pm3r_ref.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    /* One memory file for the whole run, rewritten for each input. */
    static int fd = -1;
    if (fd < 0) {
        fd = memfd_create("pm3r-fuzz-trajectory.csv", 0);
        FUZZ_CHECK(fd >= 0, "memfd_create");
    }
    FUZZ_CHECK(ftruncate(fd, 0) == 0, "ftruncate");
    FUZZ_CHECK(pwrite(fd, data, size, 0) == (ssize_t)size, "pwrite");
    char path[64];
    snprintf(path, sizeof path, "/proc/self/fd/%d", fd);

    pm3r_ref_trajectory *traj = NULL;
    char err[512];
    memset(err, 0xA5, sizeof err);
    const int rc = pm3r_ref_trajectory_new(path, &traj, err, sizeof err);
    FUZZ_CHECK(memchr(err, '\0', sizeof err) != NULL, "message not terminated");
    if (rc != PM3R_REF_OK) {
        FUZZ_CHECK(rc == PM3R_REF_ERR_TRAJECTORY, "code %d: %s", rc, err);
        FUZZ_CHECK(err[0] != '\0', "refusal without a message");
        FUZZ_CHECK(traj == NULL, "a refusal returned a trajectory");
        return 0;
    }
    FUZZ_CHECK(traj != NULL, "accepted without a trajectory");
    const double T = pm3r_ref_trajectory_duration(traj);
    FUZZ_CHECK(isfinite(T) && T > 0.0, "duration %g", T);
    const double at[3] = {0.0, 0.5 * T, T};
    for (int k = 0; k < 3; ++k) {
        double v[4][3];
        FUZZ_CHECK(pm3r_ref_trajectory_sample(traj, at[k], v[0], v[1], v[2], v[3]) == PM3R_REF_OK, "sample");
        for (int q = 0; q < 4; ++q) {
            for (int i = 0; i < 3; ++i) {
                FUZZ_CHECK(isfinite(v[q][i]), "derivative %d of phi[%d] at t = %g s is %g", q, i, at[k],
                           v[q][i]);
            }
        }
    }
    pm3r_ref_trajectory_free(traj);
    return 0;
}
