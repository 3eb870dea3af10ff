/* pm3r_hal.c: the HAL component's body (pm3r_hal.h): SocketCAN around pm3r_cnc. */
#define _GNU_SOURCE
#include "pm3r_hal.h"

#include <errno.h>
#include <fcntl.h>
#include <net/if.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

#include "pm3r_cnc.h"
#include "pm3r_linux_params.h"

/* Frames read per period at most: a babbling bus cannot hold the servo thread. */
#define RX_MAX 256

static pm3r_cnc cnc;
static int sock = -1;

int pm3r_hal_setup(const char *iface, const char *machine, const char *profile, int period_us,
                   int lead_ms, int watchdog_ms, char *err, size_t err_len)
{
    pm3r_cnc_config cfg;
    memset(&cfg, 0, sizeof cfg);
    if (strcmp(profile, "full") == 0) {
        cfg.profile = PM3R_CNC_FULL;
    } else if (strcmp(profile, "compact") == 0) {
        cfg.profile = PM3R_CNC_COMPACT;
    } else {
        snprintf(err, err_len, "profile=%s: expected full or compact", profile);
        return -1;
    }
    if (period_us <= 0 || lead_ms <= 0 || watchdog_ms <= 0) {
        snprintf(err, err_len, "period_us=%d, lead_ms=%d, watchdog_ms=%d: each must be positive",
                 period_us, lead_ms, watchdog_ms);
        return -1;
    }
    cfg.period_us = (uint32_t)period_us;
    cfg.lead_ms = (uint32_t)lead_ms;
    cfg.watchdog_ms = (uint32_t)watchdog_ms;
    /* a drive whose statuses stop for the lead plus its own watchdog has stopped */
    cfg.silent_us = cfg.lead_ms * 1000u + cfg.watchdog_ms * 1000u;
    cfg.enable_timeout_us = 500000u;
    if (machine == NULL || machine[0] == '\0') {
        snprintf(err, err_len, "machine=FILE is required (the drives' machine file)");
        return -1;
    }
    pm3r_machine m;
    const pm3r_machine_entry *entry = NULL;
    char why[400];
    if (pm3r_linux_load_machine(machine, &m, &entry, why, sizeof why) != 0) {
        snprintf(err, err_len, "%s", why);
        return -1;
    }
    if (pm3r_cnc_init(&cnc, &m, &cfg, why, sizeof why) != 0) {
        snprintf(err, err_len, "%s: %s", machine, why);
        return -1;
    }
    const unsigned idx = if_nametoindex(iface);
    if (idx == 0u) {
        snprintf(err, err_len, "%s: no such CAN interface", iface);
        return -1;
    }
    const int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        snprintf(err, err_len, "%s: CAN socket: %s", iface, strerror(errno));
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, iface, IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFMTU, &ifr) < 0 || ifr.ifr_mtu != (int)CANFD_MTU) {
        snprintf(err, err_len, "%s: not a CAN FD interface (MTU %d; ip link set %s mtu 72)", iface,
                 ifr.ifr_mtu, iface);
        close(s);
        return -1;
    }
    if (ioctl(s, SIOCGIFFLAGS, &ifr) < 0 || !(ifr.ifr_flags & IFF_UP)) {
        snprintf(err, err_len, "%s: the interface is down", iface);
        close(s);
        return -1;
    }
    const int on = 1;
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)idx;
    const int fl = fcntl(s, F_GETFL);
    if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) < 0 ||
        bind(s, (struct sockaddr *)&addr, sizeof addr) < 0 || fl < 0 ||
        fcntl(s, F_SETFL, fl | O_NONBLOCK) < 0) {
        snprintf(err, err_len, "%s: %s", iface, strerror(errno));
        close(s);
        return -1;
    }
    sock = s;
    return 0;
}

int pm3r_hal_period(long period_ns, const double pos_cmd[3], const int amp_enable[3], int estop,
                    int ff, pm3r_hal_out *out, char *err, size_t err_len)
{
    if ((long)cnc.cfg.period_us * 1000L != period_ns || sock < 0) {
        snprintf(err, err_len, "the servo thread's period is %ld ns, not period_us=%u: nothing sent",
                 period_ns, cnc.cfg.period_us);
        for (int i = 0; i < 3; ++i) {
            out->o_amp_fault[i] = 1;
        }
        return -1;
    }
    for (int k = 0; k < RX_MAX; ++k) {
        struct canfd_frame cf;
        const ssize_t r = recv(sock, &cf, sizeof cf, MSG_DONTWAIT);
        if (r < 0) {
            break;
        }
        if ((cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0u) {
            continue;
        }
        pm3r_can_frame f;
        memset(&f, 0, sizeof f);
        f.id = cf.can_id & CAN_SFF_MASK;
        f.len = cf.len > PM3R_CAN_MAX_LEN ? (uint8_t)PM3R_CAN_MAX_LEN : cf.len;
        f.flags = r == (ssize_t)CANFD_MTU ? PM3R_CAN_FLAG_FD : 0u;
        memcpy(f.data, cf.data, f.len);
        pm3r_cnc_rx(&cnc, &f);
    }
    pm3r_can_frame tx[PM3R_CNC_TX_MAX];
    const size_t n = pm3r_cnc_period(&cnc, pos_cmd, amp_enable, estop, ff, tx);
    for (size_t k = 0; k < n; ++k) {
        struct canfd_frame cf;
        memset(&cf, 0, sizeof cf);
        cf.can_id = tx[k].id;
        cf.len = tx[k].len;
        cf.flags = CANFD_BRS;
        memcpy(cf.data, tx[k].data, tx[k].len);
        if (write(sock, &cf, CANFD_MTU) != (ssize_t)CANFD_MTU) {
            ++out->o_tx_errors;
        }
    }
    out->o_fk_status = pm3r_cnc_feedback(&cnc, pos_cmd, out->o_pos_fb);
    for (int i = 0; i < 3; ++i) {
        const pm3r_cnc_drive *d = &cnc.drive[i];
        out->o_amp_fault[i] = pm3r_cnc_amp_fault(&cnc, i);
        out->o_state[i] = d->state;
        out->o_fault[i] = d->fault;
        out->o_why[i] = (int)d->why;
        out->o_ferror[i] = d->following_error;
        out->o_tau_ff[i] = d->tau_ff;
        out->o_theta[i] = d->theta_meas;
    }
    out->o_setpoints = cnc.cnt_setpoints;
    out->o_rx = cnc.cnt_rx;
    return 0;
}

void pm3r_hal_cleanup(void)
{
    if (sock >= 0) {
        close(sock);
        sock = -1;
    }
}
