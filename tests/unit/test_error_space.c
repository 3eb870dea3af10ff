/* test_error_space.c: the error codes form one space. No negative number means two things
 * across pm3r_status, pm3r_port_err, pm3r_drive_err and pm3r_servo_err (the drive's port codes
 * are the port's own, handed on), and each enum's text function names every code of it. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_port.h"
#include "pm3r/pm3r_servo.h"
#include "pm3r/pm3r_status.h"
#include "test_main.h"

typedef struct {
    int code;
    const char *name;
    int family; /* 0 status, 1 port, 2 drive, 3 servo */
} code_case;

static const code_case kCodes[] = {
    {PM3R_ERR_PARAM, "PM3R_ERR_PARAM", 0},
    {PM3R_ERR_NOT_FINITE, "PM3R_ERR_NOT_FINITE", 0},
    {PM3R_ERR_INPUT_LIMIT, "PM3R_ERR_INPUT_LIMIT", 0},
    {PM3R_ERR_UNREACHABLE, "PM3R_ERR_UNREACHABLE", 0},
    {PM3R_ERR_STROKE, "PM3R_ERR_STROKE", 0},
    {PM3R_ERR_INVERSE_SINGULAR, "PM3R_ERR_INVERSE_SINGULAR", 0},
    {PM3R_ERR_DIRECT_SINGULAR, "PM3R_ERR_DIRECT_SINGULAR", 0},
    {PM3R_ERR_OVERFLOW, "PM3R_ERR_OVERFLOW", 0},
    {PM3R_PORT_ERR_AGAIN, "PM3R_PORT_ERR_AGAIN", 1},
    {PM3R_PORT_ERR_IO, "PM3R_PORT_ERR_IO", 1},
    {PM3R_PORT_ERR_DOWN, "PM3R_PORT_ERR_DOWN", 1},
    {PM3R_DRIVE_ERR_ARG, "PM3R_DRIVE_ERR_ARG", 2},
    {PM3R_DRIVE_ERR_CONFIG, "PM3R_DRIVE_ERR_CONFIG", 2},
    {PM3R_DRIVE_ERR_MACHINE, "PM3R_DRIVE_ERR_MACHINE", 2},
    {PM3R_DRIVE_ERR_VARIANT, "PM3R_DRIVE_ERR_VARIANT", 2},
    {PM3R_DRIVE_ERR_PORT, "PM3R_DRIVE_ERR_PORT", 2},
    {PM3R_DRIVE_ERR_STATE, "PM3R_DRIVE_ERR_STATE", 2},
    {PM3R_SERVO_ERR_ARG, "PM3R_SERVO_ERR_ARG", 3},
    {PM3R_SERVO_ERR_PARAM, "PM3R_SERVO_ERR_PARAM", 3},
    {PM3R_SERVO_ERR_RANGE, "PM3R_SERVO_ERR_RANGE", 3},
};
#define N_CODES (sizeof kCodes / sizeof kCodes[0])

/* Every error negative, and no number twice (0 is every enum's OK). */
static void test_numbers_apart(void **s)
{
    (void)s;
    for (size_t i = 0; i < N_CODES; ++i) {
        assert_true(kCodes[i].code < 0);
        for (size_t j = i + 1u; j < N_CODES; ++j) {
            if (kCodes[i].code == kCodes[j].code) {
                fail_msg("%s and %s are both %d", kCodes[i].name, kCodes[j].name, kCodes[i].code);
            }
        }
    }
    /* The drive hands a port's result on as that very number. */
    assert_int_equal(PM3R_DRIVE_ERR_PORT_AGAIN, PM3R_PORT_ERR_AGAIN);
    assert_int_equal(PM3R_DRIVE_ERR_PORT_IO, PM3R_PORT_ERR_IO);
    assert_int_equal(PM3R_DRIVE_ERR_PORT_DOWN, PM3R_PORT_ERR_DOWN);
}

static const char *text_of(int family, int code)
{
    switch (family) {
    case 0: return pm3r_status_str((pm3r_status)code);
    case 2:
    case 1: return pm3r_drive_err_str(code);
    default: return pm3r_servo_err_str(code);
    }
}

/* Each code has its own text in its family's function; a number of another family is unknown
 * there (the servo's and the drive's), so a text cannot name a code it does not have. */
static void test_texts(void **s)
{
    (void)s;
    for (size_t i = 0; i < N_CODES; ++i) {
        const char *t = text_of(kCodes[i].family, kCodes[i].code);
        assert_non_null(t);
        if (strcmp(t, "unknown error") == 0 || strstr(t, "unknown") == t) {
            fail_msg("%s has no text", kCodes[i].name);
        }
        for (size_t j = 0; j < N_CODES; ++j) {
            if (j != i && kCodes[j].family == kCodes[i].family) {
                assert_string_not_equal(t, text_of(kCodes[j].family, kCodes[j].code));
            }
        }
    }
    assert_string_equal(pm3r_servo_err_str(PM3R_DRIVE_ERR_ARG), "unknown error");
    assert_string_equal(pm3r_drive_err_str(PM3R_SERVO_ERR_ARG), "unknown error");
    assert_string_equal(pm3r_drive_err_str(PM3R_ERR_PARAM), "unknown error");
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_numbers_apart),
               cmocka_unit_test(test_texts))
