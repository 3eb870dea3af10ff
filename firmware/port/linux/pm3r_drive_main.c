/* pm3r_drive_main.c: pm3r-drive, one pm3r axis drive as a Linux program on SocketCAN.
 * Usage: see usage() below, or pm3r-drive --help. Exit status: 0 after SIGINT or SIGTERM,
 * 1 on an error (named on stderr), 64 on a usage error. */
#define _GNU_SOURCE
#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_linux_params.h"
#include "pm3r_linux_store.h"
#include "pm3r_port_linux.h"

enum { EXIT_USAGE = 64 };

/* Set by SIGINT and SIGTERM; the loops end at the next wake-up. */
static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

/* The numeric options, the one table their parsing, their messages and --help read. Each is
 * checked while the command line is read, before anything is opened; the bounds are what the
 * drive can take (pm3r_drive.h's config rules: the cycle, the watchdog's 10 s, the heartbeat's
 * 60 s, the lead, the group stop's periods, the servo's cpr; the closed loop's gains at the
 * fastest cycle), and the rules between options (rule) are checked once all are read. */
typedef enum {
    OPT_NODE, OPT_CYCLE_RATE, OPT_WATCHDOG_MS, OPT_LEAD_MS, OPT_HEARTBEAT_MS, OPT_PEER_PERIODS,
    OPT_ENCODER_CPR, OPT_KP, OPT_FV, OPT_FI, OPT_FOLLOWING_ERROR_MAX, OPT_PLANT_TIMEOUT_MS,
    OPT_ENCODER_HOLD, OPT_COUNT
} numeric_id;

typedef struct numeric_option {
    const char *name, *metavar;
    double lo, hi;
    int integer, open_lo; /* a whole number; lo itself excluded */
    const char *symbol;   /* reals: the value's name in the bound, "0 < KP <= ..." */
    const char *unit;
    const char *rule;     /* a bound that depends on other options, or NULL */
    const char *help;
} numeric_option;

#define FV_MAX 25000.0 /* Hz: the fastest cycle (100 kHz) / 4 */
static const numeric_option kNumeric[OPT_COUNT] = {
    [OPT_NODE] = {"--node", "N", PM3R_DRIVE_NODE_MIN, PM3R_DRIVE_NODE_MAX, 1, 0, NULL, "", NULL,
                  "node number: drives chain N, frames at base + N"},
    [OPT_CYCLE_RATE] = {"--cycle-rate", "HZ", 100.0, 100000.0, 1, 0, NULL, "Hz", "dividing 1e6",
                        "control cycles per second (default 10000; 1e6/HZ whole us)"},
    [OPT_WATCHDOG_MS] = {"--watchdog-ms", "MS", 1.0, 10000.0, 1, 0, NULL, "ms",
                         "at least two cycles",
                         "fault after MS without a valid setpoint (default 5)"},
    [OPT_LEAD_MS] = {"--lead-ms", "MS", 0.0, PM3R_DRIVE_LEAD_MAX_US / 1000u, 1, 0, NULL, "ms",
                     "a whole number of cycles",
                     "real time: the host streams MS ahead of the drive clock; the first\n"
                     "                    setpoint sets the clock to its time less MS (default 0).\n"
                     "                    SET_MODE sets both too"},
    [OPT_HEARTBEAT_MS] = {"--heartbeat-ms", "MS", 1.0, 60000.0, 1, 0, NULL, "ms", NULL,
                          "heartbeat period of drive time (default 100)"},
    [OPT_PEER_PERIODS] = {"--peer-timeout-periods", "N", 0.0, PM3R_DRIVE_PEER_PERIODS_MAX, 1, 0, NULL,
                          "setpoint periods", NULL,
                          "group stop: FAULT (PEER) when a peer drive faults, or\n"
                          "                    sends no status for N setpoint periods of the stream while\n"
                          "                    streaming (or, real time, no heartbeat for 10 heartbeat periods);\n"
                          "                    ENABLE is refused until both peers have been heard. Default 3;\n"
                          "                    0: no peers watched (a drive alone on its bus)"},
    [OPT_ENCODER_CPR] = {"--encoder-cpr", "N", PM3R_SERVO_CPR_MIN, PM3R_SERVO_CPR_MAX, 1, 0, NULL, "counts",
                         NULL, "encoder counts per revolution (default 1048576)"},
    [OPT_KP] = {"--kp", "1/S", 0.0, 3.141592653589793 * FV_MAX, 0, 1, "KP", "1/s", "and KP <= pi FV",
                "position loop gain (default 50)"},
    [OPT_FV] = {"--fv", "HZ", 0.0, FV_MAX, 0, 1, "FV", "Hz", "and FV <= cycle rate / 4",
                "velocity loop crossover (default 100)"},
    [OPT_FI] = {"--fi", "HZ", 0.0, FV_MAX / 2.0, 0, 0, "FI", "Hz", "and FI <= FV / 2",
                "integral corner (default 20)"},
    [OPT_FOLLOWING_ERROR_MAX] = {"--following-error-max", "RAD", 0.0, 256.0, 0, 1, "RAD", "rad", NULL,
                                 "fault FOLLOWING_ERROR above it (default 1)"},
    [OPT_PLANT_TIMEOUT_MS] = {"--plant-timeout-ms", "MS", 1.0, 60000.0, 1, 0, NULL, "ms", NULL,
                              "lockstep: how long a cycle waits for the plant's encoder\n"
                              "                    frame before the drive faults ENCODER (default 1000;\n"
                              "                    real time: until the next cycle is due)"},
    [OPT_ENCODER_HOLD] = {"--encoder-hold-cycles", "N", 0.0, PM3R_DRIVE_ENCODER_HOLD_MAX, 1, 0, NULL, "cycles",
                          NULL,
                          "closed loop: ENABLED cycles in a row that may find no new\n"
                          "                    encoder frame and run on the count predicted from the last\n"
                          "                    speed (counted) before ENCODER (default 0: the first faults)"},
};

/* The bound as messages and --help give it: "256..16777216 counts", "0 < KP <= 78539.8 1/s
 * (and KP <= pi FV)". */
static void bound_text(const numeric_option *o, char *buf, size_t n)
{
    const char *sp = o->unit[0] != '\0' ? " " : "";
    const char *r0 = o->rule != NULL ? " (" : "", *r = o->rule != NULL ? o->rule : "", *r1 = o->rule != NULL ? ")" : "";
    if (o->integer) {
        (void)snprintf(buf, n, "%.0f..%.0f%s%s%s%s%s", o->lo, o->hi, sp, o->unit, r0, r, r1);
    } else {
        (void)snprintf(buf, n, "%g %s %s <= %g%s%s%s%s%s", o->lo, o->open_lo ? "<" : "<=", o->symbol, o->hi, sp,
                       o->unit, r0, r, r1);
    }
}

static void usage(FILE *out)
{
    fputs("usage: pm3r-drive --channel IF --node N [--variant f32|q31] [--lockstep|--realtime]\n"
          "                  [--params FILE] [--param-store FILE] [--cycle-rate HZ] [--watchdog-ms MS]\n"
          "                  [--lead-ms MS]\n"
          "                  [--heartbeat-ms MS] [--output-mode feedforward|position] [--no-timing]\n"
          "                  [--peer-timeout-periods N]\n"
          "                  [--closed-loop [--plant-channel IF] [--encoder-cpr N] [--kp 1/S]\n"
          "                   [--fv HZ] [--fi HZ] [--ff on|off|torque|friction]\n"
          "                   [--following-error-max RAD] [--plant-timeout-ms MS]\n"
          "                   [--encoder-hold-cycles N]]\n"
          "\n"
          "One axis drive of the pm3r rotary table on a SocketCAN interface (CAN FD, MTU 72).\n"
          "It speaks the protocol of firmware/protocol/pm3r.dbc as node N: takes the Setpoint\n"
          "stream and Command_N, answers with Status_N, Decomp_N, Heartbeat_N and Fault_N.\n"
          "\n"
          "  --channel IF      the CAN interface, e.g. vcan0\n"
          "  --variant V       core: f32 (float, default) or q31 (fixed point)\n"
          "  --lockstep        (default) time advances with the setpoints' time stamps: each\n"
          "                    setpoint runs the cycles up to its time and is answered by the\n"
          "                    status at exactly that time; deterministic\n"
          "  --realtime        a timerfd runs one control cycle per cycle period\n"
          "  --params FILE     machine parameters (the reference's JSON); default: the built-in\n"
          "                    host/params/default.json. A file identical to a built-in machine\n"
          "                    uses that table; any other is read by the parameter library\n"
          "  --param-store FILE where the parameter set pushed over the bus is kept (written\n"
          "                    atomically); if FILE exists at start, its set replaces --params\n"
          "                    (a corrupt FILE is reported and --params kept)\n"
          "  --output-mode M   feedforward (default: angle, speed and torque) or position\n"
          "                    (torque feedforward 0)\n"
          "  --no-timing       report compute_ns 0, so that two lockstep runs of the same input\n"
          "                    give byte-identical frames\n"
          "  --closed-loop     run the servo loops in the drive on the plant bus's encoder and\n"
          "                    send the motor torque there (docs/servo.md); default: open loop\n"
          "  --plant-channel IF the plant bus (firmware/protocol/pm3r_plant.dbc), default vcan1\n"
          "  --ff F            feedforward at start: on (torque and friction, default), off\n"
          "                    (speed feedforward only), torque, friction; SET_FF changes it\n"
          "  --help            this text\n"
          "\n"
          "Numeric options, each checked against its bound before anything starts (the rules in\n"
          "parentheses once every option is read; the closed loop's with --closed-loop):\n",
          out);
    for (int k = 0; k < OPT_COUNT; ++k) {
        char bound[160];
        bound_text(&kNumeric[k], bound, sizeof bound);
        fprintf(out, "  %s %s\n                    %s\n                    bound: %s\n", kNumeric[k].name,
                kNumeric[k].metavar, kNumeric[k].help, bound);
    }
}

/* The value of option opt as one of two words: 0 for w0, 1 for w1, or -1 after saying what
 * was expected. */
static int choice2(const char *opt, const char *v, const char *w0, const char *w1)
{
    if (strcmp(v, w0) == 0) {
        return 0;
    }
    if (strcmp(v, w1) == 0) {
        return 1;
    }
    fprintf(stderr, "pm3r-drive: %s %s: expected %s or %s\n", opt, v, w0, w1);
    return -1;
}

static int parse_u32(const char *text, uint32_t lo, uint32_t hi, uint32_t *out)
{
    char *end = NULL;
    errno = 0;
    const unsigned long long v = strtoull(text, &end, 10);
    if (errno != 0 || end == text || *end != '\0' || text[0] == '-' || v < lo || v > hi) {
        return -1;
    }
    *out = (uint32_t)v;
    return 0;
}

/* A finite double in [lo, hi] (lo itself excluded when open_lo). */
static int parse_double(const char *text, double lo, double hi, int open_lo, double *out)
{
    char *end = NULL;
    errno = 0;
    const double v = strtod(text, &end);
    if (errno != 0 || end == text || *end != '\0' || !(v >= lo && v <= hi) || (open_lo && v == lo)) {
        return -1;
    }
    *out = v;
    return 0;
}

/* kNumeric's index of an option, or -1. */
static int numeric_of(const char *name)
{
    for (int k = 0; k < OPT_COUNT; ++k) {
        if (strcmp(name, kNumeric[k].name) == 0) {
            return k;
        }
    }
    return -1;
}

/* The options that take their value as it stands (a name: a CAN interface, a file). */
enum { TEXT_COUNT = 4 };
static const char *const kText[TEXT_COUNT] = {"--channel", "--params", "--param-store", "--plant-channel"};

/* kText's index of an option, or -1. */
static int text_of(const char *name)
{
    for (int k = 0; k < TEXT_COUNT; ++k) {
        if (strcmp(name, kText[k]) == 0) {
            return k;
        }
    }
    return -1;
}

/* A checked value (n for the whole numbers, x for the reals) into its setting. */
static void set_numeric(numeric_id k, uint32_t n, double x, pm3r_drive_config *config, uint32_t *node,
                        uint32_t *plant_timeout_ms)
{
    switch (k) {
    case OPT_NODE: *node = n; break;
    case OPT_CYCLE_RATE: config->cycle_period_us = 1000000u / n; break;
    case OPT_WATCHDOG_MS: config->watchdog_us = n * 1000u; break;
    case OPT_LEAD_MS: config->lead_us = n * 1000u; break;
    case OPT_HEARTBEAT_MS: config->heartbeat_period_us = n * 1000u; break;
    case OPT_PEER_PERIODS: config->peer_timeout_periods = (uint8_t)n; break;
    case OPT_ENCODER_CPR: config->encoder_cpr = n; break;
    case OPT_KP: config->kp = x; break;
    case OPT_FV: config->fv = x; break;
    case OPT_FI: config->fi = x; break;
    case OPT_FOLLOWING_ERROR_MAX: config->following_error_max = x; break;
    case OPT_PLANT_TIMEOUT_MS: *plant_timeout_ms = n; break;
    case OPT_ENCODER_HOLD: config->encoder_hold_cycles = (uint16_t)n; break;
    case OPT_COUNT: break;
    }
}

static void print_counters(const pm3r_drive *d)
{
    const pm3r_drive_counters *c = &d->cnt;
    fprintf(stderr,
            "pm3r-drive: node %u stopping in state %d (fault %d): setpoints %u, bad length %u, "
            "bad range %u, refused %u, unknown id %u, seq gaps %u, underruns %u, tx errors %u\n",
            (unsigned)d->config.node, (int)d->state, (int)d->fault, c->setpoints, c->bad_length,
            c->bad_range, c->refused, c->unknown_id, c->seq_gap, c->underrun, c->tx_error);
}

/* An interface set down (ENETDOWN on the socket) is not the end of the drive: the socket stays
 * bound and frames flow again once the interface is up; meanwhile the watchdog (real time) or
 * the hole in the stream (lockstep) decides, as for any silent bus. Reading SO_ERROR clears
 * the socket's error, so poll blocks again. Any other error (the interface deleted: ENODEV)
 * ends the program. Says so on stderr once per down. */
static int socket_down_only(int fd)
{
    int err = 0;
    socklen_t len = sizeof err;
    if (getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len) != 0 || err != ENETDOWN) {
        return 0;
    }
    fprintf(stderr, "pm3r-drive: the CAN interface is down; waiting for it\n");
    return 1;
}

static int run_lockstep(pm3r_drive *d, int fd)
{
    while (!stop_requested) {
        struct pollfd p = {.fd = fd, .events = POLLIN, .revents = 0};
        const int n = poll(&p, 1, -1);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            fprintf(stderr, "pm3r-drive: poll: %s\n", strerror(errno));
            return 1;
        }
        if ((p.revents & (POLLHUP | POLLNVAL)) != 0 ||
            ((p.revents & POLLERR) != 0 && !socket_down_only(fd))) {
            fprintf(stderr, "pm3r-drive: the CAN socket failed (interface gone?)\n");
            return 1;
        }
        int rc;
        while ((rc = pm3r_drive_poll(d)) > 0) {
            (void)pm3r_param_work(d); /* a parameter write or set, outside the cycle */
        }
        if (rc < 0 && rc != PM3R_PORT_ERR_DOWN) {
            fprintf(stderr, "pm3r-drive: receive error (%d)\n", rc);
            return 1;
        }
    }
    return 0;
}

/* Real time: frames up to the horizon (the next cycle's time) handed to the drive; the port
 * keeps a later one for after that cycle. Bounded: POLL_ROUNDS * PM3R_DRIVE_POLL_MAX frames. */
enum { POLL_ROUNDS = 8, SYNC_CYCLES = 256 };
static int take_frames(pm3r_drive *d, pm3r_linux_can *can, int64_t horizon_ns)
{
    can->horizon_ns = horizon_ns;
    for (int r = 0; r < POLL_ROUNDS; ++r) {
        const int rc = pm3r_drive_poll(d);
        if (rc < 0) {
            return rc;
        }
        if (rc < (int)PM3R_DRIVE_POLL_MAX) {
            break;
        }
    }
    return 0;
}

static int run_realtime(pm3r_drive *d, pm3r_linux_can *can)
{
    const int tfd = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC);
    if (tfd < 0) {
        fprintf(stderr, "pm3r-drive: timerfd_create: %s\n", strerror(errno));
        return 1;
    }
    /* An absolute grid: cycle k runs at first + k periods of CLOCK_MONOTONIC (timerfd keeps
     * the grid when expiries are read late), the times frames are ordered against. The grid
     * is whole periods of CLOCK_MONOTONIC, so that drives of one cycle on one machine expire
     * together: in a User-mode Linux guest one timer interrupt (a host signal) then wakes all
     * three instead of three a cycle. */
    const int64_t period_ns = (int64_t)d->config.cycle_period_us * 1000;
    int64_t next_ns = (pm3r_linux_mono_ns() / period_ns + 1) * period_ns;
    struct itimerspec its = {.it_interval = {0, (long)period_ns},
                             .it_value = {(time_t)(next_ns / 1000000000), (long)(next_ns % 1000000000)}};
    if (timerfd_settime(tfd, TFD_TIMER_ABSTIME, &its, NULL) != 0) {
        fprintf(stderr, "pm3r-drive: timerfd_settime: %s\n", strerror(errno));
        (void)close(tfd);
        return 1;
    }
    uint64_t late_cycles = 0u;
    int status = 0;
    uint32_t since_sync = 0u;
    while (!stop_requested) {
        /* The timer alone wakes the loop, in one blocking read: each cycle first takes the
         * frames that came before its time (take_frames), so a frame waits at most one cycle,
         * as it would for the cycle that uses it, and a drive does one wake-up a cycle however
         * busy the bus (a guest's one CPU carries three drives, and each system call costs
         * tens of us there). The socket's errors come with its reads: ENETDOWN (the interface
         * set down) waits for it, anything else (deleted: ENODEV) ends the program. */
        uint64_t expirations = 0u;
        const ssize_t got = read(tfd, &expirations, sizeof expirations);
        if (got != (ssize_t)sizeof expirations) {
            if (got < 0 && errno == EINTR) {
                continue;
            }
            fprintf(stderr, "pm3r-drive: timerfd read: %s\n", got < 0 ? strerror(errno) : "short");
            status = 1;
            break;
        }
        pm3r_linux_can_woke(can);
        /* The wall clock's offset moves only when it is stepped or slewed: taken anew every
         * SYNC_CYCLES wake-ups (two clock reads fewer a cycle). */
        if (since_sync == 0u) {
            pm3r_linux_can_sync_clock(can);
        }
        since_sync = (since_sync + 1u) % SYNC_CYCLES;
        /* Every expiry is one cycle of drive time: cycles missed while the process was not
         * scheduled are run now, so that the drive clock keeps wall-clock time, each after
         * the frames that came before its time. */
        if (expirations > 0u) {
            late_cycles += expirations - 1u;
        }
        int rc = 0;
        for (uint64_t k = 0; k < expirations && rc == 0; ++k) {
            rc = take_frames(d, can, next_ns);
            (void)pm3r_drive_tick(d);
            next_ns += period_ns;
        }
        if (rc == PM3R_PORT_ERR_DOWN) {
            fprintf(stderr, "pm3r-drive: the CAN interface is down; waiting for it\n");
        } else if (rc < 0) {
            fprintf(stderr, "pm3r-drive: receive error (%d: the CAN socket failed, interface gone?)\n", rc);
            status = 1;
            break;
        }
        (void)pm3r_param_work(d); /* a parameter write or set, between cycles */
    }
    (void)close(tfd);
    if (late_cycles > 0u) {
        fprintf(stderr, "pm3r-drive: %llu cycles ran late (timer expiries that queued up)\n",
                (unsigned long long)late_cycles);
    }
    fprintf(stderr, "pm3r-drive: %llu frames with the kernel's receive time, %llu without\n",
            (unsigned long long)can->rx_stamped, (unsigned long long)can->rx_unstamped);
    return status;
}

int main(int argc, char **argv)
{
    const char *channel = NULL;
    const char *params_path = NULL;
    const char *store_path = NULL;
    int store_loaded = 0;
    uint32_t node = 0u;
    pm3r_drive_config config;
    pm3r_drive_config_default(&config);
    /* A peer's heartbeat counts at its kernel receive time (real time: frames and catch-up
     * cycles in the order of their times, run_realtime), so this drive's own stalls do not
     * make a peer silent; a peer's stall does, for as long as it lasts. Hosts stall processes
     * for hundreds of ms (a VM, a program starting beside), so in IDLE allow 10 heartbeat
     * periods (1 s at the default), not the 3 of a drive on a real-time kernel. */
    config.peer_heartbeat_periods = 10u;
    int timing = 1;
    const char *plant_channel = "vcan1";
    uint32_t plant_timeout_ms = 1000u;

    /* The options whose value is taken as it stands, in kText's order. */
    const char **const text[TEXT_COUNT] = {&channel, &params_path, &store_path, &plant_channel};
    int t;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            return 0;
        } else if (strcmp(a, "--lockstep") == 0) {
            config.timing = PM3R_DRIVE_LOCKSTEP;
        } else if (strcmp(a, "--realtime") == 0) {
            config.timing = PM3R_DRIVE_REALTIME;
        } else if (strcmp(a, "--no-timing") == 0) {
            timing = 0;
        } else if (strcmp(a, "--closed-loop") == 0) {
            config.closed_loop = 1u;
        } else if (v == NULL) {
            fprintf(stderr, "pm3r-drive: %s: unknown option or missing value (see --help)\n", a);
            return EXIT_USAGE;
        } else {
            ++i;
            const int k = numeric_of(a);
            if (k >= 0) {
                const numeric_option *o = &kNumeric[k];
                uint32_t n = 0u;
                double x = 0.0;
                const int bad = o->integer ? parse_u32(v, (uint32_t)o->lo, (uint32_t)o->hi, &n) != 0
                                           : parse_double(v, o->lo, o->hi, o->open_lo, &x) != 0;
                if (bad || (k == OPT_CYCLE_RATE && 1000000u % n != 0u)) {
                    char bound[160];
                    bound_text(o, bound, sizeof bound);
                    fprintf(stderr, "pm3r-drive: %s %s: expected %s\n", a, v, bound);
                    return EXIT_USAGE;
                }
                set_numeric((numeric_id)k, n, x, &config, &node, &plant_timeout_ms);
            } else if ((t = text_of(a)) >= 0) {
                *text[t] = v;
            } else if (strcmp(a, "--variant") == 0) {
                const int c = choice2(a, v, "f32", "q31");
                if (c < 0) {
                    return EXIT_USAGE;
                }
                config.variant = c ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32;
            } else if (strcmp(a, "--output-mode") == 0) {
                const int c = choice2(a, v, "feedforward", "position");
                if (c < 0) {
                    return EXIT_USAGE;
                }
                config.output_mode = c ? PM3R_DRIVE_MODE_POSITION : PM3R_DRIVE_MODE_FEEDFORWARD;
            } else if (strcmp(a, "--ff") == 0) {
                const int on = strcmp(v, "on") == 0, off = strcmp(v, "off") == 0;
                const int torque = strcmp(v, "torque") == 0, friction = strcmp(v, "friction") == 0;
                if (!on && !off && !torque && !friction) {
                    fprintf(stderr, "pm3r-drive: --ff %s: expected on, off, torque or friction\n", v);
                    return EXIT_USAGE;
                }
                config.ff_torque = (uint8_t)(on || torque);
                config.ff_friction = (uint8_t)(on || friction);
            } else {
                fprintf(stderr, "pm3r-drive: %s: unknown option (see --help)\n", a);
                return EXIT_USAGE;
            }
        }
    }
    if (channel == NULL || node == 0u) {
        fprintf(stderr, "pm3r-drive: --channel and --node are required (see --help)\n");
        return EXIT_USAGE;
    }
    config.node = (uint8_t)node;
    if (config.lead_us % config.cycle_period_us != 0u || config.watchdog_us < 2u * config.cycle_period_us) {
        fprintf(stderr, "pm3r-drive: --lead-ms must be a whole number and --watchdog-ms at least two of "
                        "the %u us cycles (--cycle-rate)\n", (unsigned)config.cycle_period_us);
        return EXIT_USAGE;
    }
    if (config.closed_loop) {
        /* The bounds that depend on each other or on the cycle (pm3r_drive_init checks them
         * too, without saying which). */
        const double rate = 1e6 / (double)config.cycle_period_us;
        if (config.fv > 0.25 * rate) {
            fprintf(stderr, "pm3r-drive: --fv %g: above the cycle rate / 4 (%g Hz)\n", config.fv, 0.25 * rate);
            return EXIT_USAGE;
        }
        if (config.kp > 3.141592653589793 * config.fv) {
            fprintf(stderr, "pm3r-drive: --kp %g: above pi FV (%g 1/s)\n", config.kp, 3.141592653589793 * config.fv);
            return EXIT_USAGE;
        }
        if (config.fi > 0.5 * config.fv) {
            fprintf(stderr, "pm3r-drive: --fi %g: above FV / 2 (%g Hz)\n", config.fi, 0.5 * config.fv);
            return EXIT_USAGE;
        }
        if (config.cycle_period_us % 2u != 0u) {
            fprintf(stderr, "pm3r-drive: --closed-loop needs an even cycle period in us (--cycle-rate)\n");
            return EXIT_USAGE;
        }
    }

    /* The machine: the built-in default, or --params. */
    pm3r_machine machine;
    const pm3r_machine_entry *entry = pm3r_machine_by_name("default");
    char err[512];
    if (entry == NULL) {
        fprintf(stderr, "pm3r-drive: no built-in machine 'default' (host/params/default.json)\n");
        return 1;
    }
    if (params_path != NULL) {
        if (pm3r_linux_load_machine(params_path, &machine, &entry, err, sizeof err) != 0) {
            fprintf(stderr, "pm3r-drive: %s\n", err);
            return 1;
        }
    } else {
        machine = entry->machine;
    }
    if (store_path != NULL) {
        /* A stored set replaces the machine above and the servo gains of the command line
         * (both are the set); a corrupt one is reported and the drive keeps those (a push
         * writes a good set over it). */
        uint32_t id = 0u;
        const int loaded = pm3r_linux_store_load(store_path, &machine, &config, &id, err, sizeof err);
        if (loaded < 0) {
            fprintf(stderr, "pm3r-drive: --param-store %s; keeping the machine of %s\n", err,
                    params_path != NULL ? params_path : entry->source);
        } else if (loaded > 0) {
            fprintf(stderr, "pm3r-drive: parameter set 0x%08x from %s\n", (unsigned)id, store_path);
            params_path = store_path;
            entry = NULL;
            store_loaded = 1;
        }
        pm3r_linux_store_use(store_path);
    }

    static pm3r_drive drive;
    static pm3r_linux_can can = {.fd = -1, .timing = 1, .plant_fd = -1};
    can.timing = timing;
    pm3r_port port;
    pm3r_linux_port(&can, &port);
    if (store_path != NULL) {
        port.store.write = pm3r_linux_store_write;
    }
    const int rc = pm3r_drive_init(&drive, &config, &machine, &port);
    if (rc == PM3R_DRIVE_ERR_VARIANT) {
        fprintf(stderr, "pm3r-drive: --variant %s: not built into this program (the %s core's sources "
                        "were missing when it was built: firmware/src/core/*_%s.c)\n",
                config.variant == PM3R_DRIVE_Q31 ? "q31" : "f32",
                config.variant == PM3R_DRIVE_Q31 ? "fixed-point" : "float",
                config.variant == PM3R_DRIVE_Q31 ? "q31" : "f32");
        return 1;
    }
    if (rc != PM3R_DRIVE_OK) {
        fprintf(stderr, "pm3r-drive: %s: %s\n", params_path != NULL ? params_path : entry->source,
                pm3r_drive_err_str(rc));
        return 1;
    }
    if (pm3r_linux_can_open(&can, channel, err, sizeof err) != 0) {
        fprintf(stderr, "pm3r-drive: %s\n", err);
        return 1;
    }
    if (config.closed_loop) {
        /* Lockstep: the plant answers each cycle's torques; --plant-timeout-ms (1 s) without an
         * answer is a lost encoder. Real time: the count must come within the cycle. */
        const uint32_t wait_us =
            config.timing == PM3R_DRIVE_LOCKSTEP ? plant_timeout_ms * 1000u : config.cycle_period_us;
        if (pm3r_linux_plant_open(&can, plant_channel, config.node, wait_us, err, sizeof err) != 0) {
            fprintf(stderr, "pm3r-drive: --plant-channel: %s\n", err);
            pm3r_linux_can_close(&can);
            return 1;
        }
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    (void)sigaction(SIGINT, &sa, NULL);
    (void)sigaction(SIGTERM, &sa, NULL);

    fprintf(stderr,
            "pm3r-drive: node %u on %s, %s core, %s, cycle %u us, watchdog %u us, lead %u us, group stop after %u "
            "periods, machine %s (%s)\n",
            (unsigned)config.node, channel, config.variant == PM3R_DRIVE_Q31 ? "q31" : "f32",
            config.timing == PM3R_DRIVE_LOCKSTEP ? "lockstep" : "real time",
            (unsigned)config.cycle_period_us, (unsigned)config.watchdog_us, (unsigned)config.lead_us,
            (unsigned)config.peer_timeout_periods,
            params_path != NULL ? params_path : entry->source,
            entry != NULL ? "built-in table" : store_loaded ? "stored parameter set" : "read by libpm3r_params");
    if (config.closed_loop) {
        fprintf(stderr,
                "pm3r-drive: closed loop on %s: %u counts/rev, Kp %g 1/s, fv %g Hz, fi %g Hz, "
                "J %.4g kg*m^2, ff torque %s friction %s\n",
                plant_channel, (unsigned)config.encoder_cpr, config.kp, config.fv, config.fi,
                pm3r_machine_axis_inertia(&machine, (unsigned)config.node - 1u),
                config.ff_torque ? "on" : "off", config.ff_friction ? "on" : "off");
    }
    (void)pm3r_drive_start(&drive);
    const int status = config.timing == PM3R_DRIVE_LOCKSTEP ? run_lockstep(&drive, can.fd)
                                                            : run_realtime(&drive, &can);
    print_counters(&drive);
    if (config.closed_loop) {
        fprintf(stderr,
                "pm3r-drive: plant bus: %llu encoder frames, %llu timeouts, %llu torques, %llu errors, "
                "%llu plant restarts\n",
                (unsigned long long)can.encoder_frames, (unsigned long long)can.encoder_timeouts,
                (unsigned long long)can.torque_writes, (unsigned long long)can.plant_errors,
                (unsigned long long)can.plant_restarts);
        fprintf(stderr, "pm3r-drive: encoder held %u cycles on a predicted count (longest run %u, allowed %u)\n",
                (unsigned)drive.encoder_held, (unsigned)drive.held_longest,
                (unsigned)drive.config.encoder_hold_cycles);
    }
    pm3r_linux_can_close(&can);
    return status;
}
