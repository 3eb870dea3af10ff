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

#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <cmocka.h>

#include "pm3r_port_linux.h"
#include "test_main.h"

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

/* The plant bus frames, against pm3r_plant.dbc's layout read by hand: PlantTorque_N at
 * 0x200 + N, 12 bytes, cycle 0|32, tau 32|32 (signed, 2^-24 N*m), active bit 64, hold bit 65,
 * all little-endian; PlantEncoder 0x210, 20 bytes, cycle 0|32, count_1..3 at 32, 64, 96;
 * PlantQuery 0x21F, 8 bytes, node 0|8. */
static void test_plant_frames(void **s)
{
    (void)s;
    pm3r_can_frame f;
    pm3r_plant_pack_torque(&f, 2u, 0x01020304u, -2, PM3R_TORQUE_ACTIVE | PM3R_TORQUE_HOLD);
    assert_int_equal(f.id, 0x202u);
    assert_int_equal(f.len, 12u);
    assert_int_equal(f.flags & PM3R_CAN_FLAG_FD, PM3R_CAN_FLAG_FD);
    const uint8_t want[12] = {0x04, 0x03, 0x02, 0x01, 0xFE, 0xFF, 0xFF, 0xFF, 0x03, 0, 0, 0};
    assert_memory_equal(f.data, want, sizeof want);
    pm3r_plant_pack_torque(&f, 3u, 7u, 0x12345678, PM3R_TORQUE_ACTIVE);
    assert_int_equal(f.id, 0x203u);
    assert_int_equal(f.data[4], 0x78);
    assert_int_equal(f.data[7], 0x12);
    assert_int_equal(f.data[8], 0x01);
    pm3r_plant_pack_query(&f, 3u);
    assert_int_equal(f.id, 0x21Fu);
    assert_int_equal(f.len, 8u);
    assert_int_equal(f.data[0], 3u);

    pm3r_can_frame e;
    memset(&e, 0, sizeof e);
    e.id = 0x210u;
    e.len = 20u;
    e.flags = PM3R_CAN_FLAG_FD;
    const uint8_t enc[20] = {0x10, 0, 0, 0, 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
                             0x00, 0x00, 0x00, 0x80, 0x40, 0x42, 0x0F, 0x00};
    memcpy(e.data, enc, sizeof enc);
    uint32_t cycle = 0u;
    int32_t count = 0;
    assert_int_equal(pm3r_plant_unpack_encoder(&e, 1u, &cycle, &count), 0);
    assert_int_equal(cycle, 16u);
    assert_int_equal(count, 1);
    assert_int_equal(pm3r_plant_unpack_encoder(&e, 2u, &cycle, &count), 0);
    assert_int_equal(count, -1);
    assert_int_equal(pm3r_plant_unpack_encoder(&e, 3u, &cycle, &count), 0);
    assert_int_equal(count, INT32_MIN);
    /* Refused: another ID, a wrong length, node 0. */
    pm3r_can_frame bad = e;
    bad.id = 0x211u;
    assert_int_equal(pm3r_plant_unpack_encoder(&bad, 1u, &cycle, &count), -1);
    bad = e;
    bad.len = 16u;
    assert_int_equal(pm3r_plant_unpack_encoder(&bad, 1u, &cycle, &count), -1);
    assert_int_equal(pm3r_plant_unpack_encoder(&e, 0u, &cycle, &count), -1);
}

/* The plant bus refuses like the drive's bus, naming the channel. */
static void test_plant_open_refusal(void **s)
{
    (void)s;
    pm3r_linux_can c;
    memset(&c, 0, sizeof c);
    char err[256];
    assert_int_equal(pm3r_linux_plant_open(&c, "pm3r_no_such0", 1u, 1000u, err, sizeof err), -1);
    assert_non_null(strstr(err, "pm3r_no_such0: no such CAN interface"));
    assert_int_equal(c.plant_open, 0u);
}

/* A datagram socket pair standing in for the CAN socket (the same recvmsg and control message):
 * c reads sv[0], stamped by the kernel (SO_TIMESTAMPNS), with no horizon yet and its clock
 * offset read, behind *port; the test writes frames into sv[1]. */
static void stamped_pair(int sv[2], pm3r_linux_can *c, pm3r_port *port)
{
    assert_int_equal(socketpair(AF_UNIX, SOCK_DGRAM | SOCK_NONBLOCK, 0, sv), 0);
    const int on = 1;
    assert_int_equal(setsockopt(sv[0], SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on), 0);
    memset(c, 0, sizeof *c);
    c->fd = sv[0];
    c->plant_fd = -1;
    c->horizon_ns = INT64_MAX;
    pm3r_linux_can_sync_clock(c);
    pm3r_linux_port(c, port);
}

/* The receive side's clock (real time): a frame is stamped with the kernel's receive time
 * (SO_TIMESTAMPNS) and handed on only under a horizon after it. A datagram socket pair stands
 * in for the CAN socket (the same recvmsg and control message). The frame is written, then
 * read 100 ms later: its stamp is the write's time, not the read's (bounds wide enough for a
 * loaded machine: the offset between the two clocks is read in two calls); under a
 * horizon before the write it is kept (0), and handed on once the horizon is past it. */
static void test_frames_carry_their_receive_time(void **s)
{
    (void)s;
    int sv[2];
    pm3r_linux_can c;
    pm3r_port port;
    stamped_pair(sv, &c, &port);

    pm3r_can_frame in = {.id = 0x080u, .len = 64u, .flags = PM3R_CAN_FLAG_FD};
    in.data[0] = 0x5Au;
    unsigned char buf[CANFD_MTU];
    const size_t n = pm3r_linux_frame_to_kernel(&in, buf, sizeof buf);
    const int64_t before = pm3r_linux_mono_ns();
    assert_int_equal(write(sv[1], buf, n), (ssize_t)n);
    const int64_t after = pm3r_linux_mono_ns();
    const struct timespec pause = {0, 100000000L};
    (void)nanosleep(&pause, NULL);

    pm3r_can_frame out;
    c.horizon_ns = before; /* a cycle before the frame came: that cycle runs first */
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0);
    assert_true(c.rx_head < c.rx_count); /* the frame stays queued */
    const int64_t read_at = pm3r_linux_mono_ns();
    c.horizon_ns = read_at;
    assert_int_equal(port.bus.recv(port.bus.context, &out), 1);
    assert_int_equal(out.id, 0x080u);
    assert_int_equal(out.data[0], 0x5Au);
    assert_int_equal(c.rx_stamped, 1u);
    /* The stamp: within 40 ms of the write (the clocks' offset read in two calls), so
     * well before the read (at least 100 ms later); a stamp taken at the read fails. */
    assert_true(c.rx_ns >= before - 40000000);
    assert_true(c.rx_ns <= after + 40000000);
    assert_true(c.rx_ns < read_at - 50000000);
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0); /* nothing more */
    assert_int_equal(pm3r_linux_frame_due(100, 101), 1);
    assert_int_equal(pm3r_linux_frame_due(101, 101), 0);
    (void)close(sv[0]);
    (void)close(sv[1]);
}

/* Frames in one receive call: three waiting frames are read by one recvmmsg (rx_calls 1)
 * and handed on in order, each under its own receive time: a horizon between the second's
 * write and the third's hands on two, then holds the third (0) until it moves past. A
 * datagram that is no CAN frame is PORT_ERR_IO in its turn, after the good ones before it.
 * Real time reads a drained socket once per wake-up (pm3r_linux_can_woke). */
static void test_frames_are_read_in_one_call(void **s)
{
    (void)s;
    int sv[2];
    pm3r_linux_can c;
    pm3r_port port;
    stamped_pair(sv, &c, &port);
    unsigned char buf[CANFD_MTU];
    int64_t between = 0;
    for (uint8_t k = 0; k < 3u; ++k) {
        pm3r_can_frame in = {.id = 0x080u, .len = 64u, .flags = PM3R_CAN_FLAG_FD};
        in.data[0] = k;
        const size_t n = pm3r_linux_frame_to_kernel(&in, buf, sizeof buf);
        if (k == 2u) {
            const struct timespec pause = {0, 50000000L};
            (void)nanosleep(&pause, NULL);
            between = pm3r_linux_mono_ns();
            (void)nanosleep(&pause, NULL);
        }
        assert_int_equal(write(sv[1], buf, n), (ssize_t)n);
    }
    assert_int_equal(write(sv[1], buf, 3u), 3); /* no CAN frame */
    pm3r_can_frame out;
    c.horizon_ns = between;
    for (uint8_t k = 0; k < 2u; ++k) {
        assert_int_equal(port.bus.recv(port.bus.context, &out), 1);
        assert_int_equal(out.data[0], k);
    }
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0);
    assert_int_equal(c.rx_calls, 1u);
    c.horizon_ns = INT64_MAX;
    assert_int_equal(port.bus.recv(port.bus.context, &out), 1);
    assert_int_equal(out.data[0], 2u);
    assert_int_equal(port.bus.recv(port.bus.context, &out), PM3R_PORT_ERR_IO);
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0);
    assert_int_equal(c.rx_calls, 1u);
    assert_int_equal(c.rx_stamped, 4u);
    /* Real time: once drained, the socket is not read again until the next wake-up; a frame
     * that came since waits for it. */
    pm3r_linux_can_woke(&c);
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0);
    assert_int_equal(write(sv[1], buf, 3u), 3);
    assert_int_equal(port.bus.recv(port.bus.context, &out), 0);
    pm3r_linux_can_woke(&c);
    assert_int_equal(port.bus.recv(port.bus.context, &out), PM3R_PORT_ERR_IO);
    (void)close(sv[0]);
    (void)close(sv[1]);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_fd_frame_both_ways),
               cmocka_unit_test(test_classic_extended_remote_error),
               cmocka_unit_test(test_frames_are_read_in_one_call),
               cmocka_unit_test(test_open_refusals),
               cmocka_unit_test(test_plant_frames),
               cmocka_unit_test(test_plant_open_refusal),
               cmocka_unit_test(test_frames_carry_their_receive_time))
