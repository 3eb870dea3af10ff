/* closed_loop_sim.c: the closed loop of `pm3r-hil run --closed-loop` without CAN, for `make
 * bench`'s closed-loop goals at the drives' 10 kHz control cycle (the VM's TCG carries about
 * 1,700 CAN frames a second, and a 10 kHz lockstep loop is 40,000 plant frames per second of
 * trajectory). The bus is not what is measured here, the loop is: the same drive application
 * (pm3r_drive.h, its servo loops and cores, built as for pm3r-drive) and the same plant core
 * (pm3r_plant.h: RK4 on the reference's forward dynamics, torque limit, encoders) as the HIL
 * run, with a port whose encoder_read and torque_write call the plant directly.
 *
 *   closed_loop_sim --params FILE [--plant-params FILE] [--trajectory NAME] [--rate HZ]
 *                   [--duration S] [--cycle-rate HZ] [--substeps N] [--ff on|off] [--kp K]
 *                   [--variant f32|q31] [--settle S] [--series FILE] [--servo-log FILE]
 *
 * Three drives (nodes 1..3, lockstep, closed loop) each run in a thread of their own, as three
 * drive processes do: each takes the whole setpoint stream (the trajectory sampled at --rate,
 * packed as the bridge packs it), the frames it would put on the bus are decoded here. The
 * lockstep is the plant's: a drive's encoder_read for cycle k waits until the plant has
 * integrated cycle k - 1, which it does once the three torques of that cycle are in (the last
 * torque_write of a cycle steps it). Before the stream: ENABLE and SET_FF (--ff on: torque
 * and friction feedforward; off: neither, the velocity feedforward stays), as command frames.
 * The plant starts at the trajectory's first sample.
 *
 * Prints one JSON line: the run's settings, "following_error_rad" {"rms": [3], "max": [3]}
 * (each drive's Servo_N following error at every setpoint it answered in ENABLED), the same
 * from --settle S on (default 0.1 s: after the loops' start on a machine already moving at the
 * trajectory's speed) as "following_error_settled_rad",
 * "platform_error_rad" {"rms", "max"} (angle of R_cmd^T R_true, R_true the plant's orientation
 * at the start of the cycle at each setpoint's time), cycles, faults, wall seconds.
 * --series FILE: per setpoint t, the three following errors and the platform error (CSV).
 * --servo-log FILE: per setpoint t, each drive's Servo_N theta_meas, tau_mean and tau_motor, the
 * CSV `pm3r-hil run --closed-loop` writes as OUT/servo.csv (what pm3r-ident fits from).
 * Exit status: 0 a clean run, 1 a drive faulted or the loop stalled, 2 bad options or input. */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_linux_params.h"
#include "pm3r_port_linux.h"
#include "pm3r_plant.h"
#include "pm3r_ref.h"

enum { NODES = 3, ERR_LEN = 512 };
/* Seconds a drive may wait for the plant's next cycle before the run is called stalled. */
#define STALL_S 10.0
#define PI 3.14159265358979323846

typedef struct sim sim;

typedef struct node_ctx {
    sim *s;
    int node;            /* 1..3 */
    pm3r_drive drive;
    uint64_t reads;      /* encoder counts given to this drive */
    double *fe;          /* rad: following error of setpoint k (Servo_N), NAN if none */
    double (*sv)[3];     /* Servo_N of setpoint k: theta_meas (rad), tau_mean, tau_motor (N*m) */
    uint8_t *enabled;    /* Status_N of setpoint k said ENABLED */
    uint8_t *ff_ok;      /* Servo_N of setpoint k had the feedforward flags asked for */
    int faults;
    int fault_code;
    double fault_t;      /* s, drive time of the first fault */
} node_ctx;

struct sim {
    pthread_mutex_t mu;
    pthread_cond_t cv;
    pm3r_plant plant;
    double tau[NODES];   /* N*m applied this cycle, after the plant's limit */
    int have[NODES];
    uint64_t cycle;      /* cycles the plant has integrated */
    int failed;
    char err[ERR_LEN];
    double (*phi_at)[3]; /* rad: the plant's orientation at the start of each cycle */
    size_t phi_cap;
    node_ctx node[NODES];
    pm3r_can_frame *setpoints;
    size_t n;
    int ff_on;
};

static void fail(sim *s, const char *what)
{
    if (!s->failed) {
        s->failed = 1;
        snprintf(s->err, sizeof s->err, "%s", what);
    }
    pthread_cond_broadcast(&s->cv);
}

/* ---- The port: the plant called directly ---------------------------------------------- */

static int sim_can_send(void *context, const pm3r_can_frame *f)
{
    node_ctx *nc = context;
    const uint32_t node = (uint32_t)nc->node;
    if (f->id == PM3R_DRIVE_ID_SERVO + node) {
        struct pm3r_can_servo_1_t sv;
        if (pm3r_can_servo_1_unpack(&sv, f->data, f->len) == 0 && sv.seq < nc->s->n) {
            nc->fe[sv.seq] = pm3r_can_servo_1_following_error_decode(sv.following_error);
            nc->sv[sv.seq][0] = pm3r_can_servo_1_theta_meas_decode(sv.theta_meas);
            nc->sv[sv.seq][1] = pm3r_can_servo_1_tau_mean_decode(sv.tau_mean);
            nc->sv[sv.seq][2] = pm3r_can_servo_1_tau_motor_decode(sv.tau_motor);
            nc->ff_ok[sv.seq] = (uint8_t)(sv.ff_torque == nc->s->ff_on && sv.ff_friction == nc->s->ff_on);
        }
    } else if (f->id == PM3R_DRIVE_ID_STATUS + node) {
        struct pm3r_can_status_1_t st;
        if (pm3r_can_status_1_unpack(&st, f->data, f->len) == 0 && st.seq < nc->s->n) {
            nc->enabled[st.seq] = (uint8_t)(st.state == PM3R_DRIVE_ENABLED);
        }
    } else if (f->id == PM3R_DRIVE_ID_FAULT + node) {
        struct pm3r_can_fault_1_t ft;
        if (pm3r_can_fault_1_unpack(&ft, f->data, f->len) == 0 && ft.fault != 0u) {
            if (nc->faults++ == 0) {
                nc->fault_code = ft.fault;
                nc->fault_t = (double)ft.time_us * 1e-6;
            }
        }
    }
    return 0;
}

static int sim_can_recv(void *context, pm3r_can_frame *f)
{
    (void)context;
    (void)f;
    return 0;
}

static void deadline_in(struct timespec *ts, double s)
{
    clock_gettime(CLOCK_REALTIME, ts);
    const double whole = floor(s);
    ts->tv_sec += (time_t)whole;
    ts->tv_nsec += (long)((s - whole) * 1e9);
    if (ts->tv_nsec >= 1000000000L) {
        ts->tv_sec += 1;
        ts->tv_nsec -= 1000000000L;
    }
}

/* The count of cycle `reads`: waits (bounded) until the plant has integrated up to it. */
static int sim_encoder_read(void *context, int32_t *count)
{
    node_ctx *nc = context;
    sim *s = nc->s;
    struct timespec until;
    deadline_in(&until, STALL_S);
    pthread_mutex_lock(&s->mu);
    while (!s->failed && s->cycle < nc->reads) {
        if (pthread_cond_timedwait(&s->cv, &s->mu, &until) == ETIMEDOUT) {
            char what[128];
            snprintf(what, sizeof what, "drive %d waited %.0f s for plant cycle %llu", nc->node,
                     STALL_S, (unsigned long long)nc->reads);
            fail(s, what);
        }
    }
    int rc = 0;
    if (!s->failed) {
        int32_t counts[NODES];
        char err[ERR_LEN];
        if (s->cycle != nc->reads) {
            fail(s, "a drive read the encoder twice in one cycle");
        } else if (pm3r_plant_encoder(&s->plant, counts, err, sizeof err) != 0) {
            fail(s, err);
        } else {
            *count = counts[nc->node - 1];
            ++nc->reads;
            rc = 1;
        }
    }
    pthread_mutex_unlock(&s->mu);
    return rc;
}

/* The loops run in the drive: its setpoints go nowhere else, and the plant has no power
 * stage of its own to fail. */
static void sim_servo_write(void *context, const pm3r_servo_cmd *cmd)
{
    (void)context;
    (void)cmd;
}

static int32_t sim_power_fault(void *context)
{
    (void)context;
    return 0;
}

static void sim_torque_write(void *context, int32_t tau_raw, uint8_t flags)
{
    node_ctx *nc = context;
    sim *s = nc->s;
    const int i = nc->node - 1;
    pthread_mutex_lock(&s->mu);
    s->tau[i] = pm3r_plant_limit(&s->plant, nc->node, (double)pm3r_plant_tau_from_port(tau_raw) * PM3R_PLANT_TAU_LSB,
                                 (flags & PM3R_TORQUE_ACTIVE) != 0u, NULL);
    s->have[i] = 1;
    if (s->have[0] && s->have[1] && s->have[2] && !s->failed) {
        if (s->cycle >= s->phi_cap) {
            const size_t cap = s->phi_cap ? 2u * s->phi_cap : 4096u;
            double (*grown)[3] = realloc(s->phi_at, cap * sizeof *grown);
            if (grown == NULL) {
                fail(s, "out of memory");
                pthread_mutex_unlock(&s->mu);
                return;
            }
            s->phi_at = grown;
            s->phi_cap = cap;
        }
        pm3r_plant_row row;
        char err[ERR_LEN];
        if (pm3r_plant_step(&s->plant, s->tau, &row, err, sizeof err) != 0) {
            fail(s, err);
        } else {
            memcpy(s->phi_at[s->cycle], row.phi, sizeof row.phi);
            ++s->cycle;
            s->have[0] = s->have[1] = s->have[2] = 0;
            pthread_cond_broadcast(&s->cv);
        }
    }
    pthread_mutex_unlock(&s->mu);
}

static void *drive_thread(void *arg)
{
    node_ctx *nc = arg;
    sim *s = nc->s;
    for (size_t k = 0; k < s->n; ++k) {
        pm3r_drive_handle_frame(&nc->drive, &s->setpoints[k]);
        pthread_mutex_lock(&s->mu);
        const int failed = s->failed;
        pthread_mutex_unlock(&s->mu);
        if (failed) {
            break;
        }
    }
    return NULL;
}

/* ---- Frames in ------------------------------------------------------------------------ */

static void command(pm3r_drive *d, int node, unsigned cmd, int ff)
{
    const struct pm3r_can_command_1_t c = {.command = (uint8_t)cmd, .output_mode = PM3R_DRIVE_MODE_FEEDFORWARD,
                                           .token = (uint8_t)(cmd + 1u), .ff_torque = (uint8_t)ff,
                                           .ff_friction = (uint8_t)ff};
    uint8_t buf[PM3R_CAN_COMMAND_1_LENGTH];
    (void)pm3r_can_command_1_pack(buf, &c, sizeof buf);
    pm3r_can_frame f;
    fake_fd_frame(&f, PM3R_DRIVE_ID_COMMAND + (uint32_t)node, buf, (uint8_t)sizeof buf);
    pm3r_drive_handle_frame(d, &f);
}

/* ---- Results -------------------------------------------------------------------------- */

/* Angle of R(a)^T R(b), R = Rz Ry Rx, by atan2 of the axial vector and the trace. */
static double orientation_error(const double a[3], const double b[3])
{
    double r[2][3][3];
    const double *phi[2] = {a, b};
    for (int m = 0; m < 2; ++m) {
        const double cx = cos(phi[m][0]), cy = cos(phi[m][1]), cz = cos(phi[m][2]);
        const double sx = sin(phi[m][0]), sy = sin(phi[m][1]), sz = sin(phi[m][2]);
        const double rr[3][3] = {{cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx},
                                 {sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx},
                                 {-sy, cy * sx, cy * cx}};
        memcpy(r[m], rr, sizeof rr);
    }
    double e[3][3];
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            e[i][j] = r[0][0][i] * r[1][0][j] + r[0][1][i] * r[1][1][j] + r[0][2][i] * r[1][2][j];
        }
    }
    const double ax = e[2][1] - e[1][2], ay = e[0][2] - e[2][0], az = e[1][0] - e[0][1];
    return atan2(0.5 * sqrt(ax * ax + ay * ay + az * az), 0.5 * (e[0][0] + e[1][1] + e[2][2] - 1.0));
}

/* A number as JSON (null when not finite), then `after`. */
static void json_number(double v, const char *after)
{
    if (isfinite(v)) {
        printf("%.9g%s", v, after);
    } else {
        printf("null%s", after);
    }
}

static int usage(const char *why)
{
    fprintf(stderr,
            "closed_loop_sim: %s\nusage: closed_loop_sim --params FILE [--plant-params FILE] "
            "[--trajectory NAME] [--rate HZ] [--duration S] [--cycle-rate HZ] [--substeps N] "
            "[--ff on|off] [--kp K] [--variant f32|q31] [--settle S] [--series FILE] [--servo-log FILE]\n",
            why);
    return 2;
}

static int number(const char *text, double lo, double hi, double *out)
{
    char *end = NULL;
    errno = 0;
    const double v = strtod(text, &end);
    if (errno != 0 || end == text || *end != '\0' || !(v >= lo && v <= hi)) {
        return -1;
    }
    *out = v;
    return 0;
}

typedef struct options {
    const char *params, *plant_params, *trajectory, *series, *servo_log;
    double rate, duration, cycle_rate, substeps, kp, settle;
    int ff_on, q31, have_duration, have_kp, have_substeps;
} options;

static int parse(int argc, char **argv, options *o)
{
    memset(o, 0, sizeof *o);
    o->trajectory = "coning";
    o->rate = 1000.0;
    o->cycle_rate = 10000.0;
    o->ff_on = 1;
    o->settle = 0.1;
    const struct {
        const char *name;
        const char **dst;
    } texts[] = {
        {"--params", &o->params},       {"--plant-params", &o->plant_params}, {"--series", &o->series},
        {"--servo-log", &o->servo_log}, {"--trajectory", &o->trajectory},
    };
    /* Numbers: the range each must be in, and the flag that says it was given (or NULL). */
    const struct {
        const char *name;
        double lo, hi;
        double *dst;
        int *given;
    } numbers[] = {
        {"--rate", 1.0, 100000.0, &o->rate, NULL},
        {"--duration", 1e-3, 3600.0, &o->duration, &o->have_duration},
        {"--cycle-rate", 100.0, 100000.0, &o->cycle_rate, NULL},
        {"--substeps", 1.0, PM3R_PLANT_SUBSTEPS_MAX, &o->substeps, &o->have_substeps}, /* whole */
        {"--settle", 0.0, 3600.0, &o->settle, NULL},
        {"--kp", 1e-3, 1e6, &o->kp, &o->have_kp},
    };
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        if (i + 1 >= argc) {
            return usage("every option takes a value");
        }
        const char *v = argv[++i];
        int bad = 0, known = 0;
        for (size_t k = 0; k < sizeof texts / sizeof texts[0]; ++k) {
            if (strcmp(a, texts[k].name) == 0) {
                *texts[k].dst = v;
                known = 1;
            }
        }
        for (size_t k = 0; k < sizeof numbers / sizeof numbers[0]; ++k) {
            if (strcmp(a, numbers[k].name) == 0) {
                bad = number(v, numbers[k].lo, numbers[k].hi, numbers[k].dst);
                if (numbers[k].given != NULL) {
                    *numbers[k].given = 1;
                }
                known = 1;
            }
        }
        if (known) {
            bad = bad || (strcmp(a, "--substeps") == 0 && o->substeps != floor(o->substeps));
        } else if (strcmp(a, "--ff") == 0) {
            bad = strcmp(v, "on") != 0 && strcmp(v, "off") != 0;
            o->ff_on = strcmp(v, "on") == 0;
        } else if (strcmp(a, "--variant") == 0) {
            bad = strcmp(v, "f32") != 0 && strcmp(v, "q31") != 0;
            o->q31 = strcmp(v, "q31") == 0;
        } else {
            return usage(a);
        }
        if (bad) {
            fprintf(stderr, "closed_loop_sim: %s %s: not a valid value\n", a, v);
            return 2;
        }
    }
    if (o->params == NULL) {
        return usage("--params is required");
    }
    const double cycle_us = 1e6 / o->cycle_rate, period_us = 1e6 / o->rate;
    if (cycle_us != floor(cycle_us) || period_us != floor(period_us) ||
        fmod(period_us, cycle_us) != 0.0) {
        return usage("the setpoint period must be a whole number of whole-us control cycles");
    }
    return 0;
}

int main(int argc, char **argv)
{
    options o;
    if (parse(argc, argv, &o) != 0) {
        return 2;
    }
    char err[ERR_LEN];
    pm3r_machine machine;
    const pm3r_machine_entry *entry = NULL;
    if (pm3r_linux_load_machine(o.params, &machine, &entry, err, sizeof err) != 0) {
        fprintf(stderr, "closed_loop_sim: %s\n", err);
        return 2;
    }
    pm3r_ref_params plant_params;
    const char *plant_file = o.plant_params ? o.plant_params : o.params;
    if (pm3r_ref_params_load(plant_file, &plant_params, err, sizeof err) != 0) {
        fprintf(stderr, "closed_loop_sim: %s: %s\n", plant_file, err);
        return 2;
    }
    pm3r_ref_trajectory *traj = NULL;
    if (pm3r_ref_trajectory_new(o.trajectory, &traj, err, sizeof err) != 0) {
        fprintf(stderr, "closed_loop_sim: %s: %s\n", o.trajectory, err);
        return 2;
    }
    const double duration = o.have_duration ? o.duration : pm3r_ref_trajectory_duration(traj);
    const size_t n = (size_t)floor(duration * o.rate + 1e-9) + 1u;
    if (n > 65536u) {
        fprintf(stderr, "closed_loop_sim: %zu setpoints: beyond the 16-bit sequence numbers\n", n);
        return 2;
    }
    static sim s;
    s.n = n;
    s.ff_on = o.ff_on;
    s.setpoints = calloc(n, sizeof *s.setpoints);
    double (*phi_cmd)[3] = calloc(n, sizeof *phi_cmd);
    uint32_t *t_us = calloc(n, sizeof *t_us);
    if (s.setpoints == NULL || phi_cmd == NULL || t_us == NULL) {
        fprintf(stderr, "closed_loop_sim: out of memory\n");
        return 2;
    }
    double start[2][3] = {{0}};
    for (size_t k = 0; k < n; ++k) {
        t_us[k] = (uint32_t)llround((double)k * 1e6 / o.rate);
        double v[4][3];
        if (pm3r_ref_trajectory_sample(traj, t_us[k] * 1e-6, v[0], v[1], v[2], v[3]) != 0 ||
            fake_setpoint(&s.setpoints[k], (uint16_t)k, t_us[k], v[0], v[1], v[2], v[3]) != 0) {
            fprintf(stderr, "closed_loop_sim: the setpoint at %.6f s does not fit\n", t_us[k] * 1e-6);
            return 2;
        }
        memcpy(phi_cmd[k], v[0], sizeof v[0]);
        if (k == 0) {
            memcpy(start, v, sizeof start);
        }
    }
    pm3r_ref_trajectory_free(traj);

    pm3r_plant_config pc;
    pm3r_plant_config_default(&plant_params, &pc);
    pc.cycle_s = 1.0 / o.cycle_rate;
    if (o.have_substeps) {
        pc.substeps = (int)o.substeps;
    }
    memcpy(pc.phi0, start[0], sizeof pc.phi0);
    memcpy(pc.dphi0, start[1], sizeof pc.dphi0);
    if (pm3r_plant_init(&s.plant, &plant_params, &pc, err, sizeof err) != 0) {
        fprintf(stderr, "closed_loop_sim: plant: %s\n", err);
        return 2;
    }
    pthread_mutex_init(&s.mu, NULL);
    pthread_cond_init(&s.cv, NULL);
    for (int i = 0; i < NODES; ++i) {
        node_ctx *nc = &s.node[i];
        nc->s = &s;
        nc->node = i + 1;
        nc->fe = malloc(n * sizeof *nc->fe);
        nc->enabled = calloc(n, 1);
        nc->ff_ok = calloc(n, 1);
        nc->sv = malloc(n * sizeof *nc->sv);
        if (nc->fe == NULL || nc->enabled == NULL || nc->ff_ok == NULL || nc->sv == NULL) {
            fprintf(stderr, "closed_loop_sim: out of memory\n");
            return 2;
        }
        for (size_t k = 0; k < n; ++k) {
            nc->fe[k] = (double)NAN;
            nc->sv[k][0] = nc->sv[k][1] = nc->sv[k][2] = (double)NAN;
        }
        pm3r_drive_config cfg;
        /* The drives here do not hear each other (no bus): group stop is the HIL suite's to
         * test, the loop is what this program measures. */
        pm3r_drive_config_alone(&cfg);
        cfg.node = (uint8_t)(i + 1);
        cfg.variant = o.q31 ? PM3R_DRIVE_Q31 : PM3R_DRIVE_F32;
        cfg.timing = PM3R_DRIVE_LOCKSTEP;
        cfg.cycle_period_us = (uint32_t)llround(1e6 / o.cycle_rate);
        cfg.closed_loop = 1u;
        if (o.have_kp) {
            cfg.kp = o.kp;
        }
        const pm3r_port port = {
            .bus = {.context = nc, .send = sim_can_send, .recv = sim_can_recv},
            .clock = {.context = NULL, .ns = NULL},
            .axis = {.context = nc, .servo_write = sim_servo_write, .fault = sim_power_fault,
                     .encoder_read = sim_encoder_read, .torque_write = sim_torque_write},
            .store = {.context = NULL, .write = NULL},
        };
        const int rc = pm3r_drive_init(&nc->drive, &cfg, &machine, &port);
        if (rc != PM3R_DRIVE_OK || pm3r_drive_start(&nc->drive) != PM3R_DRIVE_OK) {
            fprintf(stderr, "closed_loop_sim: drive %d: pm3r_drive_init says %d\n", i + 1, rc);
            return 2;
        }
        command(&nc->drive, i + 1, PM3R_DRIVE_CMD_ENABLE, 0);
        command(&nc->drive, i + 1, PM3R_DRIVE_CMD_SET_FF, o.ff_on);
        if (nc->drive.state != PM3R_DRIVE_ENABLED) {
            fprintf(stderr, "closed_loop_sim: drive %d did not enable\n", i + 1);
            return 2;
        }
    }
    struct timespec w0, w1;
    clock_gettime(CLOCK_MONOTONIC, &w0);
    pthread_t th[NODES];
    for (int i = 0; i < NODES; ++i) {
        if (pthread_create(&th[i], NULL, drive_thread, &s.node[i]) != 0) {
            fprintf(stderr, "closed_loop_sim: cannot start a thread\n");
            return 2;
        }
    }
    for (int i = 0; i < NODES; ++i) {
        pthread_join(th[i], NULL);
    }
    clock_gettime(CLOCK_MONOTONIC, &w1);

    /* Following error over the setpoints every drive answered in ENABLED. */
    double rms[NODES] = {0}, mx[NODES] = {0}, rms_s[NODES] = {0}, mx_s[NODES] = {0};
    size_t used = 0, used_s = 0, ff_bad = 0;
    double prms = 0.0, pmax = 0.0;
    size_t pused = 0;
    const uint32_t cycle_us = (uint32_t)llround(1e6 / o.cycle_rate);
    for (size_t k = 0; k < n; ++k) {
        int all = 1;
        for (int i = 0; i < NODES; ++i) {
            all = all && s.node[i].enabled[k] && !isnan(s.node[i].fe[k]);
        }
        if (!all) {
            continue;
        }
        ++used;
        /* Divided, not multiplied by 1e-6: 100000 * 1e-6 is just below 0.1, so the setpoint at
         * exactly the settle time would be left out here and kept by the bridge (pm3r_hil's
         * closed_loop: time_us / 1e6), and the two would disagree by that sample. */
        const int settled = (double)t_us[k] / 1e6 >= o.settle;
        used_s += (size_t)settled;
        for (int i = 0; i < NODES; ++i) {
            const double e = s.node[i].fe[k];
            rms[i] += e * e;
            mx[i] = fmax(mx[i], fabs(e));
            if (settled) {
                rms_s[i] += e * e;
                mx_s[i] = fmax(mx_s[i], fabs(e));
            }
            ff_bad += s.node[i].ff_ok[k] == 0u;
        }
        const uint64_t c = t_us[k] / cycle_us;
        if (c < s.cycle) {
            const double a = orientation_error(phi_cmd[k], s.phi_at[c]);
            prms += a * a;
            pmax = fmax(pmax, a);
            ++pused;
        }
    }
    if (o.series != NULL) {
        FILE *f = fopen(o.series, "w");
        if (f == NULL) {
            fprintf(stderr, "closed_loop_sim: %s: %s\n", o.series, strerror(errno));
            return 2;
        }
        fputs("t,following_error_1,following_error_2,following_error_3,platform_error\n", f);
        for (size_t k = 0; k < n; ++k) {
            const uint64_t c = t_us[k] / cycle_us;
            const double a = c < s.cycle ? orientation_error(phi_cmd[k], s.phi_at[c]) : (double)NAN;
            fprintf(f, "%.6f,%.9g,%.9g,%.9g,%.9g\n", t_us[k] * 1e-6, s.node[0].fe[k],
                    s.node[1].fe[k], s.node[2].fe[k], a);
        }
        fclose(f);
    }
    if (o.servo_log != NULL) {
        FILE *f = fopen(o.servo_log, "w");
        if (f == NULL) {
            fprintf(stderr, "closed_loop_sim: %s: %s\n", o.servo_log, strerror(errno));
            return 2;
        }
        fputs("t,theta_meas_1,theta_meas_2,theta_meas_3,tau_mean_1,tau_mean_2,tau_mean_3,"
              "tau_motor_1,tau_motor_2,tau_motor_3\n", f);
        for (size_t k = 0; k < n; ++k) {
            fprintf(f, "%.6f", t_us[k] * 1e-6);
            for (int c = 0; c < 3; ++c) {
                for (int i = 0; i < NODES; ++i) {
                    fprintf(f, ",%.10g", s.node[i].sv[k][c]);
                }
            }
            fputc('\n', f);
        }
        fclose(f);
    }
    int faults = 0;
    for (int i = 0; i < NODES; ++i) {
        rms[i] = used ? sqrt(rms[i] / (double)used) : (double)NAN;
        rms_s[i] = used_s ? sqrt(rms_s[i] / (double)used_s) : (double)NAN;
        faults += s.node[i].faults;
    }
    printf("{\"trajectory\": \"%s\", \"variant\": \"%s\", \"ff\": \"%s\", \"rate_hz\": %g, "
           "\"duration_s\": %g, \"cycle_us\": %u, \"substeps\": %d, \"kp\": %g, "
           "\"params\": \"%s\", \"plant_params\": \"%s\", \"setpoints\": %zu, \"used\": %zu, "
           "\"cycles\": %llu, \"following_error_rad\": {\"rms\": [",
           o.trajectory, o.q31 ? "q31" : "f32", o.ff_on ? "on" : "off", o.rate, duration,
           (unsigned)cycle_us, pc.substeps, s.node[0].drive.config.kp, o.params, plant_file, n,
           used, (unsigned long long)s.cycle);
    for (int i = 0; i < NODES; ++i) {
        json_number(rms[i], i < NODES - 1 ? ", " : "], \"max\": [");
    }
    for (int i = 0; i < NODES; ++i) {
        json_number(mx[i], i < NODES - 1 ? ", " : "]}, \"platform_error_rad\": {\"rms\": ");
    }
    json_number(pused ? sqrt(prms / (double)pused) : (double)NAN, ", \"max\": ");
    json_number(pused ? pmax : (double)NAN, "}, ");
    printf("\"settle_s\": %g, \"following_error_settled_rad\": {\"rms\": [", o.settle);
    for (int i = 0; i < NODES; ++i) {
        json_number(rms_s[i], i < NODES - 1 ? ", " : "], \"max\": [");
    }
    for (int i = 0; i < NODES; ++i) {
        json_number(mx_s[i], i < NODES - 1 ? ", " : "]}, ");
    }
    printf("\"ff_flags_wrong\": %zu, \"faults\": [", ff_bad);
    int first = 1;
    for (int i = 0; i < NODES; ++i) {
        if (s.node[i].faults) {
            printf("%s{\"node\": %d, \"fault\": %d, \"t_s\": %.6f}", first ? "" : ", ", i + 1,
                   s.node[i].fault_code, s.node[i].fault_t);
            first = 0;
        }
    }
    printf("], \"error\": %s%s%s, \"wall_s\": %.3f}\n", s.failed ? "\"" : "",
           s.failed ? s.err : "null", s.failed ? "\"" : "",
           (double)(w1.tv_sec - w0.tv_sec) + 1e-9 * (double)(w1.tv_nsec - w0.tv_nsec));
    return (s.failed || faults || ff_bad || used != n) ? 1 : 0;
}
