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

static char output[8192];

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
           "--fv 150 --fi 30 --ff torque --following-error-max 2 --plant-timeout-ms 5000",
           1, "pm3rnone0: no such CAN interface");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_help),
        cmocka_unit_test(test_usage_errors),
        cmocka_unit_test(test_missing_channel),
        cmocka_unit_test(test_variant_and_params),
        cmocka_unit_test(test_closed_loop_options),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
