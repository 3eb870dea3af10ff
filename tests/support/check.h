/* check.h: small cmocka checks the unit tests share (link them into cmocka programs only). */
#ifndef PM3R_TEST_CHECK_H
#define PM3R_TEST_CHECK_H

#include <stddef.h>

#include "pm3r/pm3r_drive.h"

/* Fails the test, naming what, unless |got - want| <= tol (a NaN never passes). */
void check_close(double got, double want, double tol, const char *what);

/* check_close on each of three values (one per chain) against the same want. */
void check_close3(const double got[3], double want, double tol, const char *what);

/* Judges one setpoint refused by a core's three entry points (full path, fast path, inverse
 * kinematics): fails, naming what, unless every status is want (pm3r_status) and the outputs,
 * size bytes, still equal before (the pattern they were filled with), byte for byte. */
void check_refused(const char *what, int want, int s_full, int s_fast, int s_ik,
                   const void *outputs, const void *before, size_t size);

/* The compiled machine table's entry of that name (pm3r_machine_by_name); fails the test when
 * there is none. */
const pm3r_machine *check_machine(const char *name);

#endif
