/* test_drive_cli.c: pm3r-drive builds and starts here, and fails clearly where it cannot run:
 * this machine's kernel has no CAN (docs/testbed.md), so any channel is either missing or not a CAN
 * interface. Exit statuses (pm3r_drive_main.c): 0 for --help, 64 for a usage error, 1 for an
 * error, each with its message on stderr. The drive itself is run on vcan0 in the VM by the
 * bridge's tests. */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include <cmocka.h>

#include "test_main.h"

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

static void expect(const char *args, int status, const char *text)
{
    const int rc = drive(args);
    if (rc != status || strstr(output, text) == NULL) {
        fail_msg("pm3r-drive %s: status %d (want %d), output:\n%s(want it to hold \"%s\")", args, rc, status,
                 output, text);
    }
}

static void test_help(void **s)
{
    (void)s;
    expect("--help", 0, "usage: pm3r-drive --channel IF --node N");
    expect("--help", 0, "--lockstep");
    expect("--help", 0, "--realtime");
}

static void test_usage_errors(void **s)
{
    (void)s;
    expect("", 64, "--channel and --node are required");
    expect("--channel vcan0", 64, "--channel and --node are required");
    expect("--channel vcan0 --node 0", 64, "--node 0: expected 1..3");
    expect("--channel vcan0 --node 4", 64, "--node 4: expected 1..3");
    expect("--channel vcan0 --node 1 --variant f64", 64, "--variant f64: expected f32 or q31");
    expect("--channel vcan0 --node 1 --cycle-rate 3000", 64, "--cycle-rate 3000");
    expect("--channel vcan0 --node 1 --bogus 1", 64, "--bogus: unknown option");
    expect("--channel vcan0 --node 1 --peer-timeout-periods 101", 64,
           "--peer-timeout-periods 101: expected 0..100 setpoint periods");
    expect("--channel vcan0 --node 1 --peer-timeout-periods -1", 64,
           "--peer-timeout-periods -1: expected 0..100 setpoint periods");
    expect("--help", 0, "--peer-timeout-periods N");
    expect("--channel vcan0 --node", 64, "--node: unknown option or missing value");
}

static void test_missing_channel(void **s)
{
    (void)s;
    expect("--channel pm3rnone0 --node 1", 1, "pm3r-drive: pm3rnone0: no such CAN interface");
    expect("--channel pm3rnone0 --node 3 --realtime --params " PM3R_TOP "/host/params/default.json", 1,
           "pm3rnone0: no such CAN interface");
    expect("--channel lo --node 2", 1, "pm3r-drive: lo: not a CAN interface");
}

/* The variant and the machine are checked before the channel: their errors come first. */
static void test_variant_and_params(void **s)
{
    (void)s;
#if PM3R_DRIVE_HAVE_Q31
    expect("--channel pm3rnone0 --node 1 --variant q31", 1, "pm3rnone0: no such CAN interface");
#else
    expect("--channel pm3rnone0 --node 1 --variant q31", 1, "--variant q31: not built into this program");
#endif
    expect("--channel pm3rnone0 --node 1 --params /nonexistent.json", 1, "/nonexistent.json: No such file");
    char path[] = "/tmp/pm3r_cli_XXXXXX";
    const int fd = mkstemp(path);
    assert_true(fd >= 0);
    FILE *f = fdopen(fd, "w");
    fputs("{\"gravity\": \"down\"}", f);
    fclose(f);
    char args[256];
    snprintf(args, sizeof args, "--channel pm3rnone0 --node 1 --params %s", path);
    expect(args, 1, path);
    remove(path);
}

/* The closed-loop options, each bounded with its bound in the message; a good set gets as far
 * as the channel. */
static void test_closed_loop_options(void **s)
{
    (void)s;
    expect("--help", 0, "--closed-loop");
    const char *base = "--channel pm3rnone0 --node 1 --closed-loop";
    const char *cases[][2] = {
        {"--encoder-cpr 100", "--encoder-cpr 100: expected 256..16777216"},
        {"--encoder-cpr 2x", "--encoder-cpr 2x: expected 256..16777216"},
        {"--kp 0", "--kp 0: expected 0 < KP <= 78539.8 1/s (and KP <= pi FV)"},
        {"--kp 400", "--kp 400: above pi FV (314.159 1/s)"},
        {"--fv -1", "--fv -1: expected 0 < FV <= 25000 Hz (and FV <= cycle rate / 4)"},
        {"--fv 3000", "--fv 3000: above the cycle rate / 4 (2500 Hz)"},
        {"--fv 100 --fi 60", "--fi 60: above FV / 2 (50 Hz)"},
        {"--fi nan", "--fi nan: expected 0 <= FI <= 12500 Hz (and FI <= FV / 2)"},
        {"--ff maybe", "--ff maybe: expected on, off, torque or friction"},
        {"--following-error-max 0", "--following-error-max 0: expected 0 < RAD <= 256 rad"},
        {"--following-error-max 300", "--following-error-max 300: expected 0 < RAD <= 256"},
        {"--plant-timeout-ms 0", "--plant-timeout-ms 0: expected 1..60000"},
        {"--encoder-hold-cycles 101", "--encoder-hold-cycles 101: expected 0..100 cycles"},
        {"--encoder-hold-cycles -1", "--encoder-hold-cycles -1: expected 0..100 cycles"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; ++k) {
        char args[256];
        snprintf(args, sizeof args, "%s %s", base, cases[k][0]);
        expect(args, 64, cases[k][1]);
    }
    expect("--channel pm3rnone0 --node 1 --closed-loop --cycle-rate 40000 --fv 100", 64,
           "--closed-loop needs an even cycle period");
    expect("--channel pm3rnone0 --node 1 --closed-loop --cycle-rate 100000 --fv 2500 --kp 1000", 1,
           "pm3rnone0: no such CAN interface");
    expect("--channel pm3rnone0 --node 2 --closed-loop --plant-channel pm3rnone1 --encoder-cpr 65536 --kp 80 "
           "--fv 150 --fi 30 --ff torque --following-error-max 2 --plant-timeout-ms 5000 --encoder-hold-cycles 100",
           1, "pm3rnone0: no such CAN interface");
}

/* The bounds: every numeric option of pm3r-drive is bounded by what the drive can
 * take, checked while the command line is read (exit 64 before any interface is opened), with
 * the bound in the message and in --help. The bounds are written out here from the drive's
 * documented rules (pm3r_drive.h: cycle 10..10000 us, watchdog at most 10 s and two cycles,
 * heartbeat at most 60 s, lead at most PM3R_DRIVE_LEAD_MAX_US; group stop 0..100 periods; the
 * servo's 256..2^24 counts; the closed loop's fv at most the fastest cycle rate / 4, kp at most
 * pi fv, fi at most fv / 2), not read from the program: an option dropped from its table, or a
 * bound changed there, fails here. A value at either end gets as far as the CAN interface
 * (pm3rnone0: exit 1, "no such CAN interface"), which proves nothing before it was refused. */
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

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_help),
               cmocka_unit_test(test_usage_errors),
               cmocka_unit_test(test_missing_channel),
               cmocka_unit_test(test_variant_and_params),
               cmocka_unit_test(test_closed_loop_options),
               cmocka_unit_test(test_a_value_outside_its_bound_is_refused_before_anything_starts),
               cmocka_unit_test(test_each_end_is_accepted),
               cmocka_unit_test(test_every_bound_is_in_the_help))
