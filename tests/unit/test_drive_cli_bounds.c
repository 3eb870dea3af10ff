/* test_drive_cli_bounds.c: every numeric option of pm3r-drive is bounded by what the drive can
 * take, checked while the command line is read (exit 64 before any interface is opened), with
 * the bound in the message and in --help. The bounds are written out here from the drive's
 * documented rules (pm3r_drive.h: cycle 10..10000 us, watchdog at most 10 s and two cycles,
 * heartbeat at most 60 s, lead at most PM3R_DRIVE_LEAD_MAX_US; group stop 0..100 periods; the
 * servo's 256..2^24 counts; the closed loop's fv at most the fastest cycle rate / 4, kp at most
 * pi fv, fi at most fv / 2), not read from the program: an option dropped from its table, or a
 * bound changed there, fails here. A value at either end gets as far as the CAN interface
 * (pm3rnone0: exit 1, "no such CAN interface"), which proves nothing before it was refused. */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include <cmocka.h>

static char output[16384];

/* Runs pm3r-drive with args, both streams captured into output. Returns its exit status. */
static int drive(const char *args)
{
    char cmd[1024];
    snprintf(cmd, sizeof cmd, "%s %s 2>&1", PM3R_DRIVE_BIN, args);
    FILE *p = popen(cmd, "r");
    assert_non_null(p);
    const size_t n = fread(output, 1, sizeof output - 1, p);
    output[n] = '\0';
    const int rc = pclose(p);
    assert_true(WIFEXITED(rc));
    return WEXITSTATUS(rc);
}

typedef struct bound_case {
    const char *option;
    const char *below, *above; /* just outside each end */
    const char *lo, *hi;       /* each end, accepted (with `with` for the options they need) */
    const char *with;          /* other options a run at an end needs */
    const char *bound;         /* the bound as the message and --help give it */
} bound_case;

static const bound_case kCases[] = {
    {"--node", "0", "4", "1", "3", "", "1..3"},
    {"--cycle-rate", "99", "100001", "100", "100000", "--watchdog-ms 20", "100..100000 Hz (dividing 1e6)"},
    {"--watchdog-ms", "0", "10001", "1", "10000", "--cycle-rate 10000", "1..10000 ms (at least two cycles)"},
    {"--lead-ms", "-1", "1021", "0", "1020", "", "0..1020 ms (a whole number of cycles)"},
    {"--heartbeat-ms", "0", "60001", "1", "60000", "", "1..60000 ms"},
    {"--peer-timeout-periods", "-1", "101", "0", "100", "", "0..100 setpoint periods"},
    {"--encoder-cpr", "255", "16777217", "256", "16777216", "--closed-loop", "256..16777216 counts"},
    {"--kp", "0", "78540", "1e-9", "78539.8", "--closed-loop --cycle-rate 100000 --fv 25000",
     "0 < KP <= 78539.8 1/s (and KP <= pi FV)"},
    {"--fv", "0", "25000.001", "1e-3", "25000", "--closed-loop --cycle-rate 100000 --kp 1e-9 --fi 0",
     "0 < FV <= 25000 Hz (and FV <= cycle rate / 4)"},
    {"--fi", "-0.001", "12500.001", "0", "12500", "--closed-loop --cycle-rate 100000 --fv 25000",
     "0 <= FI <= 12500 Hz (and FI <= FV / 2)"},
    {"--following-error-max", "0", "256.001", "1e-9", "256", "--closed-loop", "0 < RAD <= 256 rad"},
    {"--plant-timeout-ms", "0", "60001", "1", "60000", "--closed-loop", "1..60000 ms"},
};
#define N_CASES (sizeof kCases / sizeof kCases[0])

/* The options a run needs but the one under test (--node comes from the case for --node). */
static void run_args(char *buf, size_t n, const bound_case *c, const char *value)
{
    const int is_node = strcmp(c->option, "--node") == 0;
    snprintf(buf, n, "--channel pm3rnone0 %s %s %s %s", is_node ? "" : "--node 1", c->with, c->option, value);
}

static void expect_refused(const bound_case *c, const char *value)
{
    char args[512], want[256];
    run_args(args, sizeof args, c, value);
    snprintf(want, sizeof want, "%s %s: expected %s", c->option, value, c->bound);
    const int rc = drive(args);
    if (rc != 64 || strstr(output, want) == NULL || strstr(output, "CAN interface") != NULL) {
        fail_msg("pm3r-drive %s: status %d (want 64), output:\n%s(want \"%s\", and no interface opened)", args,
                 rc, output, want);
    }
}

static void test_a_value_outside_its_bound_is_refused_before_anything_starts(void **s)
{
    (void)s;
    const char *not_numbers[] = {"nan", "-inf", "x", "1e999", "2.5x"};
    for (size_t k = 0; k < N_CASES; ++k) {
        expect_refused(&kCases[k], kCases[k].below);
        expect_refused(&kCases[k], kCases[k].above);
        for (size_t j = 0; j < sizeof not_numbers / sizeof not_numbers[0]; ++j) {
            expect_refused(&kCases[k], not_numbers[j]);
        }
    }
    /* Whole numbers only where the bound is one, and a rate that leaves no whole us. */
    expect_refused(&kCases[1], "2500.5");
    expect_refused(&kCases[1], "3000");
    expect_refused(&kCases[6], "65536.5");
}

static void test_each_end_is_accepted(void **s)
{
    (void)s;
    for (size_t k = 0; k < N_CASES; ++k) {
        const char *ends[2] = {kCases[k].lo, kCases[k].hi};
        for (int e = 0; e < 2; ++e) {
            char args[512];
            run_args(args, sizeof args, &kCases[k], ends[e]);
            const int rc = drive(args);
            if (rc != 1 || strstr(output, "pm3rnone0: no such CAN interface") == NULL) {
                fail_msg("pm3r-drive %s: status %d (want 1: as far as the interface), output:\n%s", args, rc,
                         output);
            }
        }
    }
}

static void test_every_bound_is_in_the_help(void **s)
{
    (void)s;
    assert_int_equal(drive("--help"), 0);
    for (size_t k = 0; k < N_CASES; ++k) {
        char line[128];
        snprintf(line, sizeof line, "  %s ", kCases[k].option);
        if (strstr(output, line) == NULL || strstr(output, kCases[k].bound) == NULL) {
            fail_msg("--help lacks %s or its bound \"%s\":\n%s", kCases[k].option, kCases[k].bound, output);
        }
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_a_value_outside_its_bound_is_refused_before_anything_starts),
        cmocka_unit_test(test_each_end_is_accepted),
        cmocka_unit_test(test_every_bound_is_in_the_help),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
