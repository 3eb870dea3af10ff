/* test_param_flash.c: the Cortex-M port's two flash banks (pm3r_param_flash.h) on the fake
 * flash that cuts the power at any write step (fake_flash.h).
 *
 * The property: whatever step of a store the power goes at, the drive boots (load, then
 * pm3r_drive_init) with the old set or the new one, bit for bit, never a mix and never none;
 * and only a store that ran to its end boots with the new one. A set is a machine and the servo
 * gains: old is host/params/default.json with the default gains, new asymmetric.json with
 * other gains, or default.json with other gains alone (a set that differs in its gains only). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_flash.h"
#include "check.h"
#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_param_flash.h"
#include "test_main.h"

static fake_flash ff;
static pm3r_flash flash;

/* A set as this test handles it: a machine, and the gains of a configuration (the rest of it
 * the drives' default, alone on its bus). */
typedef struct {
    pm3r_machine m;
    pm3r_drive_config g;
} set;

static set make(const char *name, double kp)
{
    set x;
    x.m = *check_machine(name);
    pm3r_drive_config_default(&x.g);
    pm3r_drive_config_alone(&x.g);
    x.g.kp = kp;
    return x;
}

/* Bit for bit the same set: the machine, and every gain. */
static int same(const set *a, const set *b)
{
    for (unsigned k = 0; k < PM3R_PARAM_SET_COUNT; ++k) {
        const double x = pm3r_param_value(&a->m, &a->g, k), y = pm3r_param_value(&b->m, &b->g, k);
        if (memcmp(&x, &y, sizeof x) != 0) {
            return 0;
        }
    }
    return 1;
}

static uint32_t id_of(const set *x)
{
    return pm3r_param_id(&x->m, &x->g);
}

static int store(pm3r_param_flash *s, const set *x)
{
    uint8_t bytes[PM3R_PARAM_SET_BYTES];
    pm3r_param_encode(&x->m, &x->g, bytes);
    return pm3r_param_flash_store(s, bytes, sizeof bytes, id_of(x));
}

/* A boot: the stored set, or the compiled default (machine and gains) when none; the drive
 * initialised with it. Returns the ID in force and copies the set to *x. */
static uint32_t boot(pm3r_param_flash *s, set *x)
{
    *x = make("default", 50.0);
    uint32_t id = 0u;
    if (pm3r_param_flash_load(s, &flash, &x->m, &x->g, &id) != 1) {
        *x = make("default", 50.0);
        id = 0u;
    }
    static pm3r_drive d;
    static fake_port fp;
    pm3r_port port;
    fake_port_init(&fp, &port);
    port.store.write = pm3r_param_flash_store;
    port.store.context = s;
    assert_int_equal(pm3r_drive_init(&d, &x->g, &x->m, &port), PM3R_DRIVE_OK);
    assert_int_equal(d.param.id, id_of(x));
    assert_true(d.config.kp == x->g.kp);
    if (id != 0u) {
        assert_int_equal(id, d.param.id);
    }
    return id;
}

/* An erased flash and a boot from it. */
static uint32_t erase_and_boot(pm3r_param_flash *s, set *x)
{
    fake_flash_init(&ff, &flash);
    return boot(s, x);
}

static void test_record_fits_and_empty_flash_boots_compiled(void **state)
{
    (void)state;
    assert_true(PM3R_PARAM_FLASH_RECORD_BYTES <= FAKE_FLASH_BANK_BYTES);
    assert_int_equal(PM3R_PARAM_FLASH_RECORD_BYTES % PM3R_FLASH_UNIT, 0u);
    pm3r_param_flash s;
    set m;
    assert_int_equal(erase_and_boot(&s, &m), 0u);
    assert_int_equal(s.newest_bank, -1);
}

static void test_stores_alternate_banks(void **state)
{
    (void)state;
    pm3r_param_flash s;
    set m;
    (void)erase_and_boot(&s, &m);
    const set a = make("default", 50.0), b = make("asymmetric", 40.0);
    assert_int_equal(store(&s, &a), 0);
    assert_int_equal(s.newest_bank, 0);
    assert_int_equal(store(&s, &b), 0);
    assert_int_equal(s.newest_bank, 1);
    pm3r_param_flash again;
    assert_int_equal(boot(&again, &m), id_of(&b));
    assert_true(same(&m, &b));
    assert_int_equal(again.newest_seq, 2u);
    /* The newest bank damaged by one bit: the boot takes the other. */
    ff.bank[1][100] ^= 0x10u;
    assert_int_equal(boot(&again, &m), id_of(&a));
    assert_true(same(&m, &a));
    /* Both damaged: none, the compiled machine. */
    ff.bank[0][500] ^= 0x01u;
    assert_int_equal(boot(&again, &m), 0u);
}

/* One store of `next` over a flash whose newest record is `old` (in bank `old_bank`), the power
 * cut at step `cut`; then a boot. */
static long cut_case(unsigned old_bank, long cut, const set *old, const set *next, int *got_new)
{
    pm3r_param_flash s;
    set m;
    (void)erase_and_boot(&s, &m);
    if (old_bank == 1u) { /* bank 0 holds an older record still */
        assert_int_equal(store(&s, next), 0);
    }
    assert_int_equal(store(&s, old), 0);
    assert_int_equal(s.newest_bank, (int)old_bank);
    ff.steps = 0;
    ff.cut_at = cut;
    const int rc = store(&s, next);
    const long taken = ff.steps;
    fake_flash_power_on(&ff);
    pm3r_param_flash after;
    const uint32_t id = boot(&after, &m);
    /* Never none, never a mix: exactly one of the two. */
    const int is_old = same(&m, old), is_new = same(&m, next);
    if (!(is_old || is_new) || id == 0u) {
        fail_msg("cut at step %ld (old in bank %u): booted with neither set (id 0x%08x)", cut,
                 old_bank, (unsigned)id);
    }
    if (rc != 0 && is_new) {
        /* Only the store's last step (the CRC's unit) could complete it, and the fake's cut
         * harms the step it falls on: a failed store must not have taken. */
        fail_msg("cut at step %ld: the store failed but the new set boots", cut);
    }
    if (rc == 0 && !is_new) {
        fail_msg("store completed (cut at %ld never reached) but the old set boots", cut);
    }
    *got_new += is_new;
    /* After the cut, a store runs through again. */
    assert_int_equal(store(&after, next), 0);
    assert_int_equal(boot(&after, &m), id_of(next));
    return taken;
}

static void test_power_cut_at_every_step(void **state)
{
    (void)state;
    const set old = make("default", 50.0);
    /* Another machine and gain; the same machine, another gain alone. */
    const set nexts[2] = {make("asymmetric", 40.0), make("default", 40.0)};
    /* Steps of one store: the erase, then one per programming unit. */
    const long steps = 1 + (long)(PM3R_PARAM_FLASH_RECORD_BYTES / PM3R_FLASH_UNIT);
    for (unsigned n = 0; n < 2u; ++n) {
        assert_int_not_equal(id_of(&old), id_of(&nexts[n]));
        for (unsigned old_bank = 0; old_bank < 2u; ++old_bank) {
            int got_new = 0;
            for (long cut = 0; cut < steps; ++cut) {
                (void)cut_case(old_bank, cut, &old, &nexts[n], &got_new);
            }
            assert_int_equal(got_new, 0); /* every one of them cut */
            /* The step after the last: no cut, the new set. */
            assert_int_equal(cut_case(old_bank, steps, &old, &nexts[n], &got_new), steps);
            assert_int_equal(got_new, 1);
        }
    }
}

/* Through the drive: a set pushed over the bus (pm3r_param_work stores it) is the one a reboot
 * boots with. */
static void test_pushed_set_survives_a_reboot(void **state)
{
    (void)state;
    pm3r_param_flash s;
    set m;
    (void)erase_and_boot(&s, &m);
    static pm3r_drive d;
    static fake_port fp;
    assert_int_equal(fake_drive_init(&d, &fp, 1u, PM3R_DRIVE_Q31, PM3R_DRIVE_LOCKSTEP), 0);
    d.port.store.write = pm3r_param_flash_store;
    d.port.store.context = &s;
    const set next = make("asymmetric", 40.0);
    const uint32_t id = id_of(&next);
    struct pm3r_can_param_request_1_t q;
    memset(&q, 0, sizeof q);
    q.set_id = id;
    pm3r_can_frame f;
    uint8_t data[PM3R_CAN_PARAM_REQUEST_1_LENGTH];
    for (unsigned step = 0; step < PM3R_PARAM_SEGMENTS + 2u; ++step) {
        q.op = step == 0u ? PM3R_PARAM_OP_SET_BEGIN
               : step <= PM3R_PARAM_SEGMENTS ? PM3R_PARAM_OP_SET_DATA
                                             : PM3R_PARAM_OP_SET_COMMIT;
        const unsigned seg = step - 1u;
        q.index = (uint16_t)(step == 0u ? 0u : seg);
        double *slot[7] = {&q.value_0, &q.value_1, &q.value_2, &q.value_3, &q.value_4, &q.value_5, &q.value_6};
        for (unsigned j = 0; j < 7u; ++j) {
            const unsigned k = 7u * seg + j;
            *slot[j] = q.op == PM3R_PARAM_OP_SET_DATA ? pm3r_param_value(&next.m, &next.g, k) : 0.0;
        }
        assert_int_equal(pm3r_can_param_request_1_pack(data, &q, sizeof data), (int)sizeof data);
        fake_fd_frame(&f, PM3R_DRIVE_ID_PARAM_REQUEST + 1u, data, (uint8_t)sizeof data);
        fake_send_frame(&d, &fp, &f);
    }
    assert_int_equal(d.param.id, id);
    pm3r_param_flash after;
    assert_int_equal(boot(&after, &m), id);
    assert_true(same(&m, &next));
    assert_true(d.config.kp == 40.0);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_record_fits_and_empty_flash_boots_compiled),
               cmocka_unit_test(test_stores_alternate_banks),
               cmocka_unit_test(test_power_cut_at_every_step),
               cmocka_unit_test(test_pushed_set_survives_a_reboot))
