/* check.c: the unit tests' shared checks (see check.h). */
#include "check.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r/pm3r_status.h"
#include "test_main.h"

const char *pm3r_test_argv0 = "pm3r-test";

void check_close(double got, double want, double tol, const char *what)
{
    if (!(fabs(got - want) <= tol)) {
        fail_msg("%s: got %.12g, want %.12g (|diff| %.3g > %.3g)", what, got, want,
                 fabs(got - want), tol);
    }
}

void check_close3(const double got[3], double want, double tol, const char *what)
{
    for (int i = 0; i < 3; ++i) {
        if (!(fabs(got[i] - want) <= tol)) {
            fail_msg("%s, chain %d: got %.12g, want %.12g (|diff| %.3g > %.3g)", what, i, got[i],
                     want, fabs(got[i] - want), tol);
        }
    }
}

void check_refused(const char *what, int want, int s_full, int s_fast, int s_ik,
                   const void *outputs, const void *before, size_t size)
{
    if (s_full != want || s_fast != want || s_ik != want) {
        fail_msg("%s: statuses full %d fast %d ik %d, want %d (%s)", what, s_full, s_fast, s_ik,
                 want, pm3r_status_str((pm3r_status)want));
    }
    if (memcmp(outputs, before, size) != 0) {
        fail_msg("%s: an output was written although the step refused", what);
    }
}

const pm3r_machine *check_machine(const char *name)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name(name);
    assert_non_null(e);
    return &e->machine;
}
