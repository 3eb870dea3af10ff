/* test_plant_protocol_regen.c: the committed firmware/src/protocol/pm3r_plant_can.{c,h} are
 * exactly what cantools generates from firmware/protocol/pm3r_plant.dbc (the plant bus between
 * the drives and pm3r-plant). Runs tools/gen_pm3r_can.py --protocol pm3r_plant --check with the
 * project's venv: it regenerates in memory and fails, printing a diff, on any difference.
 * Negative controls prove the check can fail: a copy of the DBC with the torque's scale
 * changed in all three PlantTorque_N must not match the committed code, a DBC where only
 * PlantTorque_1 changed is refused (the drives pack every node's torque with the node-1
 * functions), and so is one whose PlantEncoder is not at 0x210. */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include <cmocka.h>

#define PY PM3R_TOP "/.venv/bin/python"
#define GEN PM3R_TOP "/tools/gen_pm3r_can.py"
#define DBC PM3R_TOP "/firmware/protocol/pm3r_plant.dbc"

/* PlantTorque_N.tau at 2^-24 N*m, and the same field at 2^-23. */
#define TAU_2_24 " SG_ tau : 32|32@1- (5.960464477539063e-08,0)"
#define TAU_2_23 " SG_ tau : 32|32@1- (1.1920928955078125e-07,0)"

static int run(const char *cmd)
{
    const int rc = system(cmd);
    if (rc == -1 || !WIFEXITED(rc)) {
        fail_msg("could not run: %s", cmd);
    }
    return WEXITSTATUS(rc);
}

static void test_committed_code_matches_the_dbc(void **s)
{
    (void)s;
    if (run("test -x " PY) != 0) {
        fail_msg("no venv at %s: run `make test-unit` (it builds .venv), or `tools/ensure-deps.sh venv`", PY);
    }
    assert_int_equal(run(PY " " GEN " --protocol pm3r_plant --check"), 0);
}

/* Writes a copy of the DBC with every occurrence of `from` (all = 1) or the first only
 * replaced by `to` into dir/pm3r_plant.dbc. */
static void edited_copy(const char *dir, const char *from, const char *to, int all)
{
    FILE *in = fopen(DBC, "rb");
    assert_non_null(in);
    static char text[1 << 18];
    const size_t n = fread(text, 1, sizeof text - 1, in);
    fclose(in);
    text[n] = '\0';
    char path[512];
    snprintf(path, sizeof path, "%s/pm3r_plant.dbc", dir);
    FILE *out = fopen(path, "wb");
    assert_non_null(out);
    const char *rest = text;
    int replaced = 0;
    for (char *at = strstr(text, from); at != NULL && (all || replaced == 0); at = strstr(rest, from)) {
        fwrite(rest, 1, (size_t)(at - rest), out);
        fputs(to, out);
        rest = at + strlen(from);
        ++replaced;
    }
    fputs(rest, out);
    fclose(out);
    assert_int_equal(replaced, all ? 3 : 1);
}

static void test_check_can_fail(void **s)
{
    (void)s;
    char dir[] = "/tmp/pm3r_plant_regen_XXXXXX";
    assert_non_null(mkdtemp(dir));
    char cmd[1024];

    /* Every PlantTorque_N.tau at 2^-23: a consistent DBC, but the code it generates differs. */
    edited_copy(dir, TAU_2_24, TAU_2_23, 1);
    snprintf(cmd, sizeof cmd, "%s %s --dbc %s/pm3r_plant.dbc --check > %s/diff.txt 2>&1", PY, GEN, dir, dir);
    assert_int_equal(run(cmd), 1);
    snprintf(cmd, sizeof cmd, "grep -q 'pm3r_plant_can.c (regenerated)' %s/diff.txt", dir);
    assert_int_equal(run(cmd), 0);

    /* Only PlantTorque_1 changed: refused. */
    edited_copy(dir, TAU_2_24, TAU_2_23, 0);
    snprintf(cmd, sizeof cmd, "%s %s --dbc %s/pm3r_plant.dbc --out %s > %s/err.txt 2>&1", PY, GEN, dir, dir, dir);
    assert_int_equal(run(cmd), 1);
    snprintf(cmd, sizeof cmd, "grep -q 'PlantTorque_2: layout differs from PlantTorque_1' %s/err.txt", dir);
    assert_int_equal(run(cmd), 0);

    /* PlantEncoder moved to 0x211 (all its references: the frame and its attributes). */
    edited_copy(dir, "BO_ 528 PlantEncoder", "BO_ 529 PlantEncoder", 0);
    snprintf(cmd, sizeof cmd, "%s %s --dbc %s/pm3r_plant.dbc --out %s > %s/err.txt 2>&1", PY, GEN, dir, dir, dir);
    assert_int_equal(run(cmd), 1);
    snprintf(cmd, sizeof cmd, "grep -q 'PlantEncoder: ID 0x211, expected 0x210' %s/err.txt", dir);
    assert_int_equal(run(cmd), 0);

    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    assert_int_equal(run(cmd), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_committed_code_matches_the_dbc),
        cmocka_unit_test(test_check_can_fail),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
