/* test_param_store_linux.c: pm3r-drive --param-store's file (pm3r_linux_store.h): written
 * atomically (no temporary left, an old file replaced whole), read back bit for bit, and every
 * kind of bad file refused with a message that names it and says what is wrong. The layout
 * checked here is the header's documented one, built by hand. */
#define _POSIX_C_SOURCE 200809L
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_linux_store.h"
#include "test_main.h"

static char dir[64];
static char path[128];

static int setup(void **state)
{
    (void)state;
    snprintf(dir, sizeof dir, "/tmp/pm3r_store_XXXXXX");
    if (mkdtemp(dir) == NULL) {
        return -1;
    }
    snprintf(path, sizeof path, "%s/set.bin", dir);
    pm3r_linux_store_use(path);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    char tmp[160];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    (void)unlink(tmp);
    (void)unlink(path);
    return rmdir(dir);
}

static const pm3r_machine *machine(const char *name)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name(name);
    assert_non_null(e);
    return &e->machine;
}

/* The gains of the sets written here: pm3r_drive_config_default's, kp as given. */
static pm3r_drive_config gains(double kp)
{
    pm3r_drive_config c;
    pm3r_drive_config_default(&c);
    c.kp = kp;
    return c;
}

static void write_set_gains(const pm3r_machine *m, const pm3r_drive_config *g)
{
    uint8_t bytes[PM3R_PARAM_SET_BYTES];
    pm3r_param_encode(m, g, bytes);
    assert_int_equal(pm3r_linux_store_write(NULL, bytes, sizeof bytes, pm3r_param_id(m, g)), 0);
}

static void write_set(const pm3r_machine *m)
{
    const pm3r_drive_config g = gains(50.0);
    write_set_gains(m, &g);
}

static void put_file(const uint8_t *b, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, 1u, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static size_t get_file(uint8_t *b, size_t cap)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    const size_t n = fread(b, 1u, cap, f);
    (void)fclose(f);
    return n;
}

static void test_write_and_load(void **state)
{
    (void)state;
    pm3r_machine m;
    pm3r_drive_config loaded = gains(50.0);
    uint32_t id = 0u;
    char err[256];
    assert_int_equal(pm3r_linux_store_load(path, &m, &loaded, &id, err, sizeof err), 0); /* none yet */
    write_set(machine("default"));
    const pm3r_drive_config kp40 = gains(40.0);
    write_set_gains(machine("asymmetric"), &kp40); /* replaces the first whole */
    char tmp[160];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    assert_int_not_equal(access(tmp, F_OK), 0);
    assert_int_equal(pm3r_linux_store_load(path, &m, &loaded, &id, err, sizeof err), 1);
    assert_memory_equal(&m, machine("asymmetric"), sizeof m);
    assert_true(loaded.kp == 40.0); /* the gains are the set's too */
    assert_int_equal(id, pm3r_param_id(machine("asymmetric"), &kp40));
    /* The documented layout: "PM3RSET1", count, ID (uint32 LE), the set. */
    uint8_t b[PM3R_LINUX_STORE_BYTES + 8u];
    assert_int_equal(get_file(b, sizeof b), PM3R_LINUX_STORE_BYTES);
    assert_memory_equal(b, "PM3RSET1", 8u);
    assert_int_equal(b[8] | b[9] << 8, PM3R_PARAM_MACHINE_COUNT + PM3R_PARAM_GAIN_COUNT);
    const uint32_t file_id = (uint32_t)b[12] | (uint32_t)b[13] << 8 | (uint32_t)b[14] << 16 | (uint32_t)b[15] << 24;
    assert_int_equal(file_id, id);
    assert_int_equal(pm3r_param_crc32(0u, b + 16, PM3R_PARAM_SET_BYTES), id);
}

/* Each bad file: refused (-1), *out untouched, the message naming the file and the fault. */
static void refused(const uint8_t *b, size_t n, const char *says)
{
    put_file(b, n);
    pm3r_machine m;
    memset(&m, 0x5A, sizeof m);
    const pm3r_machine untouched = m;
    pm3r_drive_config g = gains(50.0);
    uint32_t id = 7u;
    char err[256];
    assert_int_equal(pm3r_linux_store_load(path, &m, &g, &id, err, sizeof err), -1);
    assert_memory_equal(&m, &untouched, sizeof m);
    assert_true(g.kp == 50.0);
    assert_int_equal(id, 7u);
    assert_non_null(strstr(err, path));
    if (strstr(err, says) == NULL) {
        fail_msg("expected \"%s\" in \"%s\"", says, err);
    }
}

static void test_bad_files_refused(void **state)
{
    (void)state;
    write_set(machine("default"));
    uint8_t good[PM3R_LINUX_STORE_BYTES];
    assert_int_equal(get_file(good, sizeof good), sizeof good);
    uint8_t b[PM3R_LINUX_STORE_BYTES];
    refused(good, sizeof good - 1u, "not a parameter set");
    memcpy(b, good, sizeof b);
    b[0] = 'X';
    refused(b, sizeof b, "not a parameter set");
    memcpy(b, good, sizeof b);
    b[8] = (uint8_t)(b[8] + 1u);
    refused(b, sizeof b, "scalars");
    memcpy(b, good, sizeof b);
    b[200] ^= 0x04u;
    refused(b, sizeof b, "corrupt (CRC-32");
    /* A set whose CRC is right but breaks a rule: strut.com of chain 0 beyond its length. */
    pm3r_machine bad = *machine("default");
    bad.chain[0].strut_com = 2.0 * bad.chain[0].strut_length;
    write_set(&bad);
    assert_int_equal(get_file(b, sizeof b), sizeof b);
    refused(b, sizeof b, "chains[0].strut.com must lie between");
    /* A gain against its rule, its CRC right: kp 0. */
    const pm3r_drive_config kp0 = gains(0.0);
    write_set_gains(machine("default"), &kp0);
    assert_int_equal(get_file(b, sizeof b), sizeof b);
    refused(b, sizeof b, "servo.kp must be positive");
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test_setup_teardown(test_write_and_load, setup, teardown),
               cmocka_unit_test_setup_teardown(test_bad_files_refused, setup, teardown))
