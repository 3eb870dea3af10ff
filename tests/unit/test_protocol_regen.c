/* test_protocol_regen.c: the protocol C the build compiled (build/gen/protocol/pm3r_can.{c,h}
 * and pm3r_plant_can.{c,h}, PM3R_PROTO_DIR) is exactly what cantools generates now from
 * firmware/protocol/pm3r.dbc and pm3r_plant.dbc (the plant bus between the drives and
 * pm3r-plant). Runs tools/gen_pm3r_can.py --check with the project's venv (make test-unit
 * depends on $(BUILD)/.deps-venv, which installs cantools from hil/requirements.txt): it
 * regenerates in memory and fails, printing a diff, on any difference. Negative controls prove
 * the check can fail and the generator refuses what the C code cannot serve: a copy of a DBC
 * with one scale changed in every node's message must not match the generated code; one where
 * only node 1's message changed is refused (the drives pack every node's frames with the node-1
 * functions), and so is one whose broadcast frame is not at its ID. */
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

#define PY PM3R_TOP "/.venv/bin/python"
#define GEN PM3R_TOP "/tools/gen_pm3r_can.py"

struct protocol {
    const char *name; /* --protocol */
    const char *dbc;  /* file name in firmware/protocol/ */
};

static const struct protocol PM3R = {"pm3r", "pm3r.dbc"};
static const struct protocol PLANT = {"pm3r_plant", "pm3r_plant.dbc"};

/* Status_N.q at 2^-30 m instead of 2^-31; PlantTorque_N.tau at 2^-23 N*m instead of 2^-24. */
#define Q_2_31 " SG_ q : 64|32@1- (4.656612873077393e-10,0)"
#define Q_2_30 " SG_ q : 64|32@1- (9.313225746154785e-10,0)"
#define TAU_2_24 " SG_ tau : 32|32@1- (5.960464477539063e-08,0)"
#define TAU_2_23 " SG_ tau : 32|32@1- (1.1920928955078125e-07,0)"

/* One edited copy of a DBC and what the generator must say about it. */
struct edit {
    const struct protocol *p;
    const char *from, *to;
    int all;          /* 1: every occurrence replaced (`times` of them), 0: the first only */
    int times;
    int check;        /* 1: --check against the build's files, 0: generate into the temp dir */
    const char *said; /* grep pattern the output must hold */
};

static const struct edit EDITS[] = {
    /* Every node's message alike: a consistent DBC, but the code it generates differs. */
    {&PM3R, Q_2_31, Q_2_30, 1, 3, 1, "regenerated"},
    {&PLANT, TAU_2_24, TAU_2_23, 1, 3, 1, "pm3r_plant_can.c (regenerated)"},
    /* Node 1's message only: refused (layouts differ between nodes). */
    {&PM3R, Q_2_31, Q_2_30, 0, 1, 0, "Status_2: layout differs from Status_1"},
    {&PLANT, TAU_2_24, TAU_2_23, 0, 1, 0, "PlantTorque_2: layout differs from PlantTorque_1"},
    /* PlantEncoder moved to 0x211 (all its references: the frame and its attributes). */
    {&PLANT, "BO_ 528 PlantEncoder", "BO_ 529 PlantEncoder", 0, 1, 0, "PlantEncoder: ID 0x211, expected 0x210"},
};

static int run(const char *cmd)
{
    const int rc = system(cmd);
    if (rc == -1 || !WIFEXITED(rc)) {
        fail_msg("could not run: %s", cmd);
    }
    return WEXITSTATUS(rc);
}

static void test_generated_code_matches_the_dbc(void **s)
{
    (void)s;
    if (run("test -x " PY) != 0) {
        fail_msg("no venv at %s: run `make test-unit` (it builds .venv), or `tools/ensure-deps.sh venv`", PY);
    }
    const struct protocol *all[] = {&PM3R, &PLANT};
    for (size_t i = 0; i < 2; ++i) {
        char cmd[1024];
        snprintf(cmd, sizeof cmd, "%s %s --protocol %s --out %s --check", PY, GEN, all[i]->name, PM3R_PROTO_DIR);
        assert_int_equal(run(cmd), 0);
    }
}

/* Writes a copy of e's DBC with e->from replaced by e->to into dir (under the DBC's name). */
static void edited_copy(const char *dir, const struct edit *e)
{
    char path[512];
    snprintf(path, sizeof path, "%s/firmware/protocol/%s", PM3R_TOP, e->p->dbc);
    FILE *in = fopen(path, "rb");
    assert_non_null(in);
    static char text[1 << 20];
    const size_t n = fread(text, 1, sizeof text - 1, in);
    fclose(in);
    text[n] = '\0';
    snprintf(path, sizeof path, "%s/%s", dir, e->p->dbc);
    FILE *out = fopen(path, "wb");
    assert_non_null(out);
    const char *rest = text;
    int replaced = 0;
    for (char *at = strstr(text, e->from); at != NULL && (e->all || replaced == 0); at = strstr(rest, e->from)) {
        fwrite(rest, 1, (size_t)(at - rest), out);
        fputs(e->to, out);
        rest = at + strlen(e->from);
        ++replaced;
    }
    fputs(rest, out);
    fclose(out);
    assert_int_equal(replaced, e->times);
}

static void test_check_can_fail(void **s)
{
    (void)s;
    char dir[] = "/tmp/pm3r_regen_XXXXXX";
    assert_non_null(mkdtemp(dir));
    char cmd[1024];
    for (size_t i = 0; i < sizeof EDITS / sizeof EDITS[0]; ++i) {
        const struct edit *e = &EDITS[i];
        edited_copy(dir, e);
        snprintf(cmd, sizeof cmd, "%s %s --dbc %s/%s --out %s%s > %s/said.txt 2>&1", PY, GEN, dir, e->p->dbc,
                 e->check ? PM3R_PROTO_DIR : dir, e->check ? " --check" : "", dir);
        assert_int_equal(run(cmd), 1);
        snprintf(cmd, sizeof cmd, "grep -qF '%s' %s/said.txt", e->said, dir);
        assert_int_equal(run(cmd), 0);
    }
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    assert_int_equal(run(cmd), 0);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_generated_code_matches_the_dbc),
               cmocka_unit_test(test_check_can_fail))
