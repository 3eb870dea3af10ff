/* test_param_flash.c: the Cortex-M port's two flash banks (pm3r_param_flash.h) on the fake
 * flash that cuts the power at any write step (fake_flash.h).
 *
 * The property: whatever step of a store the power goes at, the drive boots (load, then
 * pm3r_drive_init) with the old set or the new one, bit for bit, never a mix and never none;
 * and only a store that ran to its end boots with the new one. Old and new are two built-in
 * machines (host/params/default.json and asymmetric.json). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "fake_flash.h"
#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_param_flash.h"

static fake_flash ff;
static pm3r_flash flash;

static const pm3r_machine *machine(const char *name)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name(name);
    assert_non_null(e);
    return &e->machine;
}

static int store(pm3r_param_flash *s, const pm3r_machine *m)
{
    uint8_t bytes[PM3R_PARAM_SET_BYTES];
    pm3r_param_encode(m, bytes);
    return pm3r_param_flash_store(s, bytes, sizeof bytes, pm3r_param_id(m));
}

/* A boot: the stored set, or the compiled default when none; the drive initialised with it.
 * Returns the ID in force and copies the machine to *m. */
static uint32_t boot(pm3r_param_flash *s, pm3r_machine *m)
{
    uint32_t id = 0u;
    if (pm3r_param_flash_load(s, &flash, m, &id) != 1) {
        *m = *machine("default");
        id = 0u;
    }
    static pm3r_drive d;
    static fake_port fp;
    pm3r_port port;
    fake_port_init(&fp, &port);
    port.store.write = pm3r_param_flash_store;
    port.store.context = s;
    pm3r_drive_config cfg;
    pm3r_drive_config_default(&cfg);
    pm3r_drive_config_alone(&cfg);
    assert_int_equal(pm3r_drive_init(&d, &cfg, m, &port), PM3R_DRIVE_OK);
    assert_int_equal(d.param.id, pm3r_param_id(m));
    if (id != 0u) {
        assert_int_equal(id, d.param.id);
    }
    return id;
}

static void test_record_fits_and_empty_flash_boots_compiled(void **state)
{
    (void)state;
    assert_true(PM3R_PARAM_FLASH_RECORD_BYTES <= FAKE_FLASH_BANK_BYTES);
    assert_int_equal(PM3R_PARAM_FLASH_RECORD_BYTES % PM3R_FLASH_UNIT, 0u);
    fake_flash_init(&ff, &flash);
    pm3r_param_flash s;
    pm3r_machine m;
    assert_int_equal(boot(&s, &m), 0u);
    assert_int_equal(s.newest_bank, -1);
}

static void test_stores_alternate_banks(void **state)
{
    (void)state;
    fake_flash_init(&ff, &flash);
    pm3r_param_flash s;
    pm3r_machine m;
    (void)boot(&s, &m);
    const pm3r_machine *a = machine("default"), *b = machine("asymmetric");
    assert_int_equal(store(&s, a), 0);
    assert_int_equal(s.newest_bank, 0);
    assert_int_equal(store(&s, b), 0);
    assert_int_equal(s.newest_bank, 1);
    pm3r_param_flash again;
    assert_int_equal(boot(&again, &m), pm3r_param_id(b));
    assert_memory_equal(&m, b, sizeof m);
    assert_int_equal(again.newest_seq, 2u);
    /* The newest bank damaged by one bit: the boot takes the other. */
    ff.bank[1][100] ^= 0x10u;
    assert_int_equal(boot(&again, &m), pm3r_param_id(a));
    assert_memory_equal(&m, a, sizeof m);
    /* Both damaged: none, the compiled machine. */
    ff.bank[0][500] ^= 0x01u;
    assert_int_equal(boot(&again, &m), 0u);
}

/* One store of `next` over a flash whose newest record is `old` (in bank `old_bank`), the power
 * cut at step `cut`; then a boot. */
static long cut_case(unsigned old_bank, long cut, const pm3r_machine *old, const pm3r_machine *next,
                     int *got_new)
{
    fake_flash_init(&ff, &flash);
    pm3r_param_flash s;
    pm3r_machine m;
    (void)boot(&s, &m);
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
    const int is_old = memcmp(&m, old, sizeof m) == 0, is_new = memcmp(&m, next, sizeof m) == 0;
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
    assert_int_equal(boot(&after, &m), pm3r_param_id(next));
    return taken;
}

static void test_power_cut_at_every_step(void **state)
{
    (void)state;
    const pm3r_machine *old = machine("default"), *next = machine("asymmetric");
    /* Steps of one store: the erase, then one per programming unit. */
    const long steps = 1 + (long)(PM3R_PARAM_FLASH_RECORD_BYTES / PM3R_FLASH_UNIT);
    for (unsigned old_bank = 0; old_bank < 2u; ++old_bank) {
        int got_new = 0;
        for (long cut = 0; cut < steps; ++cut) {
            (void)cut_case(old_bank, cut, old, next, &got_new);
        }
        assert_int_equal(got_new, 0); /* every one of them cut */
        /* The step after the last: no cut, the new set. */
        assert_int_equal(cut_case(old_bank, steps, old, next, &got_new), steps);
        assert_int_equal(got_new, 1);
    }
}

/* Through the drive: a set pushed over the bus (pm3r_param_work stores it) is the one a reboot
 * boots with. */
static void test_pushed_set_survives_a_reboot(void **state)
{
    (void)state;
    fake_flash_init(&ff, &flash);
    pm3r_param_flash s;
    pm3r_machine m;
    (void)boot(&s, &m);
    static pm3r_drive d;
    static fake_port fp;
    assert_int_equal(fake_drive_init(&d, &fp, 1u, PM3R_DRIVE_Q31, PM3R_DRIVE_LOCKSTEP), 0);
    d.port.store.write = pm3r_param_flash_store;
    d.port.store.context = &s;
    const pm3r_machine *next = machine("asymmetric");
    const uint32_t id = pm3r_param_id(next);
    struct pm3r_can_param_request_1_t q;
    memset(&q, 0, sizeof q);
    q.set_id = id;
    pm3r_can_frame f;
    uint8_t data[PM3R_CAN_PARAM_REQUEST_1_LENGTH];
    double v[PM3R_PARAM_MACHINE_COUNT];
    memcpy(v, next, sizeof v);
    for (unsigned step = 0; step < PM3R_PARAM_SEGMENTS + 2u; ++step) {
        q.op = step == 0u ? PM3R_PARAM_OP_SET_BEGIN
               : step <= PM3R_PARAM_SEGMENTS ? PM3R_PARAM_OP_SET_DATA
                                             : PM3R_PARAM_OP_SET_COMMIT;
        const unsigned seg = step - 1u;
        q.index = (uint16_t)(step == 0u ? 0u : seg);
        double *slot[7] = {&q.value_0, &q.value_1, &q.value_2, &q.value_3, &q.value_4, &q.value_5, &q.value_6};
        for (unsigned j = 0; j < 7u; ++j) {
            const unsigned k = 7u * seg + j;
            *slot[j] = q.op == PM3R_PARAM_OP_SET_DATA && k < PM3R_PARAM_MACHINE_COUNT ? v[k] : 0.0;
        }
        assert_int_equal(pm3r_can_param_request_1_pack(data, &q, sizeof data), (int)sizeof data);
        fake_fd_frame(&f, PM3R_DRIVE_ID_PARAM_REQUEST + 1u, data, (uint8_t)sizeof data);
        fake_send_frame(&d, &fp, &f);
    }
    assert_int_equal(d.param.id, id);
    pm3r_param_flash after;
    assert_int_equal(boot(&after, &m), id);
    assert_memory_equal(&m, next, sizeof m);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_record_fits_and_empty_flash_boots_compiled),
        cmocka_unit_test(test_stores_alternate_banks),
        cmocka_unit_test(test_power_cut_at_every_step),
        cmocka_unit_test(test_pushed_set_survives_a_reboot),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
