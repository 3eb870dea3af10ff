/* test_qemu.c: the Cortex-M images under QEMU, checked from the host (cmocka).
 *
 *   test_qemu --top DIR --work DIR [--smoke ELF:BOARD]... [--vecrun ELF:BOARD:VARIANT]...
 *             [--drive ELF:BOARD:VARIANT]... [--rate HZ]
 *   test_qemu --top DIR --work DIR --write VARIANT...   (vector files for make firmware-icount)
 *
 * Harness checks, on each smoke image (no core involved): a run that passes exits 0 and says
 * what it should; a run's exit status reaches the host unchanged (3 stays 3, so a failing run
 * fails its test); a fault ends the run at once with the fault handler's status; a hang is cut
 * by the time limit and reported as 124; a file makes the round trip through semihosted
 * fopen/fread/fwrite byte for byte.
 *
 * Vector checks, for each vecrun image and each built-in trajectory of the reference: the
 * reference's vectors (tests/support/vectors.h) are written to files, vecrun runs the image's
 * core on them under QEMU, and the outputs file is compared with the reference per quantity
 * with the variant's tolerances, exactly as the host tests compare the host build.
 *
 * Drive checks, for each drive image (firmware/port/cortexm/pm3r_drive_image.c): it runs its
 * own conversation through the mailbox port and must pass its checks (exit 0); each status it
 * printed is judged against the reference at the setpoint it answers (qemu_drive.h). */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <cmocka.h>

#include "qemu_drive.h"
#include "qemu_run.h"
#include "qemu_vectors.h"

#define MAX_IMAGES 16
#define MAX_CASES 256
#define OUTPUT_MAX 8192
/* Seconds a run may take: a vector run takes about a second; a hang is cut sooner. */
#define RUN_SECONDS 60
#define HANG_SECONDS 2
/* Exit status of a run that took an exception (firmware/targets/common/startup.h). */
#define EXIT_FAULT 0x7E

static const char *top_dir = ".";
static const char *work_dir = "build/qemu";

typedef struct test_case {
    qemu_image image;
    const char *variant;    /* "f32" or "q31" (vector cases) */
    int trajectory;         /* index into the reference's built-in trajectories */
    char name[160];
} test_case;

static test_case cases[MAX_CASES];
static size_t case_count;

static const char *const *argv_of(const char *a0, const char *a1, const char *a2,
                                  const char *a3)
{
    static const char *args[5];
    args[0] = a0;
    args[1] = a1;
    args[2] = a2;
    args[3] = a3;
    args[4] = NULL;
    return args;
}

/* --- harness checks ------------------------------------------------------------------------ */

static void test_smoke_hello(void **state)
{
    const test_case *tc = *state;
    char out[OUTPUT_MAX];
    const int status = qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                                argv_of("hello", NULL, NULL, NULL), out, sizeof out);
    assert_int_equal(status, 0);
    /* H_10 = sum_{k=1..10} 1/k = 7381/2520 = 2.9289683 (exact fraction, by hand). The float
     * sum of 10 terms errs by at most 10 roundings of partial sums below 3, 10 * 3 * 2^-24 =
     * 1.8e-6, and printing rounds to 1e-6: so within 3 units of 2928968. */
    const char *p = strstr(out, "H_10 = ");
    assert_non_null(p);
    const long millionths = strtol(p + 7, NULL, 10);
    assert_in_range(millionths, 2928968 - 3, 2928968 + 3);
}

static void test_smoke_exit_status(void **state)
{
    const test_case *tc = *state;
    assert_int_equal(qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                              argv_of("exit", "3", NULL, NULL), NULL, 0),
                     3);
    assert_int_equal(qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                              argv_of("exit", "0", NULL, NULL), NULL, 0),
                     0);
}

static void test_smoke_fault(void **state)
{
    const test_case *tc = *state;
    char out[OUTPUT_MAX];
    const int status = qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                                argv_of("fault", NULL, NULL, NULL), out, sizeof out);
    assert_int_equal(status, EXIT_FAULT);
    /* An undefined instruction is a UsageFault on ARMv7-M, escalated to HardFault (exception
     * 3) because UsageFault is not enabled; a HardFault directly on ARMv6-M. */
    assert_non_null(strstr(out, "fault, exception 03"));
}

static void test_smoke_hang(void **state)
{
    const test_case *tc = *state;
    assert_int_equal(qemu_run(top_dir, &tc->image, work_dir, HANG_SECONDS,
                              argv_of("hang", NULL, NULL, NULL), NULL, 0),
                     124);
}

static void test_smoke_copy(void **state)
{
    const test_case *tc = *state;
    char in_path[512], out_path[512];
    snprintf(in_path, sizeof in_path, "%s/smoke_in.bin", work_dir);
    snprintf(out_path, sizeof out_path, "%s/smoke_out.bin", work_dir);
    /* 3000 bytes of a linear congruential sequence: every byte value, not a multiple of the
     * target's 256-byte buffer. */
    unsigned char data[3000];
    uint32_t x = 12345u;
    for (size_t i = 0; i < sizeof data; ++i) {
        x = x * 1103515245u + 12345u;
        data[i] = (unsigned char)(x >> 16);
    }
    FILE *f = fopen(in_path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(data, 1, sizeof data, f), sizeof data);
    assert_int_equal(fclose(f), 0);
    remove(out_path);
    assert_int_equal(qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                              argv_of("copy", "smoke_in.bin", "smoke_out.bin", NULL), NULL, 0),
                     0);
    unsigned char back[sizeof data + 1];
    f = fopen(out_path, "rb");
    assert_non_null(f);
    const size_t got = fread(back, 1, sizeof back, f);
    fclose(f);
    assert_int_equal(got, sizeof data);
    assert_memory_equal(back, data, sizeof data);
}

/* --- vector checks ------------------------------------------------------------------------- */

static void test_vectors(void **state)
{
    const test_case *tc = *state;
    char stem[256], params[320], inputs[320], outputs[320];
    snprintf(stem, sizeof stem, "%s_%s", tc->variant, qemu_vectors_trajectory_name(tc->trajectory));
    snprintf(params, sizeof params, "%s.params", stem);
    snprintf(inputs, sizeof inputs, "%s.inputs", stem);
    /* One outputs file per image, so a stale file of another image is never compared. */
    const char *base = strrchr(tc->image.elf, '/');
    snprintf(outputs, sizeof outputs, "%s.%s.outputs", stem, base != NULL ? base + 1 : tc->image.elf);
    char path[768];
    snprintf(path, sizeof path, "%s/%s", work_dir, outputs);
    remove(path);

    qemu_vectors *vec = NULL;
    assert_int_equal(qemu_vectors_write(tc->variant, tc->trajectory, work_dir, params, inputs,
                                        &vec),
                     0);
    char out[OUTPUT_MAX];
    const int status = qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                                argv_of("vectors", params, inputs, outputs), out, sizeof out);
    assert_int_equal(status, 0);
    assert_non_null(strstr(out, "records"));
    const int failures = qemu_vectors_check(vec, path);
    qemu_vectors_free(vec);
    assert_int_equal(failures, 0);
}

/* The fixed-point core's exact 64-bit products and dot products on the target (Thumb-1
 * assembly on the M0+) against the compiler's multiply: vecrun checks each itself and says how
 * many. */
static void test_products(void **state)
{
    const test_case *tc = *state;
    char out[OUTPUT_MAX];
    const int status = qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS,
                                argv_of("products", NULL, NULL, NULL), out, sizeof out);
    if (status != 0) {
        fprintf(stderr, "%s", out);
    }
    assert_int_equal(status, 0);
    const char *ok = strstr(out, "products ok ");
    assert_non_null(ok);
    const unsigned long checked = strtoul(ok + strlen("products ok "), NULL, 10);
    assert_true(checked >= 65000u);
}

/* --- drive images ------------------------------------------------------------------------- */

static void test_drive_image(void **state)
{
    const test_case *tc = *state;
    static char out[65536];
    const int status = qemu_run(top_dir, &tc->image, work_dir, RUN_SECONDS, argv_of(NULL, NULL, NULL, NULL),
                                out, sizeof out);
    /* qemu_run echoes what the image printed, so a failure shows its own messages. */
    const char *summary = strstr(out, ": all checks passed");
    assert_int_equal(status, 0);
    assert_non_null(summary);
    /* The parameter phase ran: a set pushed through the port, and the reboot from the port's
     * store came up with it (the image checks it too; here that the phase was not skipped). */
    unsigned pushed = 0u, booted = 1u;
    const char *params = strstr(out, "params pushed 0x");
    assert_non_null(params);
    assert_int_equal(sscanf(params, "params pushed 0x%x booted 0x%x", &pushed, &booted), 2);
    assert_int_equal(pushed, booted);
    const char *base = strrchr(tc->image.elf, '/');
    assert_int_equal(qemu_drive_check(top_dir, base != NULL ? base + 1 : tc->image.elf, tc->variant, out), 0);
}

/* --- vector files for the instruction counts (make firmware-icount) ------------------------- */

/* Writes dir/VARIANT.params and dir/VARIANT_all.inputs: every built-in trajectory's inputs one
 * after the other, from which vecrun icount takes evenly spaced records. Returns 0 or 1. */
static int write_icount_files(const char *variant)
{
    char all_path[768];
    snprintf(all_path, sizeof all_path, "%s/%s_all.inputs", work_dir, variant);
    FILE *all = fopen(all_path, "wb");
    if (all == NULL) {
        fprintf(stderr, "test_qemu: cannot write %s\n", all_path);
        return 1;
    }
    int rc = 0;
    for (int t = 0; t < qemu_vectors_trajectory_count() && rc == 0; ++t) {
        char params[64], inputs[64], path[768];
        snprintf(params, sizeof params, "%s.params", variant);
        snprintf(inputs, sizeof inputs, "%s_one.inputs", variant);
        qemu_vectors *vec = NULL;
        if (qemu_vectors_write(variant, t, work_dir, params, inputs, &vec) != 0) {
            rc = 1;
            break;
        }
        qemu_vectors_free(vec);
        snprintf(path, sizeof path, "%s/%s", work_dir, inputs);
        FILE *one = fopen(path, "rb");
        if (one == NULL) {
            rc = 1;
            break;
        }
        char buf[4096];
        size_t n;
        while ((n = fread(buf, 1, sizeof buf, one)) > 0) {
            if (fwrite(buf, 1, n, all) != n) {
                rc = 1;
            }
        }
        fclose(one);
        remove(path);
    }
    if (fclose(all) != 0) {
        rc = 1;
    }
    return rc;
}

/* --- command line -------------------------------------------------------------------------- */

/* Splits "A:B[:C]" in place. Returns the number of fields. */
static int split_spec(char *spec, char **fields, int max)
{
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(spec, ":", &save); tok != NULL && n < max;
         tok = strtok_r(NULL, ":", &save)) {
        fields[n++] = tok;
    }
    return n;
}

/* Whether argv[*i] is option `opt` with a value (then *i moves onto it): 1 with the value's
 * `want` fields in fields (ELF:BOARD, or ELF:BOARD:VARIANT for 3), 0 for another option, -1
 * (said) for a value with another number of fields. */
static int spec_option(int argc, char **argv, int *i, const char *opt, int want, char *fields[3])
{
    if (strcmp(argv[*i], opt) != 0 || *i + 1 >= argc) {
        return 0;
    }
    if (split_spec(argv[++*i], fields, 3) != want) {
        fprintf(stderr, "test_qemu: %s wants ELF:BOARD%s\n", opt, want == 3 ? ":VARIANT" : "");
        return -1;
    }
    return 1;
}

static test_case *add_case(const qemu_image *image, const char *what)
{
    if (case_count == MAX_CASES) {
        fprintf(stderr, "test_qemu: too many cases\n");
        exit(2);
    }
    test_case *tc = &cases[case_count++];
    tc->image = *image;
    tc->variant = "";
    tc->trajectory = -1;
    const char *base = strrchr(image->elf, '/');
    snprintf(tc->name, sizeof tc->name, "%s %s", base != NULL ? base + 1 : image->elf, what);
    return tc;
}

int main(int argc, char **argv)
{
    static struct CMUnitTest tests[MAX_CASES];
    size_t n_tests = 0;
    double rate = 0.0;
    int hang_added = 0;
    for (int i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--top") == 0 && i + 1 < argc) {
            top_dir = argv[++i];
        } else if (strcmp(argv[i], "--work") == 0 && i + 1 < argc) {
            work_dir = argv[++i];
        } else if (strcmp(argv[i], "--rate") == 0 && i + 1 < argc) {
            rate = strtod(argv[++i], NULL);
        }
    }
    mkdir(work_dir, 0777);
    int wrote = 0;
    for (int i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--write") == 0 && i + 1 < argc) {
            if (qemu_vectors_init(top_dir, rate) != 0 || write_icount_files(argv[++i]) != 0) {
                return 1;
            }
            wrote = 1;
        }
    }
    if (wrote) {
        return 0;
    }
    for (int i = 1; i < argc; ++i) {
        char *fields[3];
        const int smoke_spec = spec_option(argc, argv, &i, "--smoke", 2, fields);
        const int vecrun_spec = smoke_spec == 0 ? spec_option(argc, argv, &i, "--vecrun", 3, fields) : 0;
        if (smoke_spec < 0 || vecrun_spec < 0) {
            return 2;
        }
        if (smoke_spec) {
            const qemu_image image = {fields[0], fields[1]};
            static const struct {
                const char *what;
                CMUnitTestFunction fn;
            } smoke[] = {{"hello", test_smoke_hello},
                         {"exit status", test_smoke_exit_status},
                         {"fault", test_smoke_fault},
                         {"copy", test_smoke_copy}};
            for (size_t k = 0; k < sizeof smoke / sizeof smoke[0]; ++k) {
                test_case *tc = add_case(&image, smoke[k].what);
                tests[n_tests++] = (struct CMUnitTest){tc->name, smoke[k].fn, NULL, NULL, tc};
            }
            /* The time limit is the host's, the same for every board: one hang is enough. */
            if (!hang_added) {
                test_case *tc = add_case(&image, "hang");
                tests[n_tests++] = (struct CMUnitTest){tc->name, test_smoke_hang, NULL, NULL, tc};
                hang_added = 1;
            }
        } else if (vecrun_spec) {
            const qemu_image image = {fields[0], fields[1]};
            if (qemu_vectors_init(top_dir, rate) != 0) {
                fprintf(stderr, "test_qemu: the reference could not be set up\n");
                return 2;
            }
            if (strcmp(fields[2], "q31") == 0) {
                test_case *tc = add_case(&image, "products");
                tests[n_tests++] = (struct CMUnitTest){tc->name, test_products, NULL, NULL, tc};
            }
            for (int t = 0; t < qemu_vectors_trajectory_count(); ++t) {
                char what[96];
                snprintf(what, sizeof what, "vectors %s", qemu_vectors_trajectory_name(t));
                test_case *tc = add_case(&image, what);
                tc->variant = fields[2];
                tc->trajectory = t;
                tests[n_tests++] = (struct CMUnitTest){tc->name, test_vectors, NULL, NULL, tc};
            }
        }
    }
    for (int i = 1; i < argc; ++i) {
        char *fields[3];
        const int drive_spec = spec_option(argc, argv, &i, "--drive", 3, fields);
        if (drive_spec < 0) {
            return 2;
        }
        if (drive_spec) {
            const qemu_image image = {fields[0], fields[1]};
            test_case *tc = add_case(&image, "drive vs reference");
            tc->variant = fields[2];
            tests[n_tests++] = (struct CMUnitTest){tc->name, test_drive_image, NULL, NULL, tc};
        }
    }
    if (n_tests == 0) {
        fprintf(stderr, "test_qemu: no image given\n");
        return 2;
    }
    return _cmocka_run_group_tests("qemu", tests, n_tests, NULL, NULL);
}
