/* test_drive_port_linux.c: the parts of the SocketCAN port that need no CAN interface (this
 * machine's kernel has none; the end-to-end runs are in the VM, docs/testbed.md): the conversions
 * between the kernel's struct canfd_frame and pm3r_can_frame, and the clear refusals when the
 * channel is missing or is not a CAN interface. */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <net/if.h>
/* After net/if.h (linux/can.h must not pull linux/if.h in first). */
#include <linux/can.h>

#include <cmocka.h>

#include "pm3r_port_linux.h"

static void test_fd_frame_both_ways(void **s)
{
    (void)s;
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = 0x103u;
    f.len = 48u;
    f.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    for (uint8_t i = 0; i < 48u; ++i) {
        f.data[i] = (uint8_t)(3u * i + 1u);
    }
    struct canfd_frame k;
    assert_int_equal(pm3r_linux_frame_to_kernel(&f, &k, sizeof k), CANFD_MTU);
    assert_int_equal(k.can_id, 0x103u);
    assert_int_equal(k.len, 48u);
    assert_int_equal(k.flags, CANFD_BRS);
    assert_memory_equal(k.data, f.data, 48u);
    pm3r_can_frame back;
    assert_int_equal(pm3r_linux_frame_from_kernel(&k, CANFD_MTU, &back), 0);
    assert_memory_equal(&back, &f, sizeof f);
}

static void test_classic_extended_remote_error(void **s)
{
    (void)s;
    struct can_frame c;
    memset(&c, 0, sizeof c);
    c.can_id = 0x1ABCDEF0u | CAN_EFF_FLAG;
    c.len = 8u;
    memset(c.data, 0x5A, 8u);
    pm3r_can_frame f;
    assert_int_equal(pm3r_linux_frame_from_kernel(&c, CAN_MTU, &f), 0);
    assert_int_equal(f.id, 0x1ABCDEF0u);
    assert_int_equal(f.flags, PM3R_CAN_FLAG_EXT);
    assert_int_equal(f.len, 8u);
    c.can_id = 0x080u | CAN_RTR_FLAG;
    c.len = 0u;
    assert_int_equal(pm3r_linux_frame_from_kernel(&c, CAN_MTU, &f), 0);
    assert_int_equal(f.id, 0x080u);
    assert_int_equal(f.flags, PM3R_CAN_FLAG_RTR);
    c.can_id = CAN_ERR_FLAG | 0x4u;
    assert_int_equal(pm3r_linux_frame_from_kernel(&c, CAN_MTU, &f), 0);
    assert_true((f.flags & PM3R_CAN_FLAG_ERR) != 0u);
    /* A classic frame going out: CAN_MTU bytes, at most 8 of data. */
    pm3r_can_frame out;
    memset(&out, 0, sizeof out);
    out.id = 0x21u;
    out.len = 8u;
    struct canfd_frame k;
    assert_int_equal(pm3r_linux_frame_to_kernel(&out, &k, sizeof k), CAN_MTU);
    /* Sizes that are neither frame: refused. */
    assert_int_equal(pm3r_linux_frame_from_kernel(&c, 10u, &f), -1);
}

static void test_open_refusals(void **s)
{
    (void)s;
    pm3r_linux_can c;
    char err[256];
    assert_int_equal(pm3r_linux_can_open(&c, "pm3rnone0", err, sizeof err), -1);
    assert_string_equal(err, "pm3rnone0: no such CAN interface");
    assert_int_equal(c.fd, -1);
    assert_int_equal(pm3r_linux_can_open(&c, "lo", err, sizeof err), -1);
    assert_string_equal(err, "lo: not a CAN interface");
    assert_int_equal(pm3r_linux_can_open(&c, "an-interface-name-too-long", err, sizeof err), -1);
    assert_non_null(strstr(err, "not an interface name"));
    pm3r_linux_can_close(&c);
    assert_int_equal(c.fd, -1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fd_frame_both_ways),
        cmocka_unit_test(test_classic_extended_remote_error),
        cmocka_unit_test(test_open_refusals),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
