/* pm3r_port_linux.c: SocketCAN port (pm3r_port_linux.h). */
#define _GNU_SOURCE
#include "pm3r_port_linux.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <net/if.h>
#include <net/if_arp.h>
/* After net/if.h: linux/can.h must not pull linux/if.h in first. */
#include <linux/can.h>
#include <linux/can/raw.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "pm3r_plant_can.h"

/* Bytes of socket receive buffer asked for (the kernel counts about 1 KiB a CAN FD frame). */
#define PM3R_LINUX_RCVBUF (4 * 1024 * 1024)

int pm3r_linux_frame_from_kernel(const void *kernel, size_t nbytes, pm3r_can_frame *out)
{
    struct canfd_frame k;
    if (nbytes != CAN_MTU && nbytes != CANFD_MTU) {
        return -1;
    }
    memset(&k, 0, sizeof k);
    memcpy(&k, kernel, nbytes);
    memset(out, 0, sizeof *out);
    out->flags = 0u;
    if ((k.can_id & CAN_EFF_FLAG) != 0u) {
        out->flags |= PM3R_CAN_FLAG_EXT;
        out->id = k.can_id & CAN_EFF_MASK;
    } else {
        out->id = k.can_id & CAN_SFF_MASK;
    }
    if ((k.can_id & CAN_ERR_FLAG) != 0u) {
        out->flags |= PM3R_CAN_FLAG_ERR;
    }
    if (nbytes == CANFD_MTU) {
        out->flags |= PM3R_CAN_FLAG_FD;
        if ((k.flags & CANFD_BRS) != 0u) {
            out->flags |= PM3R_CAN_FLAG_BRS;
        }
    } else if ((k.can_id & CAN_RTR_FLAG) != 0u) {
        out->flags |= PM3R_CAN_FLAG_RTR;
    }
    /* A classic frame holds 8 bytes at most; an FD one 64. */
    const uint8_t max = nbytes == CANFD_MTU ? (uint8_t)CANFD_MAX_DLEN : (uint8_t)CAN_MAX_DLEN;
    out->len = k.len > max ? max : k.len;
    memcpy(out->data, k.data, out->len);
    return 0;
}

size_t pm3r_linux_frame_to_kernel(const pm3r_can_frame *in, void *kernel, size_t kernel_size)
{
    struct canfd_frame k;
    memset(&k, 0, sizeof k);
    k.can_id = (in->flags & PM3R_CAN_FLAG_EXT) != 0u ? ((in->id & CAN_EFF_MASK) | CAN_EFF_FLAG)
                                                     : (in->id & CAN_SFF_MASK);
    const int fd = (in->flags & PM3R_CAN_FLAG_FD) != 0u;
    const uint8_t max = fd ? (uint8_t)CANFD_MAX_DLEN : (uint8_t)CAN_MAX_DLEN;
    k.len = in->len > max ? max : in->len;
    if (fd && (in->flags & PM3R_CAN_FLAG_BRS) != 0u) {
        k.flags = CANFD_BRS;
    }
    memcpy(k.data, in->data, k.len);
    const size_t n = fd ? (size_t)CANFD_MTU : (size_t)CAN_MTU;
    memcpy(kernel, &k, n < kernel_size ? n : kernel_size);
    return n;
}

static int can_send(void *context, const pm3r_can_frame *frame)
{
    pm3r_linux_can *c = context;
    unsigned char buf[CANFD_MTU];
    const size_t n = pm3r_linux_frame_to_kernel(frame, buf, sizeof buf);
    const ssize_t w = write(c->fd, buf, n);
    if (w == (ssize_t)n) {
        return 0;
    }
    if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS)) {
        return PM3R_PORT_ERR_AGAIN;
    }
    if (w < 0 && (errno == ENETDOWN || errno == ENODEV || errno == ENXIO)) {
        return PM3R_PORT_ERR_DOWN;
    }
    return PM3R_PORT_ERR_IO;
}

int64_t pm3r_linux_mono_ns(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * INT64_C(1000000000) + (int64_t)ts.tv_nsec;
}

void pm3r_linux_can_sync_clock(pm3r_linux_can *c)
{
    struct timespec rt;
    (void)clock_gettime(CLOCK_REALTIME, &rt);
    const int64_t mono = pm3r_linux_mono_ns();
    c->realtime_off_ns = (int64_t)rt.tv_sec * INT64_C(1000000000) + (int64_t)rt.tv_nsec - mono;
}

int pm3r_linux_frame_due(int64_t rx_ns, int64_t horizon_ns)
{
    return rx_ns < horizon_ns;
}

/* The receive time of a datagram from its control messages (SO_TIMESTAMPNS, moved to
 * CLOCK_MONOTONIC); without a stamp (a kernel without it) the time it is read, the best there is. */
static int64_t rx_time(pm3r_linux_can *c, struct msghdr *msg)
{
    for (struct cmsghdr *cm = CMSG_FIRSTHDR(msg); cm != NULL; cm = CMSG_NXTHDR(msg, cm)) {
        if (cm->cmsg_level == SOL_SOCKET && cm->cmsg_type == SCM_TIMESTAMPNS &&
            cm->cmsg_len >= CMSG_LEN(sizeof(struct timespec))) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(cm), sizeof ts);
            ++c->rx_stamped;
            return (int64_t)ts.tv_sec * INT64_C(1000000000) + (int64_t)ts.tv_nsec - c->realtime_off_ns;
        }
    }
    ++c->rx_unstamped;
    return pm3r_linux_mono_ns();
}

/* Datagrams read in one recvmmsg: the buffers, and for the drive's socket room for one
 * SCM_TIMESTAMPNS (struct timespec) each, aligned as cmsg needs. */
typedef struct rx_batch {
    unsigned char buf[PM3R_LINUX_RX_BATCH][CANFD_MTU];
    union {
        struct cmsghdr align;
        unsigned char space[CMSG_SPACE(sizeof(struct timespec))];
    } control[PM3R_LINUX_RX_BATCH];
    struct iovec iov[PM3R_LINUX_RX_BATCH];
    struct mmsghdr msgs[PM3R_LINUX_RX_BATCH];
} rx_batch;

/* Up to max (<= PM3R_LINUX_RX_BATCH) datagrams waiting on fd, without blocking, with their
 * receive stamps if stamped: recvmmsg's result (-1 with errno set). */
static int recv_batch(int fd, rx_batch *b, unsigned max, int stamped)
{
    memset(b->msgs, 0, sizeof b->msgs);
    for (unsigned k = 0; k < max; ++k) {
        b->iov[k] = (struct iovec){.iov_base = b->buf[k], .iov_len = sizeof b->buf[k]};
        b->msgs[k].msg_hdr.msg_iov = &b->iov[k];
        b->msgs[k].msg_hdr.msg_iovlen = 1;
        if (stamped) {
            b->msgs[k].msg_hdr.msg_control = b->control[k].space;
            b->msgs[k].msg_hdr.msg_controllen = sizeof b->control[k].space;
        }
    }
    return recvmmsg(fd, b->msgs, max, MSG_DONTWAIT, NULL);
}

/* Fills the empty queue with the frames waiting, up to PM3R_LINUX_RX_BATCH, in one call:
 * 1 (some), 0 (none waiting) or a pm3r_port_err. */
static int read_batch(pm3r_linux_can *c)
{
    rx_batch b;
    const int n = recv_batch(c->fd, &b, PM3R_LINUX_RX_BATCH, 1);
    c->rx_drained = (uint8_t)(c->rx_per_wake && n < (int)PM3R_LINUX_RX_BATCH);
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            return 0;
        }
        /* Set down: frames flow again once it is up. Deleted (ENODEV): they never will. */
        return errno == ENETDOWN ? PM3R_PORT_ERR_DOWN : PM3R_PORT_ERR_IO;
    }
    ++c->rx_calls;
    for (int k = 0; k < n; ++k) {
        c->rx_bad[k] = (int8_t)(pm3r_linux_frame_from_kernel(b.buf[k], (size_t)b.msgs[k].msg_len, &c->rx_frame[k]) != 0);
        c->rx_at[k] = rx_time(c, &b.msgs[k].msg_hdr);
    }
    c->rx_head = 0u;
    c->rx_count = (uint8_t)n;
    return n > 0 ? 1 : 0;
}

void pm3r_linux_can_woke(pm3r_linux_can *c)
{
    c->rx_per_wake = 1u;
    c->rx_drained = 0u;
}

static int can_recv(void *context, pm3r_can_frame *frame)
{
    pm3r_linux_can *c = context;
    if (c->rx_head >= c->rx_count) {
        if (c->rx_drained) {
            return 0;
        }
        const int rc = read_batch(c);
        if (rc != 1) {
            return rc;
        }
    }
    const unsigned h = c->rx_head;
    if (!pm3r_linux_frame_due(c->rx_at[h], c->horizon_ns)) {
        return 0; /* it came after the next cycle's time: that cycle runs first */
    }
    ++c->rx_head;
    if (c->rx_bad[h]) {
        return PM3R_PORT_ERR_IO;
    }
    *frame = c->rx_frame[h];
    c->rx_ns = c->rx_at[h];
    return 1;
}

static uint32_t clock_ns(void *context)
{
    const pm3r_linux_can *c = context;
    if (!c->timing) {
        return 0u;
    }
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * UINT64_C(1000000000) + (uint64_t)ts.tv_nsec);
}

static void servo_write(void *context, const pm3r_servo_cmd *cmd)
{
    pm3r_linux_can *c = context;
    c->servo = *cmd;
    ++c->servo_writes;
}

/* The plant frames through the code cantools generates from pm3r_plant.dbc
 * (pm3r_plant_can.h); every node's PlantTorque has node 1's layout (the generator checks it),
 * packed at ID 0x200 + node. */
void pm3r_plant_pack_torque(pm3r_can_frame *f, uint8_t node, uint32_t cycle, int32_t tau_raw,
                            uint8_t flags)
{
    memset(f, 0, sizeof *f);
    const struct pm3r_plant_can_plant_torque_1_t t = {
        .cycle = cycle,
        .tau = tau_raw,
        .active = (uint8_t)((flags & PM3R_TORQUE_ACTIVE) != 0u),
        .hold = (uint8_t)((flags & PM3R_TORQUE_HOLD) != 0u),
    };
    (void)pm3r_plant_can_plant_torque_1_pack(f->data, &t, PM3R_PLANT_CAN_PLANT_TORQUE_1_LENGTH);
    f->id = PM3R_PLANT_ID_TORQUE + node;
    f->len = (uint8_t)PM3R_PLANT_CAN_PLANT_TORQUE_1_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
}

void pm3r_plant_pack_query(pm3r_can_frame *f, uint8_t node)
{
    memset(f, 0, sizeof *f);
    const struct pm3r_plant_can_plant_query_t q = {.node = node};
    (void)pm3r_plant_can_plant_query_pack(f->data, &q, PM3R_PLANT_CAN_PLANT_QUERY_LENGTH);
    f->id = PM3R_PLANT_CAN_PLANT_QUERY_FRAME_ID;
    f->len = (uint8_t)PM3R_PLANT_CAN_PLANT_QUERY_LENGTH;
    f->flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
}

int pm3r_plant_unpack_encoder(const pm3r_can_frame *f, uint8_t node, uint32_t *cycle,
                              int32_t *count)
{
    struct pm3r_plant_can_plant_encoder_t e;
    if (f->id != PM3R_PLANT_CAN_PLANT_ENCODER_FRAME_ID || f->len != PM3R_PLANT_CAN_PLANT_ENCODER_LENGTH ||
        (f->flags & (PM3R_CAN_FLAG_EXT | PM3R_CAN_FLAG_ERR | PM3R_CAN_FLAG_RTR)) != 0u ||
        node < 1u || node > 3u ||
        pm3r_plant_can_plant_encoder_unpack(&e, f->data, PM3R_PLANT_CAN_PLANT_ENCODER_LENGTH) != 0) {
        return -1;
    }
    const int32_t counts[3] = {e.count_1, e.count_2, e.count_3};
    *cycle = e.cycle;
    *count = counts[node - 1u];
    return 0;
}

static int plant_send(pm3r_linux_can *c, const pm3r_can_frame *f)
{
    unsigned char buf[CANFD_MTU];
    const size_t n = pm3r_linux_frame_to_kernel(f, buf, sizeof buf);
    if (write(c->plant_fd, buf, n) != (ssize_t)n) {
        ++c->plant_errors;
        return PM3R_PORT_ERR_IO;
    }
    return 0;
}

static uint64_t now_us(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * UINT64_C(1000000) + (uint64_t)ts.tv_nsec / 1000u;
}

/* The newest PlantEncoder waiting that is newer than the last one used, if any: the frames
 * waiting read PLANT_BATCH at a time (one system call for the cycle's frame and the check that
 * no newer one waits, which costs tens of us in a User-mode Linux guest). */
enum { PLANT_BATCH = 8 };
_Static_assert(PLANT_BATCH <= PM3R_LINUX_RX_BATCH, "a plant batch fits an rx_batch");
static int plant_take(pm3r_linux_can *c, int32_t *count)
{
    int got = 0;
    for (;;) {
        rx_batch b;
        const int n = recv_batch(c->plant_fd, &b, PLANT_BATCH, 0);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
                return got;
            }
            ++c->plant_errors;
            return errno == ENETDOWN || errno == ENODEV ? PM3R_PORT_ERR_DOWN : PM3R_PORT_ERR_IO;
        }
        for (int k = 0; k < n; ++k) {
            pm3r_can_frame f;
            uint32_t cycle = 0u;
            int32_t value = 0;
            if (pm3r_linux_frame_from_kernel(b.buf[k], (size_t)b.msgs[k].msg_len, &f) != 0 ||
                pm3r_plant_unpack_encoder(&f, c->node, &cycle, &value) != 0) {
                continue;
            }
            ++c->encoder_frames;
            /* Newer: cycles compared modulo 2^32. One plant's cycles only go forward, so an
             * older one is a plant started again on drives that stayed up (the next run of a
             * host that keeps its drives): taken, and the cycles followed from there. The same
             * cycle again (a PlantQuery's answer) is not news. */
            const int32_t ahead = (int32_t)(cycle - c->cycle);
            if (c->have_cycle && ahead < 0) {
                ++c->plant_restarts;
            }
            if (!c->have_cycle || ahead != 0) {
                c->cycle = cycle;
                c->have_cycle = 1u;
                *count = value;
                got = 1;
            }
        }
        if (n < (int)PLANT_BATCH) {
            return got; /* drained */
        }
    }
}

static int encoder_read(void *context, int32_t *count)
{
    pm3r_linux_can *c = context;
    if (!c->plant_open) {
        return PM3R_PORT_ERR_DOWN;
    }
    if (!c->queried) {
        pm3r_can_frame q;
        pm3r_plant_pack_query(&q, c->node);
        (void)plant_send(c, &q);
        c->queried = 1u;
    }
    /* Real time (a horizon set: the time of the cycle being run): the wait ends when the next
     * cycle is due, one plant_wait_us (the cycle period) past it, on the drive's own grid; a
     * cycle run late, catching up after the process was not scheduled, takes what is there
     * without waiting (the drive may run it on a predicted count: encoder_hold_cycles), so
     * that it catches up instead of waiting out a plant period for each missed cycle.
     * Lockstep: up to plant_wait_us from now; once the plant has missed a wait, the drive is
     * in FAULT (ENCODER) and holds: the next cycles take what is there without waiting again,
     * until a frame comes. */
    const uint64_t deadline =
        c->horizon_ns != INT64_MAX
            ? (uint64_t)(c->horizon_ns / 1000) + c->plant_wait_us
            : now_us() + (c->plant_lost ? 0u : c->plant_wait_us);
    for (;;) {
        const int rc = plant_take(c, count);
        if (rc != 0) {
            c->plant_lost = 0u;
            return rc;
        }
        const uint64_t t = now_us();
        if (t >= deadline) {
            ++c->encoder_timeouts;
            c->plant_lost = 1u;
            return 0;
        }
        struct pollfd p = {.fd = c->plant_fd, .events = POLLIN, .revents = 0};
        const uint64_t left_ms = (deadline - t + 999u) / 1000u;
        (void)poll(&p, 1, (int)(left_ms > 60000u ? 60000u : left_ms));
    }
}

static void torque_write(void *context, int32_t tau_raw, uint8_t flags)
{
    pm3r_linux_can *c = context;
    if (!c->plant_open) {
        return;
    }
    pm3r_can_frame f;
    pm3r_plant_pack_torque(&f, c->node, c->have_cycle ? c->cycle : 0u, pm3r_plant_tau_from_port(tau_raw), flags);
    if (plant_send(c, &f) == 0) {
        ++c->torque_writes;
    }
}

int32_t pm3r_plant_tau_from_port(int32_t tau_raw)
{
    _Static_assert(PM3R_TORQUE_FB == 27, "the plant's 2^-24 is three bits coarser");
    return (int32_t)(((int64_t)tau_raw + 4) >> 3);
}

static int32_t power_fault(void *context)
{
    const pm3r_linux_can *c = context;
    return c->power_fault;
}

void pm3r_linux_port(pm3r_linux_can *c, pm3r_port *port)
{
    *port = (pm3r_port){
        .bus = {.context = c, .send = can_send, .recv = can_recv},
        .clock = {.context = c, .ns = clock_ns},
        .axis = {.context = c, .servo_write = servo_write, .fault = power_fault, .encoder_read = encoder_read,
                 .torque_write = torque_write},
        .store = {.context = NULL, .write = NULL},
    };
}

/* A raw CAN FD socket bound to channel after the interface checks; -1 with err. */
static int open_socket(const char *channel, char *err, size_t err_len)
{
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    if (channel == NULL || channel[0] == '\0' || strlen(channel) >= sizeof ifr.ifr_name) {
        snprintf(err, err_len, "%s: not an interface name", channel != NULL ? channel : "(null)");
        return -1;
    }
    memcpy(ifr.ifr_name, channel, strlen(channel) + 1u);
    const unsigned index = if_nametoindex(channel);
    if (index == 0u) {
        snprintf(err, err_len, "%s: no such CAN interface", channel);
        return -1;
    }
    /* Interface checks through an ordinary socket, which works even where the kernel has no
     * CAN support at all. */
    const int probe = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (probe < 0) {
        snprintf(err, err_len, "%s: cannot query the interface: %s", channel, strerror(errno));
        return -1;
    }
    int bad = 0;
    if (ioctl(probe, SIOCGIFHWADDR, &ifr) != 0 || ifr.ifr_hwaddr.sa_family != ARPHRD_CAN) {
        snprintf(err, err_len, "%s: not a CAN interface", channel);
        bad = 1;
    } else if (ioctl(probe, SIOCGIFFLAGS, &ifr) != 0 || (ifr.ifr_flags & IFF_UP) == 0) {
        snprintf(err, err_len, "%s: the interface is down (ip link set %s up)", channel, channel);
        bad = 1;
    } else if (ioctl(probe, SIOCGIFMTU, &ifr) != 0 || ifr.ifr_mtu != (int)CANFD_MTU) {
        snprintf(err, err_len, "%s: MTU %d, not CAN FD (ip link set %s mtu %d)", channel, ifr.ifr_mtu,
                 channel, (int)CANFD_MTU);
        bad = 1;
    }
    (void)close(probe);
    if (bad) {
        return -1;
    }
    const int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        snprintf(err, err_len, "%s: cannot open a raw CAN socket: %s", channel, strerror(errno));
        return -1;
    }
    const int on = 1;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) != 0) {
        snprintf(err, err_len, "%s: no CAN FD frames on this socket: %s", channel, strerror(errno));
        (void)close(fd);
        return -1;
    }
    /* The kernel's receive time on every frame (can_recv orders frames and cycles by it). A
     * kernel that refuses gives none: frames are then stamped when read. */
    (void)setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
    /* Room for a stall: a 1 kHz stream brings four frames a millisecond, and a process that
     * is not scheduled for 100 ms (a loaded host, a guest's one CPU) must find them all when
     * it runs (the default, about 200 frames' worth, overflowed: seq gaps). FORCE needs
     * CAP_NET_ADMIN; without, the plain request is capped at net.core.rmem_max. */
    const int rcvbuf = PM3R_LINUX_RCVBUF;
    if (setsockopt(fd, SOL_SOCKET, SO_RCVBUFFORCE, &rcvbuf, sizeof rcvbuf) != 0) {
        (void)setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)index;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        snprintf(err, err_len, "%s: cannot bind: %s", channel, strerror(errno));
        (void)close(fd);
        return -1;
    }
    return fd;
}

int pm3r_linux_can_open(pm3r_linux_can *c, const char *channel, char *err, size_t err_len)
{
    c->fd = open_socket(channel, err, err_len);
    c->horizon_ns = INT64_MAX;
    c->rx_head = c->rx_count = 0u;
    c->rx_per_wake = c->rx_drained = 0u;
    pm3r_linux_can_sync_clock(c);
    return c->fd >= 0 ? 0 : -1;
}

int pm3r_linux_plant_open(pm3r_linux_can *c, const char *channel, uint8_t node, uint32_t wait_us,
                          char *err, size_t err_len)
{
    c->plant_open = 0u;
    const int fd = open_socket(channel, err, err_len);
    if (fd < 0) {
        return -1;
    }
    /* PlantEncoder only: the other drives' torques and queries are not this drive's. */
    const struct can_filter only = {.can_id = PM3R_PLANT_ID_ENCODER,
                                    .can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG};
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FILTER, &only, sizeof only) != 0) {
        snprintf(err, err_len, "%s: cannot filter the plant bus: %s", channel, strerror(errno));
        (void)close(fd);
        return -1;
    }
    c->plant_fd = fd;
    c->plant_open = 1u;
    c->node = node;
    c->plant_wait_us = wait_us;
    /* No query sent, no wait timed out, no encoder cycle heard yet. */
    c->queried = c->plant_lost = c->have_cycle = 0u;
    c->cycle = 0u;
    return 0;
}

void pm3r_linux_can_close(pm3r_linux_can *c)
{
    if (c->fd >= 0) {
        (void)close(c->fd);
        c->fd = -1;
    }
    if (c->plant_open) {
        (void)close(c->plant_fd);
        c->plant_open = 0u;
    }
}
