/* fuzz_params.c: the machine JSON parser of the reference (pm3r_ref_params_parse, pm3r_ref.h),
 * through its C ABI, on any text (the input up to its first NUL).
 *
 * Invariants: the call returns 0 or one of the ABI's negative codes; a refusal comes with a
 * non-empty, NUL-terminated message and leaves the output struct untouched; an acceptance gives
 * parameters that pm3r_ref_params_check accepts too, every value finite. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_common.h"
#include "pm3r_ref.h"

#define SENTINEL 0xA5

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = malloc(size + 1u);
    FUZZ_CHECK(text != NULL, "out of memory");
    memcpy(text, data, size);
    text[size] = '\0';
    pm3r_ref_params p;
    memset(&p, SENTINEL, sizeof p);
    char err[512];
    memset(err, SENTINEL, sizeof err);
    const int rc = pm3r_ref_params_parse(text, &p, err, sizeof err);
    free(text);
    FUZZ_CHECK(memchr(err, '\0', sizeof err) != NULL, "message not terminated");
    if (rc != PM3R_REF_OK) {
        FUZZ_CHECK(rc == PM3R_REF_ERR_PARAM || rc == PM3R_REF_ERR_ARG || (rc <= PM3R_REF_ERR_NOT_FINITE &&
                                                                         rc >= PM3R_REF_ERR_DIRECT_SINGULAR),
                   "code %d", rc);
        FUZZ_CHECK(err[0] != '\0', "refusal %d without a message", rc);
        const uint8_t *b = (const uint8_t *)&p;
        for (size_t i = 0; i < sizeof p; ++i) {
            FUZZ_CHECK(b[i] == SENTINEL, "refusal %d (%s) wrote the output", rc, err);
        }
        return 0;
    }
    FUZZ_CHECK(err[0] == '\0', "accepted with a message: %s", err);
    const double *v = (const double *)&p;
    for (size_t i = 0; i < sizeof p / sizeof(double); ++i) {
        FUZZ_CHECK(isfinite(v[i]), "accepted value %zu is %g", i, v[i]);
    }
    char err2[512];
    const int rc2 = pm3r_ref_params_check(&p, err2, sizeof err2);
    FUZZ_CHECK(rc2 == PM3R_REF_OK, "parse accepted what check refuses (%d): %s", rc2, err2);
    return 0;
}
