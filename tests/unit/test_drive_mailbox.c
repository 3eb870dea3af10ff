/* test_drive_mailbox.c: the Cortex-M port's frame mailbox (firmware/port/cortexm/
 * pm3r_mailbox.h), on the host: first in, first out; one slot kept free, so a ring of N slots
 * holds N - 1 frames and refuses (and counts) the next; the indices wrap. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r_mailbox.h"
#include "test_main.h"

static pm3r_mailbox box;

static pm3r_can_frame frame(uint32_t id)
{
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = 8u;
    f.flags = PM3R_CAN_FLAG_FD;
    for (uint8_t i = 0; i < 8u; ++i) {
        f.data[i] = (uint8_t)(id + i);
    }
    return f;
}

static void test_fifo_full_and_wrap(void **s)
{
    (void)s;
    pm3r_mailbox_init(&box);
    pm3r_can_frame out;
    assert_int_equal(pm3r_mailbox_pop(&box, &out), 0);
    uint32_t next_in = 0u, next_out = 0u;
    /* Several laps around the ring: fill it, one more is refused, take all but three, so that
     * the next lap starts mid-ring. */
    for (uint32_t lap = 0; lap < 5u; ++lap) {
        while (pm3r_mailbox_count(&box) < PM3R_MAILBOX_SLOTS - 1u) {
            const pm3r_can_frame f = frame(next_in++);
            assert_int_equal(pm3r_mailbox_push(&box, &f), 0);
        }
        const pm3r_can_frame extra = frame(999u);
        assert_int_equal(pm3r_mailbox_push(&box, &extra), PM3R_PORT_ERR_AGAIN);
        assert_int_equal(box.dropped, lap + 1u);
        for (unsigned k = 0; k < PM3R_MAILBOX_SLOTS - 4u; ++k) {
            assert_int_equal(pm3r_mailbox_pop(&box, &out), 1);
            const pm3r_can_frame want = frame(next_out++);
            assert_memory_equal(&out, &want, sizeof out);
        }
        assert_int_equal(pm3r_mailbox_count(&box), 3u);
    }
    while (pm3r_mailbox_pop(&box, &out) == 1) {
        const pm3r_can_frame want = frame(next_out++);
        assert_memory_equal(&out, &want, sizeof out);
    }
    assert_int_equal(next_out, next_in);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_fifo_full_and_wrap))
