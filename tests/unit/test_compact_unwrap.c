/* test_compact_unwrap.c: the compact profile's unwrap rule in C over the edge cases of
 * tests/support/compact_unwrap.txt, which the Python rule (pm3r_hil.can.protocol.unwrap_low,
 * tests/python/test_compact_unwrap.py) must give too: SetpointCompact's 16-bit time and 8-bit
 * seq through the drive library (a drive on the fake port takes the frames; the knot it keeps,
 * or its refused count, is the answer), Compact_1's 24-bit theta_cmd through the generated
 * pack and unpack the drive sends it with (the pack keeps the low 24 bits). Both variants. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "test_main.h"

#define NODE 1u
#define MAX_CASES 64
#define REFUSED INT64_MIN

typedef struct unwrap_case {
    char kind[8];
    long long a[2];
    int64_t want; /* REFUSED for a refused step */
    int line;
} unwrap_case;

static unwrap_case cases[MAX_CASES];
static size_t case_count;
static pm3r_drive drive;
static fake_port port;
static const int32_t kZero[3][3];

/* The file's cases (one a line: KIND, one or two integers, WANT; '#' to the end of a line is
 * a comment). */
static int load_cases(void **s)
{
    (void)s;
    FILE *f = fopen(PM3R_TOP "/tests/support/compact_unwrap.txt", "r");
    if (f == NULL) {
        fprintf(stderr, "test_compact_unwrap: cannot open tests/support/compact_unwrap.txt\n");
        return -1;
    }
    char line[256];
    int n = 0;
    case_count = 0u;
    while (fgets(line, sizeof line, f) != NULL) {
        ++n;
        char *hash = strchr(line, '#');
        if (hash != NULL) {
            *hash = '\0';
        }
        char kind[8], w1[24], w2[24], w3[24];
        const int got = sscanf(line, "%7s %23s %23s %23s", kind, w1, w2, w3);
        if (got <= 0) {
            continue;
        }
        const int arity = strcmp(kind, "theta") == 0 ? 1 : 2;
        if (got != arity + 2 || case_count >= MAX_CASES) {
            fprintf(stderr, "compact_unwrap.txt:%d: not a case\n", n);
            fclose(f);
            return -1;
        }
        unwrap_case *c = &cases[case_count++];
        snprintf(c->kind, sizeof c->kind, "%s", kind);
        c->line = n;
        c->a[0] = strtoll(w1, NULL, 10);
        c->a[1] = arity == 2 ? strtoll(w2, NULL, 10) : 0;
        const char *want = arity == 2 ? w3 : w2;
        c->want = strcmp(want, "refused") == 0 ? REFUSED : (int64_t)strtoll(want, NULL, 10);
    }
    fclose(f);
    return case_count > 0u ? 0 : -1;
}

static const pm3r_drive_knot *newest_knot(const pm3r_drive *d)
{
    return &d->knot[(d->knot_first + d->knot_count - 1u) % PM3R_DRIVE_KNOTS];
}

/* A stream's first SetpointCompact (seq, time low bits t_us) with the drive's clock at
 * clock_us; its knot is the newest. */
static void first_setpoint(pm3r_drive_variant v, uint32_t clock_us, unsigned seq, uint32_t t_us)
{
    assert_int_equal(fake_drive_init(&drive, &port, NODE, v, PM3R_DRIVE_LOCKSTEP), 0);
    drive.config.watchdog_us = 40000u; /* room for the longest step the time's 16 bits allow */
    fake_send_command(&drive, &port, PM3R_DRIVE_CMD_ENABLE, 1u);
    assert_int_equal(drive.state, PM3R_DRIVE_ENABLED);
    drive.now_us = clock_us;
    pm3r_can_frame f;
    fake_setpoint_compact_raw(&f, seq, t_us, kZero);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.cnt.setpoints, 1u);
    assert_int_equal(drive.knot_count, 1u);
}

/* The next setpoint of the stream: the newest knot's time (or seq), or REFUSED. */
static int64_t next_setpoint(unsigned seq, uint32_t t_us, int want_seq)
{
    const pm3r_drive_counters before = drive.cnt;
    pm3r_can_frame f;
    fake_setpoint_compact_raw(&f, seq, t_us, kZero);
    fake_send_frame(&drive, &port, &f);
    assert_int_equal(drive.cnt.bad_range, before.bad_range);
    if (drive.cnt.refused != before.refused) {
        assert_int_equal(drive.cnt.setpoints, before.setpoints);
        return REFUSED;
    }
    assert_int_equal(drive.cnt.setpoints, before.setpoints + 1u);
    return want_seq ? (int64_t)newest_knot(&drive)->seq : (int64_t)newest_knot(&drive)->t_us;
}

/* Compact_1's theta_cmd field of a drive angle raw (2^-20 rad), packed and unpacked. */
static int64_t theta_field(int32_t raw)
{
    struct pm3r_can_compact_1_t c;
    memset(&c, 0, sizeof c);
    c.theta_cmd = raw;
    uint8_t buf[PM3R_CAN_COMPACT_1_LENGTH];
    assert_true(pm3r_can_compact_1_pack(buf, &c, sizeof buf) == (int)sizeof buf);
    struct pm3r_can_compact_1_t u;
    assert_int_equal(pm3r_can_compact_1_unpack(&u, buf, sizeof buf), 0);
    return u.theta_cmd;
}

static int64_t c_rule(pm3r_drive_variant v, const unwrap_case *c)
{
    const uint32_t a0 = (uint32_t)c->a[0], a1 = (uint32_t)c->a[1];
    if (strcmp(c->kind, "theta") == 0) {
        return theta_field((int32_t)c->a[0]);
    }
    if (strcmp(c->kind, "first") == 0) {
        first_setpoint(v, a0, 0u, a1);
        return newest_knot(&drive)->t_us;
    }
    if (strcmp(c->kind, "next") == 0) {
        first_setpoint(v, a0, 0u, a0);
        assert_int_equal(newest_knot(&drive)->t_us, a0);
        return next_setpoint(1u, a1, 0);
    }
    assert_string_equal(c->kind, "seq");
    first_setpoint(v, 0u, a0, 0u);
    assert_int_equal(newest_knot(&drive)->seq, a0);
    return next_setpoint(a1, 400u, 1);
}

static const char *answer_text(char *buf, size_t size, int64_t answer)
{
    if (answer == REFUSED) {
        return "refused";
    }
    snprintf(buf, size, "%lld", (long long)answer);
    return buf;
}

static void test_c_rule_gives_the_vectors(void **s)
{
    (void)s;
    static const pm3r_drive_variant kVariants[2] = {PM3R_DRIVE_F32, PM3R_DRIVE_Q31};
    int wrong = 0;
    for (int v = 0; v < 2; ++v) {
        for (size_t k = 0; k < case_count; ++k) {
            const int64_t have = c_rule(kVariants[v], &cases[k]);
            if (have != cases[k].want) {
                char h[24], w[24];
                fprintf(stderr, "compact_unwrap.txt:%d: %s: C %s, file %s (%s)\n", cases[k].line,
                        cases[k].kind, answer_text(h, sizeof h, have),
                        answer_text(w, sizeof w, cases[k].want), v == 0 ? "f32" : "q31");
                ++wrong;
            }
        }
    }
    assert_int_equal(wrong, 0);
}

PM3R_TEST_MAIN(load_cases, NULL,
               cmocka_unit_test(test_c_rule_gives_the_vectors))
