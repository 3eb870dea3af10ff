/* vectors.h: golden vectors from the reference model (host/include/pm3r_ref.h) and the one
 * comparator that every core variant is judged by: the float core in-process, the fixed-point
 * core in-process, and either of them on a Cortex-M target under QEMU.
 *
 * A candidate hands its results over in double (pm3r_vec_result, a mirror of pm3r_ff_full_f32),
 * with the status of each step; variant-specific conversion lives beside the variant
 * (tests/support/params_f32.h, params_q31.h).
 *
 * Raw vector files, shared with the QEMU runner (tests/qemu/apps/vecrun). Every field of every
 * struct involved is 4 bytes (float, int32, q31), so the layout is the same on x86-64 and ARM;
 * the variant's support file asserts the struct sizes.
 *   params file:  the raw bytes of one pm3r_params_f32 (or pm3r_params_q31);
 *   inputs file:  n records, each the raw bytes of pm3r_setpoint_f32 then pm3r_wrench_f32
 *                 (q31: the _q31 structs);
 *   outputs file (written by the runner): n records, each int32 status of the full path, the raw
 *                 pm3r_ff_full_f32, int32 status of the fast path, the raw pm3r_ff_f32
 *                 (q31: the _q31 structs). */
#ifndef PM3R_TEST_VECTORS_H
#define PM3R_TEST_VECTORS_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "pm3r_ref.h"

#define PM3R_VEC_CHAINS PM3R_REF_CHAINS
#define PM3R_VEC_CAUSES PM3R_REF_CAUSES
#define PM3R_VEC_BODIES PM3R_REF_BODIES

/* The default machine, relative to the repository root (PM3R_TOP in the tests). */
#define PM3R_VEC_DEFAULT_PARAMS "host/params/default.json"

/* One step's results from a candidate, in double, SI units; field for field the mirror of
 * pm3r_ff_full_f32. A fast-path candidate fills kinematics, tau and power only. */
typedef struct pm3r_vec_result {
    double q[3], qd[3], qdd[3], qddd[3];          /* m, m/s, m/s^2, m/s^3 */
    double inverse_index, direct_index;           /* dimensionless */
    double tau[3];                                /* N*m */
    double tau_cause[PM3R_VEC_CAUSES][3];         /* N*m */
    double tau_body[PM3R_VEC_BODIES][3];          /* N*m */
    double power[3];                              /* W */
    double power_cause[PM3R_VEC_CAUSES][3];       /* W */
    double power_body[PM3R_VEC_BODIES][3];        /* W */
} pm3r_vec_result;

/* A constant external wrench applied at every step (pm3r_ref_input's force/point/moment). */
typedef struct pm3r_vec_wrench {
    double force[3];  /* N, base frame */
    double point[3];  /* m, platform frame, from O' */
    double moment[3]; /* N*m, base frame */
} pm3r_vec_wrench;

/* How far one step's guarded quantities are from their thresholds (HUGE_VAL where the
 * reference has no value for them). */
typedef struct pm3r_vec_margin {
    double input_rel; /* min over inputs of ||x| - limit| / limit */
    double q;         /* m, min over chains of the distance of q_i to either end of its stroke */
    double inverse;   /* |inverse_index - inverse_index_min| */
    double direct;    /* |direct_index - direct_index_min| */
} pm3r_vec_margin;

/* A trajectory sampled at a fixed rate, with the reference's verdict and outputs per step. */
typedef struct pm3r_vec_set {
    char name[64];            /* trajectory name */
    int has_wrench;           /* 1 when a wrench was applied (the candidate must pass it on) */
    size_t n;                 /* steps, at t_k = k / rate, k = 0..n-1 */
    double rate;              /* Hz */
    pm3r_ref_input *in;       /* n inputs */
    pm3r_ref_output *ref;     /* n reference outputs; meaningful where expect[k] == 0 */
    int *expect;              /* n verdicts the firmware guard must give: 0 or PM3R_REF_ERR_* */
    pm3r_vec_margin *margin;  /* n distances of the guarded quantities to their thresholds */
} pm3r_vec_set;

/* Tolerances of a variant against the reference, over one trajectory:
 *   q:             |error| <= q_abs (m);
 *   qd, qdd, qddd: |error| <= kin_rel * (the trajectory's peak |qd|, |qdd|, |qddd| over chains);
 *   tau and every tau_cause, tau_body: |error| <= tau_rel * (peak |tau|);
 *   power and every part: |error| <= (tau_rel + kin_rel) * peak|tau| * peak|dtheta|, the bound
 *                  that the tau and qd tolerances imply for P = tau dtheta;
 *   indices:       reported, not judged (the guard statuses are judged instead).
 * Guard band: a step is not judged on its status (nor compared) when a guarded quantity lies
 * within band_q (m) of a stroke end, within band_index of an index threshold, or within
 * band_input_rel (relative) of an input limit: there the candidate's own rounding (of the
 * parameters, of the inputs to its type, of q) may honestly put it on the other side. */
typedef struct pm3r_vec_tol {
    const char *variant;   /* "f32", "q31": for the printed table */
    double q_abs;          /* m */
    double kin_rel;
    double tau_rel;
    double band_q;         /* m */
    double band_index;
    double band_input_rel;
} pm3r_vec_tol;

extern const pm3r_vec_tol pm3r_vec_tol_f32;
extern const pm3r_vec_tol pm3r_vec_tol_q31;

/* Loads a parameter file (a path relative to top, or absolute when top is NULL). Prints the
 * reference's message to stderr on failure. Returns 0 or the reference's negative code. */
int pm3r_vec_load_params(const char *top, const char *path, pm3r_ref_params *params);

/* Samples the built-in trajectory (or trajectory file) `name` at `rate` Hz over its duration,
 * t_k = k/rate for k = 0 .. floor(duration*rate), adds the wrench (NULL: none) to every input,
 * and evaluates the reference (exact map) at each. Returns 0, or a negative code (message on
 * stderr); pm3r_vec_free the set either way. */
int pm3r_vec_build(const pm3r_ref_params *params, const char *name, double rate,
                   const pm3r_vec_wrench *wrench, pm3r_vec_set *set);
void pm3r_vec_free(pm3r_vec_set *set);

/* The verdict the firmware guard must give for one input: the reference's out->guard where it
 * evaluates; where it has no value (evaluate fails), NOT_FINITE or INPUT_LIMIT if those apply
 * (the firmware checks them before the pose), else the reference's code. Fills *out (zeroed
 * where the reference has no value) and *margin. */
int pm3r_vec_expected(const pm3r_ref_params *params, const pm3r_ref_input *in,
                      pm3r_ref_output *out, pm3r_vec_margin *margin);

/* One judged quantity: its worst error, where, and its bound. */
typedef struct pm3r_vec_row {
    const char *name;      /* "q", "tau_cause[acc]", ... */
    const char *unit;
    double worst;          /* worst |error| */
    size_t worst_step;
    int worst_chain;
    double bound;          /* tolerance (0 when not judged) */
    int judged;
} pm3r_vec_row;

enum {
    PM3R_VEC_ROW_Q, PM3R_VEC_ROW_QD, PM3R_VEC_ROW_QDD, PM3R_VEC_ROW_QDDD,
    PM3R_VEC_ROW_INV_INDEX, PM3R_VEC_ROW_DIR_INDEX,
    PM3R_VEC_ROW_TAU,
    PM3R_VEC_ROW_TAU_CAUSE,                                 /* 4 rows */
    PM3R_VEC_ROW_TAU_BODY = PM3R_VEC_ROW_TAU_CAUSE + PM3R_VEC_CAUSES, /* 6 rows */
    PM3R_VEC_ROW_POWER = PM3R_VEC_ROW_TAU_BODY + PM3R_VEC_BODIES,
    PM3R_VEC_ROW_POWER_CAUSE,                               /* max over the causes */
    PM3R_VEC_ROW_POWER_BODY,                                /* max over the bodies */
    PM3R_VEC_ROWS
};

/* The comparison of one candidate (one path of one variant) over one set. */
typedef struct pm3r_vec_cmp {
    const pm3r_vec_set *set;
    pm3r_vec_tol tol;
    int parts;                  /* 1: the full path (decomposition judged); 0: the fast path */
    char label[96];             /* for the table: "f32 full", "q31 fast on m3", ... */
    double peak_qd, peak_qdd, peak_qddd, peak_tau, peak_dtheta; /* from the reference */
    pm3r_vec_row row[PM3R_VEC_ROWS];
    size_t steps, accepted, refused, skipped;
    size_t status_mismatch;     /* judged steps whose status differs from the expected verdict */
    size_t first_mismatch;      /* its first step (valid when status_mismatch > 0) */
    int first_mismatch_status, first_mismatch_expect;
} pm3r_vec_cmp;

void pm3r_vec_cmp_init(pm3r_vec_cmp *cmp, const pm3r_vec_set *set, const pm3r_vec_tol *tol,
                       int parts, const char *label);

/* Step k of the set: the candidate's status, and its results (read only when status == 0). */
void pm3r_vec_cmp_step(pm3r_vec_cmp *cmp, size_t k, int status, const pm3r_vec_result *res);

/* 1 when every judged row is within its bound and every judged status agrees. */
int pm3r_vec_cmp_passed(const pm3r_vec_cmp *cmp);

/* Prints the table (one row per quantity: worst error, where, bound, ratio, verdict) and the
 * step counts; returns pm3r_vec_cmp_passed. */
int pm3r_vec_cmp_print(const pm3r_vec_cmp *cmp, FILE *f);

/* Raw vector files (layout above). The record converters are the variant's: to_input turns a
 * reference input into one inputs-file record of record_size bytes; from_output turns one
 * outputs-file record (record_size bytes) into statuses and double results of both paths.
 * Each returns 0, or nonzero to stop. */
typedef int (*pm3r_vec_to_input_fn)(const pm3r_ref_input *in, int has_wrench, void *record,
                                    void *ctx);
typedef int (*pm3r_vec_from_output_fn)(const void *record, int *status_full,
                                       pm3r_vec_result *full, int *status_fast,
                                       pm3r_vec_result *fast, void *ctx);

/* Writes size bytes to path. Returns 0, or -1 with a message on stderr. */
int pm3r_vec_write_raw(const char *path, const void *data, size_t size);
/* Writes the inputs file of a set. Returns 0 or -1. */
int pm3r_vec_write_inputs(const char *path, const pm3r_vec_set *set, size_t record_size,
                          pm3r_vec_to_input_fn to_input, void *ctx);
/* Reads an outputs file of set->n records and runs both comparisons on it (full into *full,
 * fast into *fast, both initialised by the caller). Returns 0, or -1 when the file is missing,
 * short or long (message on stderr). */
int pm3r_vec_read_outputs(const char *path, const pm3r_vec_set *set, size_t record_size,
                          pm3r_vec_from_output_fn from_output, void *ctx, pm3r_vec_cmp *full,
                          pm3r_vec_cmp *fast);

/* The round trip of the raw vector files on the host, for either variant: write_files writes
 * the params and inputs files of set (pm3r_vec_write_files_f32 or _q31); run_files, a stand-in
 * for the QEMU runner, reads them, runs the variant's core on every record, writes the outputs
 * file (record_size bytes a record) and returns the number of records (run_ctx is handed to
 * it); from_output and tol are the variant's. The files are named stem.params.bin,
 * stem.inputs.bin, stem.outputs.bin.
 * Checks that every record came back, that both paths pass the comparator (tables printed) with
 * every step accepted on the full path, and that an emptied outputs file is refused, not
 * judged; then removes the files. Returns 0, or -1 with a message on stderr. */
typedef int (*pm3r_vec_write_files_fn)(const char *params_path, const char *inputs_path,
                                       const pm3r_ref_params *ref, const pm3r_vec_set *set);
typedef size_t (*pm3r_vec_run_files_fn)(const void *run_ctx, const char *params_path,
                                        const char *inputs_path, const char *outputs_path);
int pm3r_vec_files_round_trip(const pm3r_ref_params *ref, const pm3r_vec_set *set,
                              const char *stem, pm3r_vec_write_files_fn write_files,
                              pm3r_vec_run_files_fn run_files, const void *run_ctx,
                              const pm3r_vec_tol *tol,
                              size_t record_size, pm3r_vec_from_output_fn from_output);

/* A variant's side, declared once for both (params_f32.h and params_q31.h expand it with f32
 * and q31): its outputs in the comparator's struct (the fast path fills kinematics, tau and
 * power and zeroes the rest); the raw records of its vector files (the layout above); the
 * converters for pm3r_vec_write_inputs and pm3r_vec_read_outputs (ctx unused; to_input returns
 * nonzero when an input does not fit the variant's format, and a set without a wrench gets a
 * zero one); and the writer of its params file (the raw params struct of ref) and inputs file
 * of set (0, or -1 with a message on stderr). */
#define PM3R_VEC_VARIANT_DECLS(V)                                                                  \
    void pm3r_result_from_full_##V(const pm3r_ff_full_##V *in, pm3r_vec_result *out);              \
    void pm3r_result_from_fast_##V(const pm3r_ff_##V *in, pm3r_vec_result *out);                   \
    typedef struct pm3r_vec_input_##V {                                                            \
        pm3r_setpoint_##V setpoint;                                                                \
        pm3r_wrench_##V wrench;                                                                    \
    } pm3r_vec_input_##V;                                                                          \
    typedef struct pm3r_vec_output_##V {                                                           \
        int32_t status_full;                                                                       \
        pm3r_ff_full_##V full;                                                                     \
        int32_t status_fast;                                                                       \
        pm3r_ff_##V fast;                                                                          \
    } pm3r_vec_output_##V;                                                                         \
    int pm3r_vec_to_input_##V(const pm3r_ref_input *in, int has_wrench, void *record, void *ctx);  \
    int pm3r_vec_from_output_##V(const void *record, int *status_full, pm3r_vec_result *full,      \
                                 int *status_fast, pm3r_vec_result *fast, void *ctx);              \
    int pm3r_vec_write_files_##V(const char *params_path, const char *inputs_path,                 \
                                 const pm3r_ref_params *ref, const pm3r_vec_set *set)

#endif
