/* bench_host.c: the host side of `make bench`. Times the float core (full and fast path), the
 * fixed-point core (full and fast path) and the Eigen reference on the same inputs, counts their
 * instructions under callgrind, and measures the cores' accuracy against the reference. It
 * prints JSON; tools/bench_run.py turns it into the report. Speed is never judged here.
 *
 *   bench_host --top DIR [--rate HZ] [--reps N] [--warmup N] --json FILE
 *       Inputs: every built-in trajectory of the default machine sampled at HZ (1000: a few
 *       thousand steps each), no external wrench. The benchmark set is the steps that the
 *       reference's guard and all four core paths accept (the others would time an early exit),
 *       in the same order for every implementation, each rounded to the candidate's own types.
 *       A sample is one pass over the whole set, timed with CLOCK_MONOTONIC; after N warm-up
 *       passes the implementations take turns, N samples each (the starting one rotates, so
 *       that a burst of load on the machine hits them alike). Raw samples go to the JSON, in ns
 *       per step; the median and spread are computed by the report.
 *       Accuracy: the shared comparator (tests/support/vectors.h) over every step of every
 *       trajectory, per variant and path, with the tests' own tolerances.
 *
 *   bench_host --top DIR [--rate HZ] --callgrind
 *       The same set-up, then for each implementation two runs with callgrind's collection
 *       switched on around them only (client requests; run under
 *       valgrind --tool=callgrind --collect-atstart=no): 0 steps, then one pass over the set,
 *       each followed by a dump named "IMPL:STEPS". Instructions per step are
 *       (Ir of the pass - Ir of the 0-step run) / steps: the loop's own few instructions per
 *       step stay in, the request and dump overhead does not. Before the counted runs each
 *       implementation makes one uncounted pass, so lazy symbol binding is not counted.
 *       Outside valgrind the client requests do nothing. */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <valgrind/callgrind.h>

#include "params_f32.h"
#include "params_q31.h"
#include "pm3r/pm3r_core_f32.h"
#include "pm3r/pm3r_core_q31.h"
#include "pm3r_ref.h"
#include "vectors.h"

enum { IMPL_F32_FULL, IMPL_F32_FAST, IMPL_Q31_FULL, IMPL_Q31_FAST, IMPL_REF, IMPL_COUNT };
static const char *const impl_names[IMPL_COUNT] = { "f32_full", "f32_fast", "q31_full",
                                                    "q31_fast", "ref" };

#define MAX_TRAJECTORIES 16
#define MAX_REPS 1000

/* The benchmark set: the same steps in each candidate's own input types. */
typedef struct bench_inputs {
    size_t n;
    pm3r_ref_input *ref;
    pm3r_setpoint_f32 *f32;
    pm3r_setpoint_q31 *q31;
} bench_inputs;

typedef struct bench_ctx {
    pm3r_ref_params params;
    pm3r_instance_f32 f32;
    pm3r_instance_q31 q31;
    int trajectories;
    pm3r_vec_set set[MAX_TRAJECTORIES];
    size_t used[MAX_TRAJECTORIES]; /* steps of each trajectory in the benchmark set */
    bench_inputs in;
} bench_ctx;

typedef struct bench_args {
    const char *top;
    const char *json;
    double rate;   /* Hz */
    int reps;
    int warmup;
    int callgrind;
} bench_args;

/* Written by every run, so that no call can be optimised away. */
static volatile double bench_sink;

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* `steps` calls of one implementation, cycling through the set. Returns a sum of one output
 * per step (read by the caller into bench_sink). */
static double run_steps(const bench_ctx *cx, int impl, size_t steps)
{
    const bench_inputs *in = &cx->in;
    double sum = 0.0;
    size_t k = 0;
/* `steps` calls of `step` (an expression that fills `out`, a T, and returns `ok` when it did),
 * cycling k through the set; out.tau[0] summed. */
#define RUN_STEPS(T, step, ok)                                                                    \
    for (size_t s = 0; s < steps; ++s) {                                                         \
        T out;                                                                                     \
        if ((step) == (ok)) {                                                                      \
            sum += (double)out.tau[0];                                                             \
        }                                                                                          \
        k = k + 1 == in->n ? 0 : k + 1;                                                            \
    }
    switch (impl) {
    case IMPL_F32_FULL:
        RUN_STEPS(pm3r_ff_full_f32, pm3r_ff_step_full_f32(&cx->f32, &in->f32[k], NULL, &out), PM3R_OK);
        break;
    case IMPL_F32_FAST:
        RUN_STEPS(pm3r_ff_f32, pm3r_ff_step_f32(&cx->f32, &in->f32[k], NULL, &out), PM3R_OK);
        break;
    case IMPL_Q31_FULL:
        RUN_STEPS(pm3r_ff_full_q31, pm3r_ff_step_full_q31(&cx->q31, &in->q31[k], NULL, &out), PM3R_OK);
        break;
    case IMPL_Q31_FAST:
        RUN_STEPS(pm3r_ff_q31, pm3r_ff_step_q31(&cx->q31, &in->q31[k], NULL, &out), PM3R_OK);
        break;
    default:
        RUN_STEPS(pm3r_ref_output, pm3r_ref_evaluate(&cx->params, PM3R_REF_MAP_EXACT, &in->ref[k], &out, NULL, 0),
                  PM3R_REF_OK);
        break;
    }
#undef RUN_STEPS
    return sum;
}

/* One step of every core path on one input: whether all four accept it (the comparators of
 * the accuracy table are fed on the way). */
static int step_all(const bench_ctx *cx, const pm3r_vec_set *set, size_t k, pm3r_vec_cmp cmp[4],
                    pm3r_setpoint_f32 *sp_f32, pm3r_setpoint_q31 *sp_q31)
{
    pm3r_wrench_f32 w_f32;
    pm3r_input_f32_from_ref(&set->in[k], sp_f32, &w_f32);
    pm3r_ff_full_f32 ff;
    pm3r_ff_f32 fs;
    pm3r_vec_result r;
    int all = 1;
/* One core call (`status`, filling `out`); its result, converted by to_result, to cmp[c]. */
#define COMPARE(c, status, to_result, out)                                                         \
    do {                                                                                           \
        const pm3r_status st = (status);                                                           \
        if (st == PM3R_OK) {                                                                       \
            to_result(&(out), &r);                                                                 \
        }                                                                                          \
        pm3r_vec_cmp_step(&cmp[c], k, (int)st, st == PM3R_OK ? &r : NULL);                         \
        all &= st == PM3R_OK;                                                                      \
    } while (0)
    COMPARE(0, pm3r_ff_step_full_f32(&cx->f32, sp_f32, NULL, &ff), pm3r_result_from_full_f32, ff);
    COMPARE(1, pm3r_ff_step_f32(&cx->f32, sp_f32, NULL, &fs), pm3r_result_from_fast_f32, fs);

    pm3r_vec_input_q31 rec;
    if (pm3r_vec_to_input_q31(&set->in[k], 0, &rec, NULL) != 0) {
        /* does not fit the Q formats: the q31 core cannot be given it at all */
        pm3r_vec_cmp_step(&cmp[2], k, (int)PM3R_ERR_INPUT_LIMIT, NULL);
        pm3r_vec_cmp_step(&cmp[3], k, (int)PM3R_ERR_INPUT_LIMIT, NULL);
        return 0;
    }
    *sp_q31 = rec.setpoint;
    pm3r_ff_full_q31 qf;
    pm3r_ff_q31 qs;
    COMPARE(2, pm3r_ff_step_full_q31(&cx->q31, sp_q31, NULL, &qf), pm3r_result_from_full_q31, qf);
    COMPARE(3, pm3r_ff_step_q31(&cx->q31, sp_q31, NULL, &qs), pm3r_result_from_fast_q31, qs);
#undef COMPARE
    return all;
}

static void json_cmp(FILE *f, const pm3r_vec_cmp *c, const char *variant, const char *path,
                     int last)
{
    fprintf(f, "    {\"trajectory\": \"%s\", \"variant\": \"%s\", \"path\": \"%s\",\n",
            c->set->name, variant, path);
    fprintf(f, "     \"steps\": %zu, \"accepted\": %zu, \"refused\": %zu, \"skipped\": %zu, "
               "\"status_mismatch\": %zu,\n",
            c->steps, c->accepted, c->refused, c->skipped, c->status_mismatch);
    fprintf(f, "     \"peaks\": {\"qd\": %.9g, \"qdd\": %.9g, \"qddd\": %.9g, \"tau\": %.9g, "
               "\"dtheta\": %.9g},\n",
            c->peak_qd, c->peak_qdd, c->peak_qddd, c->peak_tau, c->peak_dtheta);
    fprintf(f, "     \"rows\": [\n");
    for (int j = 0; j < PM3R_VEC_ROWS; ++j) {
        const pm3r_vec_row *row = &c->row[j];
        /* HUGE_VAL marks a NaN result: JSON has no infinity, so a huge finite stand-in */
        const double worst = isfinite(row->worst) ? row->worst : 1e300;
        fprintf(f, "       {\"name\": \"%s\", \"unit\": \"%s\", \"worst\": %.9g, \"bound\": %.9g, "
                   "\"judged\": %d, \"step\": %zu, \"chain\": %d}%s\n",
                row->name, row->unit, worst, row->bound, row->judged, row->worst_step,
                row->worst_chain, j + 1 < PM3R_VEC_ROWS ? "," : "");
    }
    fprintf(f, "     ]}%s\n", last ? "" : ",");
}

static void free_ctx(bench_ctx *cx)
{
    for (int t = 0; t < cx->trajectories; ++t) {
        pm3r_vec_free(&cx->set[t]);
    }
    free(cx->in.ref);
    free(cx->in.f32);
    free(cx->in.q31);
}

/* Loads the machine, builds every trajectory's set, runs the comparators and gathers the
 * benchmark set. Writes the accuracy part of the JSON to f when f is not NULL. */
static int setup(bench_ctx *cx, const bench_args *a, FILE *f)
{
    if (pm3r_vec_load_params(a->top, PM3R_VEC_DEFAULT_PARAMS, &cx->params) != 0) {
        return -1;
    }
    pm3r_params_f32 p32;
    pm3r_params_f32_from_ref(&cx->params, &p32);
    pm3r_params_q31 pq;
    char err[256];
    if (pm3r_init_f32(&cx->f32, &p32) != PM3R_OK) {
        fprintf(stderr, "bench_host: the float core refuses the default machine\n");
        return -1;
    }
    if (pm3r_params_q31_from_ref(&cx->params, &pq, err, sizeof err) != 0
        || pm3r_init_q31(&cx->q31, &pq) != PM3R_OK) {
        fprintf(stderr, "bench_host: the fixed-point core refuses the default machine: %s\n", err);
        return -1;
    }
    const int count = pm3r_ref_trajectory_count();
    if (count <= 0 || count > MAX_TRAJECTORIES) {
        fprintf(stderr, "bench_host: %d built-in trajectories (1..%d expected)\n", count,
                MAX_TRAJECTORIES);
        return -1;
    }
    size_t total = 0;
    for (int t = 0; t < count; ++t) {
        if (pm3r_vec_build(&cx->params, pm3r_ref_trajectory_name(t), a->rate, NULL, &cx->set[t])
            != 0) {
            cx->trajectories = t + 1;
            return -1;
        }
        cx->trajectories = t + 1;
        total += cx->set[t].n;
    }
    cx->in.ref = calloc(total, sizeof *cx->in.ref);
    cx->in.f32 = calloc(total, sizeof *cx->in.f32);
    cx->in.q31 = calloc(total, sizeof *cx->in.q31);
    if (cx->in.ref == NULL || cx->in.f32 == NULL || cx->in.q31 == NULL) {
        fprintf(stderr, "bench_host: out of memory\n");
        return -1;
    }
    if (f != NULL) {
        fprintf(f, "  \"accuracy\": [\n");
    }
    for (int t = 0; t < cx->trajectories; ++t) {
        const pm3r_vec_set *set = &cx->set[t];
        pm3r_vec_cmp cmp[4];
        pm3r_vec_cmp_init(&cmp[0], set, &pm3r_vec_tol_f32, 1, "f32 full");
        pm3r_vec_cmp_init(&cmp[1], set, &pm3r_vec_tol_f32, 0, "f32 fast");
        pm3r_vec_cmp_init(&cmp[2], set, &pm3r_vec_tol_q31, 1, "q31 full");
        pm3r_vec_cmp_init(&cmp[3], set, &pm3r_vec_tol_q31, 0, "q31 fast");
        cx->used[t] = 0;
        for (size_t k = 0; k < set->n; ++k) {
            pm3r_setpoint_f32 sp32;
            pm3r_setpoint_q31 spq;
            const int all = step_all(cx, set, k, cmp, &sp32, &spq);
            if (all && set->expect[k] == 0) {
                const size_t i = cx->in.n++;
                cx->in.ref[i] = set->in[k];
                cx->in.f32[i] = sp32;
                cx->in.q31[i] = spq;
                cx->used[t]++;
            }
        }
        if (f != NULL) {
            const int last = t + 1 == cx->trajectories;
            json_cmp(f, &cmp[0], "f32", "full", 0);
            json_cmp(f, &cmp[1], "f32", "fast", 0);
            json_cmp(f, &cmp[2], "q31", "full", 0);
            json_cmp(f, &cmp[3], "q31", "fast", last);
        }
    }
    if (f != NULL) {
        fprintf(f, "  ],\n");
    }
    if (cx->in.n == 0) {
        fprintf(stderr, "bench_host: no step is accepted by every implementation\n");
        return -1;
    }
    return 0;
}

static int cmp_double(const void *pa, const void *pb)
{
    const double x = *(const double *)pa, y = *(const double *)pb;
    return (x > y) - (x < y);
}

static int run_timing(bench_ctx *cx, const bench_args *a, FILE *f)
{
    static double samples[IMPL_COUNT][MAX_REPS];
    for (int w = 0; w < a->warmup; ++w) {
        for (int i = 0; i < IMPL_COUNT; ++i) {
            bench_sink = run_steps(cx, i, cx->in.n);
        }
    }
    for (int r = 0; r < a->reps; ++r) {
        for (int j = 0; j < IMPL_COUNT; ++j) {
            const int i = (j + r) % IMPL_COUNT;
            const double t0 = now_ns();
            bench_sink = run_steps(cx, i, cx->in.n);
            const double t1 = now_ns();
            samples[i][r] = (t1 - t0) / (double)cx->in.n;
        }
    }
    fprintf(f, "  \"timing\": {\"reps\": %d, \"warmup\": %d, \"steps_per_sample\": %zu,\n",
            a->reps, a->warmup, cx->in.n);
    fprintf(f, "    \"samples_ns_per_step\": {\n");
    for (int i = 0; i < IMPL_COUNT; ++i) {
        fprintf(f, "      \"%s\": [", impl_names[i]);
        for (int r = 0; r < a->reps; ++r) {
            fprintf(f, "%s%.3f", r ? ", " : "", samples[i][r]);
        }
        fprintf(f, "]%s\n", i + 1 < IMPL_COUNT ? "," : "");
    }
    fprintf(f, "    }},\n");
    /* a one-line summary for whoever runs it by hand */
    for (int i = 0; i < IMPL_COUNT; ++i) {
        qsort(samples[i], (size_t)a->reps, sizeof samples[i][0], cmp_double);
        fprintf(stderr, "bench_host: %-9s median %10.1f ns/step over %d samples of %zu steps\n",
                impl_names[i], samples[i][a->reps / 2], a->reps, cx->in.n);
    }
    return 0;
}

static void run_callgrind(const bench_ctx *cx)
{
    for (int i = 0; i < IMPL_COUNT; ++i) {
        char label[64];
        bench_sink = run_steps(cx, i, cx->in.n); /* uncounted: binds the symbols */
        CALLGRIND_ZERO_STATS;
        CALLGRIND_TOGGLE_COLLECT;
        bench_sink = run_steps(cx, i, 0);
        CALLGRIND_TOGGLE_COLLECT;
        snprintf(label, sizeof label, "%s:0", impl_names[i]);
        CALLGRIND_DUMP_STATS_AT(label);
        CALLGRIND_ZERO_STATS;
        CALLGRIND_TOGGLE_COLLECT;
        bench_sink = run_steps(cx, i, cx->in.n);
        CALLGRIND_TOGGLE_COLLECT;
        snprintf(label, sizeof label, "%s:%zu", impl_names[i], cx->in.n);
        CALLGRIND_DUMP_STATS_AT(label);
    }
    printf("callgrind: %d implementations, %zu steps each, running under valgrind: %s\n",
           IMPL_COUNT, cx->in.n, RUNNING_ON_VALGRIND ? "yes" : "no");
}

static int parse_args(int argc, char **argv, bench_args *a)
{
    *a = (bench_args){ .top = NULL, .json = NULL, .rate = 1000.0, .reps = 21, .warmup = 2,
                       .callgrind = 0 };
    for (int i = 1; i < argc; ++i) {
        const char *opt = argv[i];
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        char *end = NULL;
        if (strcmp(opt, "--callgrind") == 0) {
            a->callgrind = 1;
            continue;
        }
        if (val == NULL) {
            fprintf(stderr, "bench_host: %s needs a value\n", opt);
            return -1;
        }
        ++i;
        if (strcmp(opt, "--top") == 0) {
            a->top = val;
        } else if (strcmp(opt, "--json") == 0) {
            a->json = val;
        } else if (strcmp(opt, "--rate") == 0) {
            a->rate = strtod(val, &end);
            if (*end != '\0' || !(a->rate >= 1.0 && a->rate <= 1e5)) {
                fprintf(stderr, "bench_host: --rate %s: want 1 to 100000 Hz\n", val);
                return -1;
            }
        } else if (strcmp(opt, "--reps") == 0 || strcmp(opt, "--warmup") == 0) {
            const long v = strtol(val, &end, 10);
            const int is_reps = strcmp(opt, "--reps") == 0;
            if (*end != '\0' || v < (is_reps ? 1 : 0) || v > MAX_REPS) {
                fprintf(stderr, "bench_host: %s %s: want %d to %d\n", opt, val, is_reps ? 1 : 0,
                        MAX_REPS);
                return -1;
            }
            *(is_reps ? &a->reps : &a->warmup) = (int)v;
        } else {
            fprintf(stderr, "bench_host: unknown option %s\n", opt);
            return -1;
        }
    }
    if (a->top == NULL || (!a->callgrind && a->json == NULL)) {
        fprintf(stderr, "usage: bench_host --top DIR [--rate HZ] [--reps N] [--warmup N] "
                        "--json FILE\n       bench_host --top DIR [--rate HZ] --callgrind\n");
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    bench_args a;
    if (parse_args(argc, argv, &a) != 0) {
        return 2;
    }
    static bench_ctx cx;
    int rc = 0;
    if (a.callgrind) {
        rc = setup(&cx, &a, NULL);
        if (rc == 0) {
            run_callgrind(&cx);
        }
        free_ctx(&cx);
        return rc == 0 ? 0 : 1;
    }
    FILE *f = fopen(a.json, "w");
    if (f == NULL) {
        fprintf(stderr, "bench_host: cannot write %s\n", a.json);
        return 1;
    }
    fprintf(f, "{\n  \"format\": 1, \"rate_hz\": %.6g, \"compiler\": \"gcc %s\",\n", a.rate,
            __VERSION__);
    /* the caller's instances (every field 4 bytes: the same size on the Cortex-M targets) */
    fprintf(f, "  \"sizeof\": {\"instance_f32\": %zu, \"instance_q31\": %zu},\n",
            sizeof(pm3r_instance_f32), sizeof(pm3r_instance_q31));
    rc = setup(&cx, &a, f);
    if (rc == 0) {
        size_t all = 0;
        fprintf(f, "  \"trajectories\": [\n");
        for (int t = 0; t < cx.trajectories; ++t) {
            all += cx.set[t].n;
            fprintf(f, "    {\"name\": \"%s\", \"steps\": %zu, \"benchmarked\": %zu}%s\n",
                    cx.set[t].name, cx.set[t].n, cx.used[t], t + 1 < cx.trajectories ? "," : "");
        }
        fprintf(f, "  ],\n  \"steps_total\": %zu, \"steps_benchmarked\": %zu,\n", all, cx.in.n);
        rc = run_timing(&cx, &a, f);
        fprintf(f, "  \"implementations\": [");
        for (int i = 0; i < IMPL_COUNT; ++i) {
            fprintf(f, "%s\"%s\"", i ? ", " : "", impl_names[i]);
        }
        fprintf(f, "]\n}\n");
    }
    free_ctx(&cx);
    if (fclose(f) != 0 || rc != 0) {
        fprintf(stderr, "bench_host: failed; %s is incomplete\n", a.json);
        return 1;
    }
    return 0;
}
