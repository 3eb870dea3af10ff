/* test_main.h: a cmocka program's main, written once (include it after <cmocka.h>). */
#ifndef PM3R_TEST_MAIN_H
#define PM3R_TEST_MAIN_H

/* The program's own path (argv[0]), for files a test writes beside it (tests/support/check.c
 * holds it). */
extern const char *pm3r_test_argv0;

/* main: runs the tests given (cmocka_unit_test(...) entries and the like) as one group with
 * the group's setup and teardown (NULL: none), and keeps argv[0] in pm3r_test_argv0. */
#define PM3R_TEST_MAIN(group_setup, group_teardown, ...)                  \
    int main(int argc, char **argv)                                        \
    {                                                                      \
        if (argc > 0) {                                                    \
            pm3r_test_argv0 = argv[0];                                     \
        }                                                                  \
        const struct CMUnitTest tests[] = {__VA_ARGS__};                   \
        return cmocka_run_group_tests(tests, group_setup, group_teardown); \
    }

#endif
