// main.cpp: pm3r-plant, the simulated machine on its own CAN FD bus. The socket, the clock, the
// signals and the log around the portable core (pm3r_plant.h, plant.hpp); docs/plant.md.
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <string>

#include <fcntl.h>
#include <net/if.h>
#include <net/if_arp.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>
// After net/if.h: linux/can.h must not pull linux/if.h in first.
#include <linux/can.h>
#include <linux/can/raw.h>

#include "plant.hpp"

namespace {

using pm3r::plant::Counters;
using pm3r::plant::Options;

volatile std::sig_atomic_t g_stop = 0;  // set by SIGINT/SIGTERM: finish the log, print, exit 0

void on_signal(int) { g_stop = 1; }

volatile std::sig_atomic_t g_usr1 = 0;  // set by SIGUSR1: the --fault ...@usr1 act from now

void on_usr1(int) { g_usr1 = 1; }

double now_s() {
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// A raw CAN FD socket on the plant's interface, checked as the drive's Linux port checks it.
int open_bus(const std::string &channel, std::string *err) {
    ifreq ifr{};
    std::memcpy(ifr.ifr_name, channel.c_str(), channel.size() + 1);
    const unsigned index = if_nametoindex(channel.c_str());
    if (index == 0u) {
        *err = channel + ": no such CAN interface";
        return -1;
    }
    const int probe = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (probe < 0) {
        *err = channel + ": cannot query the interface: " + std::strerror(errno);
        return -1;
    }
    if (ioctl(probe, SIOCGIFHWADDR, &ifr) != 0 || ifr.ifr_hwaddr.sa_family != ARPHRD_CAN)
        *err = channel + ": not a CAN interface";
    else if (ioctl(probe, SIOCGIFFLAGS, &ifr) != 0 || (ifr.ifr_flags & IFF_UP) == 0)
        *err = channel + ": the interface is down (ip link set " + channel + " up)";
    else if (ioctl(probe, SIOCGIFMTU, &ifr) != 0 || ifr.ifr_mtu != static_cast<int>(CANFD_MTU))
        *err = channel + ": MTU " + std::to_string(ifr.ifr_mtu) + ", not CAN FD (ip link set " + channel + " mtu 72)";
    close(probe);
    if (!err->empty()) return -1;
    const int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        *err = channel + ": cannot open a raw CAN socket: " + std::strerror(errno);
        return -1;
    }
    const int on = 1;
    if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) != 0) {
        *err = channel + ": no CAN FD frames on this socket: " + std::strerror(errno);
        close(fd);
        return -1;
    }
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(index);
    if (bind(fd, reinterpret_cast<sockaddr *>(&addr), sizeof addr) != 0) {
        *err = channel + ": cannot bind: " + std::strerror(errno);
        close(fd);
        return -1;
    }
    return fd;
}

// 1: a frame, 0: none waiting, -1: a socket error (errno).
// Frames read but not yet handed on: recvmmsg takes up to kBatch waiting in one system call (a
// cycle brings three torques; in a User-mode Linux guest a call costs tens of us).
struct RxQueue {
    static constexpr unsigned kBatch = 16;
    canfd_frame k[kBatch]{};
    ssize_t len[kBatch]{};
    unsigned head = 0, count = 0;
};

int recv_frame(int fd, RxQueue *q, pm3r_plant_frame *out) {
    if (q->head == q->count) {
        iovec iov[RxQueue::kBatch];
        mmsghdr msgs[RxQueue::kBatch];
        std::memset(msgs, 0, sizeof msgs);
        for (unsigned i = 0; i < RxQueue::kBatch; ++i) {
            iov[i] = iovec{&q->k[i], sizeof q->k[i]};
            msgs[i].msg_hdr.msg_iov = &iov[i];
            msgs[i].msg_hdr.msg_iovlen = 1;
        }
        const int n = recvmmsg(fd, msgs, RxQueue::kBatch, MSG_DONTWAIT, nullptr);
        if (n < 0) return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR ? 0 : -1;
        if (n == 0) return 0;
        for (int i = 0; i < n; ++i) q->len[i] = static_cast<ssize_t>(msgs[i].msg_len);
        q->head = 0;
        q->count = static_cast<unsigned>(n);
    }
    const canfd_frame &k = q->k[q->head];
    const ssize_t r = q->len[q->head];
    ++q->head;
    *out = pm3r_plant_frame{};
    if (r != static_cast<ssize_t>(CAN_MTU) && r != static_cast<ssize_t>(CANFD_MTU)) {
        out->flags = PM3R_PLANT_FRAME_ERR;  // not a frame: refused by id
        return 1;
    }
    if ((k.can_id & CAN_EFF_FLAG) != 0u) out->flags |= PM3R_PLANT_FRAME_EXT;
    if ((k.can_id & CAN_ERR_FLAG) != 0u) out->flags |= PM3R_PLANT_FRAME_ERR;
    if (r == static_cast<ssize_t>(CANFD_MTU))
        out->flags |= PM3R_PLANT_FRAME_FD;
    else if ((k.can_id & CAN_RTR_FLAG) != 0u)
        out->flags |= PM3R_PLANT_FRAME_RTR;
    out->id = (out->flags & PM3R_PLANT_FRAME_EXT) ? (k.can_id & CAN_EFF_MASK) : (k.can_id & CAN_SFF_MASK);
    const uint8_t max = r == static_cast<ssize_t>(CANFD_MTU) ? CANFD_MAX_DLEN : CAN_MAX_DLEN;
    out->len = k.len > max ? max : k.len;
    std::memcpy(out->data, k.data, out->len);
    return 1;
}

// Sends with a short, bounded retry when the queue is full (about 10 ms in all).
bool send_frame(int fd, const pm3r_plant_frame &f) {
    canfd_frame k{};
    k.can_id = f.id & CAN_SFF_MASK;
    k.len = f.len;
    k.flags = CANFD_BRS;
    std::memcpy(k.data, f.data, f.len);
    for (int attempt = 0; attempt < 200; ++attempt) {
        const ssize_t w = write(fd, &k, CANFD_MTU);
        if (w == static_cast<ssize_t>(CANFD_MTU)) return true;
        if (w >= 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOBUFS && errno != EINTR)) return false;
        const timespec pause{0, 50000};
        nanosleep(&pause, nullptr);
    }
    return false;
}

struct Run {
    const Options &o;
    pm3r_plant &plant;
    Counters c;
    int fd = -1;
    RxQueue rx;
    std::FILE *log = nullptr;
    std::string error;  // a run-time error (exit 1)
    uint64_t log_bytes = 0;

    // One row, unless it would take the log past --log-max-mb: then the log ends there (the
    // header and every row before stay whole), stderr says so once, and the summary's log_full.
    void write_log(const pm3r_plant_row &row) {
        if (c.log_full) return;
        const std::string text = pm3r::plant::log_row(row);
        const uint64_t limit = static_cast<uint64_t>(o.log_max_mb) * 1000000u;
        if (log_bytes + text.size() > limit) {
            c.log_full = true;
            std::fprintf(stderr,
                         "pm3r-plant: %s: reached --log-max-mb %ld MB at t = %.9g s after %" PRIu64
                         " rows; no more rows are written, the run goes on\n",
                         o.log.c_str(), o.log_max_mb, row.t, c.log_rows);
            return;
        }
        std::fputs(text.c_str(), log);
        log_bytes += text.size();
        ++c.log_rows;
    }

    // The cycle number of the frames: the cycles integrated plus, in real time, the periods the
    // machine was held at its start (a new number each, so that a drive takes every broadcast).
    uint32_t cycle() const { return static_cast<uint32_t>(plant.cycles + c.braked); }

    bool broadcast() {
        int32_t count[3];
        char err[256];
        if (pm3r_plant_encoder(&plant, count, err, sizeof err) != 0) {
            error = err;
            return false;
        }
        pm3r_plant_frame f;
        const uint64_t us = plant.cycles * static_cast<uint64_t>(o.cycle_us);
        pm3r_plant_encoder_frame(cycle(), count, static_cast<uint32_t>(us), &f);
        if (!send_frame(fd, f)) ++c.tx_errors;
        return true;
    }

    // One cycle with the drives' commands: limit, integrate, log, broadcast the next encoders.
    bool advance(const double tau_cmd[3], const int active[3], const int hold[3]) {
        double tau[3];
        for (int i = 0; i < 3; ++i) {
            c.hold[i] += hold[i] ? 1u : 0u;
            int limited = 0;
            tau[i] = pm3r_plant_limit(&plant, i + 1, tau_cmd[i], active[i], &limited);
            c.limited[i] += static_cast<uint64_t>(limited);
        }
        pm3r_plant_row row;
        char err[512];
        if (pm3r_plant_step(&plant, tau, &row, err, sizeof err) != 0) {
            error = err;
            return false;
        }
        if (log != nullptr) write_log(row);
        ++c.cycles;
        return broadcast();
    }

    // Waits until the monotonic time `until` (s) or a signal; with frames: or a frame.
    void wait(double until, bool frames = true) {
        const double dt = until - now_s();
        if (dt <= 0.0) return;
        timespec ts{};
        ts.tv_sec = static_cast<time_t>(dt);
        ts.tv_nsec = static_cast<long>((dt - static_cast<double>(ts.tv_sec)) * 1e9);
        pollfd p{fd, POLLIN, 0};
        ppoll(frames ? &p : nullptr, frames ? 1 : 0, &ts, nullptr);
    }

    // Next frame waiting: 1 with msg (or a refusal counted and 2), 0 none, -1 socket error.
    int next(pm3r_plant_msg *msg) {
        pm3r_plant_frame f;
        const int r = recv_frame(fd, &rx, &f);
        if (r < 0) {
            error = o.channel + ": " + std::strerror(errno);
            return -1;
        }
        if (r == 0) return 0;
        int reason = 0;
        if (pm3r_plant_frame_parse(&f, msg, &reason) < 0) {
            ++c.refused[reason];
            return 2;
        }
        return 1;
    }

    bool done(uint64_t target) const { return g_stop != 0 || plant.cycles >= target; }

    // Takes every frame waiting: answers each query with the encoder frame (and sets *queried),
    // hands each torque to offer(msg, &reason), counting what it refuses. False on a socket error.
    template <class Offer>
    bool drain(bool *queried, Offer offer) {
        pm3r_plant_msg m;
        int r;
        while ((r = next(&m)) != 0) {
            if (r < 0) return false;
            if (r == 2) continue;
            if (m.kind == PM3R_PLANT_MSG_QUERY) {
                ++c.queries;
                if (!broadcast()) return false;
                *queried = true;
                continue;
            }
            int reason = 0;
            if (offer(&m, &reason) != 0) ++c.refused[reason];
        }
        return true;
    }

    // Returns the exit status and sets stop.
    int lockstep(uint64_t target, std::string *stop) {
        pm3r_plant_lockstep ls;
        pm3r_plant_lockstep_start(&ls, cycle());
        if (!broadcast()) return 1;
        double deadline = now_s() + o.lockstep_timeout;
        while (!done(target)) {
            wait(deadline);
            bool queried = false;
            if (!drain(&queried, [&](const pm3r_plant_msg *m, int *reason) {
                    return pm3r_plant_lockstep_offer(&ls, m, reason);
                }))
                return 1;
            // Cycle 0 waits for the drives to come up: each one's first query restarts it.
            if (queried && plant.cycles == 0) deadline = now_s() + o.lockstep_timeout;
            if (pm3r_plant_lockstep_ready(&ls)) {
                if (!advance(ls.tau, ls.active, ls.hold)) return 1;
                pm3r_plant_lockstep_start(&ls, cycle());
                deadline = now_s() + o.lockstep_timeout;
            } else if (now_s() >= deadline && g_stop == 0) {
                int missing[3];
                pm3r_plant_lockstep_missing(&ls, missing);
                std::string who;
                for (int i = 0; i < 3; ++i) {
                    if (!missing[i]) continue;
                    ++c.missing[i];
                    who += (who.empty() ? "" : ", ") + std::to_string(i + 1);
                }
                std::fprintf(stderr, "pm3r-plant: lockstep cycle %" PRIu32 " (t = %.6f s): no torque from node %s within %g s\n",
                             cycle(), plant.t, who.c_str(), o.lockstep_timeout);
                *stop = "missing";
                return 3;
            }
        }
        *stop = g_stop != 0 ? "signal" : "duration";
        return 0;
    }

    int realtime(uint64_t target, std::string *stop) {
        pm3r_plant_realtime rt;
        pm3r_plant_realtime_start(&rt);
        if (!broadcast()) return 1;
        const double period = static_cast<double>(o.cycle_us) * 1e-6;
        double due = now_s() + period;
        while (!done(target)) {
            // Woken by the period alone: a torque counts at the period's end whenever it came
            // and every period broadcasts (a query's answer too), so a wake-up per frame (three
            // a cycle) would buy nothing; in a guest the three drives share the plant's CPU.
            wait(due, false);
            bool queried = false;
            if (!drain(&queried, [&](const pm3r_plant_msg *m, int *reason) {
                    return pm3r_plant_realtime_offer(&rt, m, cycle(), reason);
                }))
                return 1;
            if (now_s() < due) continue;
            if (g_usr1 != 0) {
                // --fault ...@usr1: due at the next cycle boundary (the core latches it there)
                g_usr1 = 0;
                for (const auto &f : o.faults)
                    if (f.on_signal)
                        (f.kind == pm3r::plant::Fault::Jam ? plant.jam_cycle : plant.frozen_cycle)[f.node - 1] =
                            plant.cycles;
            }
            int missing[3];
            pm3r_plant_realtime_take(&rt, missing);
            // --brake: while a drive's torque is not active (its servo off: before ENABLE,
            // after DISABLE), the machine is held, its state and time frozen, as a
            // lockstep plant waits for the drives' torques; the encoders go out every period.
            if (!o.brake || (rt.active[0] && rt.active[1] && rt.active[2])) {
                for (int i = 0; i < 3; ++i) c.missing[i] += static_cast<uint64_t>(missing[i]);
                if (!advance(rt.tau, rt.active, rt.hold)) return 1;
            } else {
                ++c.braked;
                if (!broadcast()) return 1;
            }
            due += period;
            const double now = now_s();
            if (now > due) {  // finished after the next period began: count it, restart the clock
                ++c.overruns;
                due = now + period;
            }
        }
        *stop = g_stop != 0 ? "signal" : "duration";
        return 0;
    }
};

}  // namespace

int main(int argc, char **argv) {
    Options o;
    try {
        o = pm3r::plant::parse_options(argc, argv);
    } catch (const pm3r::plant::UsageError &e) {
        std::fprintf(stderr, "pm3r-plant: %s\n(pm3r-plant --help for the options)\n", e.what());
        return 2;
    }
    if (o.help) {
        std::fputs(pm3r::plant::usage().c_str(), stdout);
        return 0;
    }
    pm3r_ref_params params;
    char err[1024];
    if (pm3r_ref_params_load(o.params.c_str(), &params, err, sizeof err) != 0) {
        std::fprintf(stderr, "pm3r-plant: %s\n", err);
        return 2;
    }
    const pm3r_plant_config config = pm3r::plant::make_config(params, o);
    static pm3r_plant plant;
    if (pm3r_plant_init(&plant, &params, &config, err, sizeof err) != 0) {
        std::fprintf(stderr, "pm3r-plant: %s\n", err);
        return 2;
    }
    int32_t count[3];
    if (pm3r_plant_encoder(&plant, count, err, sizeof err) != 0) {
        std::fprintf(stderr, "pm3r-plant: start state: %s\n", err);
        return 2;
    }
    // The log is opened before the bus, so that a bad path is refused as bad input before
    // anything runs, but truncated only once the bus is open: a run that cannot start leaves an
    // existing file as it was (and no new one).
    int log_fd = -1;
    bool log_existed = false;
    if (!o.log.empty()) {
        log_existed = access(o.log.c_str(), F_OK) == 0;
        log_fd = open(o.log.c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0644);
        if (log_fd < 0) {
            std::fprintf(stderr, "pm3r-plant: %s: cannot be written: %s\n", o.log.c_str(), std::strerror(errno));
            return 2;
        }
    }
    std::string why;
    const int fd = open_bus(o.channel, &why);
    if (fd < 0) {
        std::fprintf(stderr, "pm3r-plant: %s\n", why.c_str());
        if (log_fd >= 0) {
            close(log_fd);
            if (!log_existed) unlink(o.log.c_str());
        }
        return 1;
    }
    std::FILE *log = nullptr;
    if (log_fd >= 0) {
        log = ftruncate(log_fd, 0) == 0 ? fdopen(log_fd, "w") : nullptr;
        if (log == nullptr) {
            std::fprintf(stderr, "pm3r-plant: %s: cannot be written: %s\n", o.log.c_str(), std::strerror(errno));
            close(log_fd);
            close(fd);
            return 2;
        }
        std::setvbuf(log, nullptr, _IOFBF, 1 << 20);
        std::fputs(pm3r::plant::kLogHeader, log);
    }
    Run run{o, plant, Counters{}, fd, RxQueue{}, log, "", std::strlen(pm3r::plant::kLogHeader)};
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = 0;  // no SA_RESTART: a signal ends the wait at once
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
    struct sigaction su {};
    su.sa_handler = on_usr1;
    sigemptyset(&su.sa_mask);
    su.sa_flags = SA_RESTART;  // the wait goes on; the fault is taken at the period's end
    sigaction(SIGUSR1, &su, nullptr);

    const uint64_t target = o.duration > 0.0
                                ? static_cast<uint64_t>(std::ceil(o.duration / config.cycle_s - 1e-9))
                                : UINT64_MAX;
    std::string stop = "error";
    int status = o.realtime ? run.realtime(target, &stop) : run.lockstep(target, &stop);
    if (status == 1) std::fprintf(stderr, "pm3r-plant: %s\n", run.error.c_str());
    if (run.log != nullptr && std::fclose(run.log) != 0) {
        std::fprintf(stderr, "pm3r-plant: %s: write failed\n", o.log.c_str());
        if (status == 0) status = 1;
    }
    close(fd);
    std::printf("%s\n", pm3r::plant::summary_json(run.c, plant, stop).c_str());
    std::fflush(stdout);
    return status;
}
