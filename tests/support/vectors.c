/* vectors.c: golden vectors from the reference and the comparator (see vectors.h). */
#include "vectors.h"

#include "pm3r_goals.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The tolerances and guard bands of each variant: goals.toml's [tolerance.f32] and
 * [tolerance.q31] (hil/src/pm3r_hil/data/goals.toml says what each is and why), through the
 * header tools/gen_goals.py writes from it at build time. */
#define VEC_TOL(name, V)                                            \
    {                                                               \
        .variant = name,                                            \
        .q_abs = PM3R_GOAL_TOLERANCE_##V##_Q_ABS_M,                 \
        .kin_rel = PM3R_GOAL_TOLERANCE_##V##_KIN_REL,               \
        .tau_rel = PM3R_GOAL_TOLERANCE_##V##_TAU_REL,               \
        .band_q = PM3R_GOAL_TOLERANCE_##V##_BAND_Q_M,               \
        .band_index = PM3R_GOAL_TOLERANCE_##V##_BAND_INDEX,         \
        .band_input_rel = PM3R_GOAL_TOLERANCE_##V##_BAND_INPUT_REL, \
    }
const pm3r_vec_tol pm3r_vec_tol_f32 = VEC_TOL("f32", F32);
const pm3r_vec_tol pm3r_vec_tol_q31 = VEC_TOL("q31", Q31);

int pm3r_vec_load_params(const char *top, const char *path, pm3r_ref_params *params)
{
    char full[1024];
    if (top != NULL) {
        snprintf(full, sizeof full, "%s/%s", top, path);
    } else {
        snprintf(full, sizeof full, "%s", path);
    }
    char err[512];
    const int rc = pm3r_ref_params_load(full, params, err, sizeof err);
    if (rc != 0) {
        fprintf(stderr, "vectors: cannot load %s: %s\n", full, err);
    }
    return rc;
}

/* ||x| - lim| / lim over the components of v, and whether one is beyond the limit. */
static double limit_margin(const double v[3], double lim, int *beyond)
{
    double m = HUGE_VAL;
    for (int k = 0; k < 3; ++k) {
        const double a = fabs(v[k]);
        if (a > lim) {
            *beyond = 1;
        }
        const double d = fabs(a - lim) / lim;
        m = d < m ? d : m;
    }
    return m;
}

static int input_finite(const pm3r_ref_input *in)
{
    const double *groups[] = { in->phi, in->dphi, in->ddphi, in->dddphi,
                               in->force, in->point, in->moment };
    for (size_t g = 0; g < sizeof groups / sizeof groups[0]; ++g) {
        for (int k = 0; k < 3; ++k) {
            if (!isfinite(groups[g][k])) {
                return 0;
            }
        }
    }
    return 1;
}

int pm3r_vec_expected(const pm3r_ref_params *params, const pm3r_ref_input *in,
                      pm3r_ref_output *out, pm3r_vec_margin *margin)
{
    const pm3r_ref_limits *L = &params->limits;
    int beyond = 0;
    /* Each input group against its limit. */
    const double *group[7] = {in->phi, in->dphi, in->ddphi, in->dddphi, in->force, in->point, in->moment};
    const double limit[7] = {L->phi_max,   L->dphi_max,  L->ddphi_max, L->dddphi_max,
                             L->force_max, L->point_max, L->moment_max};
    double mi = HUGE_VAL;
    for (int g = 0; g < 7; ++g) {
        const double m = limit_margin(group[g], limit[g], &beyond);
        mi = m < mi ? m : mi;
    }
    margin->input_rel = mi;
    margin->q = HUGE_VAL;
    margin->inverse = HUGE_VAL;
    margin->direct = HUGE_VAL;

    const int rc = pm3r_ref_evaluate(params, PM3R_REF_MAP_EXACT, in, out, NULL, 0);
    if (rc != 0) {
        memset(out, 0, sizeof *out);
        if (!input_finite(in)) {
            return PM3R_REF_ERR_NOT_FINITE;
        }
        return beyond ? PM3R_REF_ERR_INPUT_LIMIT : rc;
    }
    for (int i = 0; i < PM3R_VEC_CHAINS; ++i) {
        const double d0 = fabs(out->q[i] - params->chain[i].stroke_min);
        const double d1 = fabs(out->q[i] - params->chain[i].stroke_max);
        const double d = d0 < d1 ? d0 : d1;
        margin->q = d < margin->q ? d : margin->q;
    }
    margin->inverse = fabs(out->inverse_index - L->inverse_index_min);
    margin->direct = fabs(out->direct_index - L->direct_index_min);
    return out->guard;
}

void pm3r_vec_free(pm3r_vec_set *set)
{
    free(set->in);
    free(set->ref);
    free(set->expect);
    free(set->margin);
    memset(set, 0, sizeof *set);
}

int pm3r_vec_build(const pm3r_ref_params *params, const char *name, double rate,
                   const pm3r_vec_wrench *wrench, pm3r_vec_set *set)
{
    memset(set, 0, sizeof *set);
    if (!(rate > 0.0)) {
        fprintf(stderr, "vectors: rate must be positive\n");
        return PM3R_REF_ERR_ARG;
    }
    char err[512];
    pm3r_ref_trajectory *traj = NULL;
    int rc = pm3r_ref_trajectory_new(name, &traj, err, sizeof err);
    if (rc != 0) {
        fprintf(stderr, "vectors: trajectory %s: %s\n", name, err);
        return rc;
    }
    const double duration = pm3r_ref_trajectory_duration(traj);
    const size_t n = (size_t)floor(duration * rate + 1e-9) + 1u;
    snprintf(set->name, sizeof set->name, "%s", name);
    set->has_wrench = wrench != NULL;
    set->rate = rate;
    set->in = calloc(n, sizeof *set->in);
    set->ref = calloc(n, sizeof *set->ref);
    set->expect = calloc(n, sizeof *set->expect);
    set->margin = calloc(n, sizeof *set->margin);
    if (set->in == NULL || set->ref == NULL || set->expect == NULL || set->margin == NULL) {
        pm3r_ref_trajectory_free(traj);
        fprintf(stderr, "vectors: out of memory for %zu steps\n", n);
        return PM3R_REF_ERR_ARG;
    }
    set->n = n;
    for (size_t k = 0; k < n; ++k) {
        pm3r_ref_input *in = &set->in[k];
        rc = pm3r_ref_trajectory_sample(traj, (double)k / rate, in->phi, in->dphi, in->ddphi,
                                        in->dddphi);
        if (rc != 0) {
            pm3r_ref_trajectory_free(traj);
            fprintf(stderr, "vectors: trajectory %s: sample %zu failed (%d)\n", name, k, rc);
            return rc;
        }
        if (wrench != NULL) {
            memcpy(in->force, wrench->force, sizeof in->force);
            memcpy(in->point, wrench->point, sizeof in->point);
            memcpy(in->moment, wrench->moment, sizeof in->moment);
        }
        set->expect[k] = pm3r_vec_expected(params, in, &set->ref[k], &set->margin[k]);
    }
    pm3r_ref_trajectory_free(traj);
    return 0;
}

static const char *const cause_names[PM3R_VEC_CAUSES] = { "acc", "vel", "grav", "ext" };
static const char *const body_names[PM3R_VEC_BODIES] = { "platform", "strut", "slider",
                                                          "screw", "rotor", "ext" };

/* Row names live as long as the program: built once into this table. */
static char row_names[PM3R_VEC_ROWS][32];

static void name_rows(void)
{
    snprintf(row_names[PM3R_VEC_ROW_Q], 32, "q");
    snprintf(row_names[PM3R_VEC_ROW_QD], 32, "qd");
    snprintf(row_names[PM3R_VEC_ROW_QDD], 32, "qdd");
    snprintf(row_names[PM3R_VEC_ROW_QDDD], 32, "qddd");
    snprintf(row_names[PM3R_VEC_ROW_INV_INDEX], 32, "inverse_index");
    snprintf(row_names[PM3R_VEC_ROW_DIR_INDEX], 32, "direct_index");
    snprintf(row_names[PM3R_VEC_ROW_TAU], 32, "tau");
    for (int c = 0; c < PM3R_VEC_CAUSES; ++c) {
        snprintf(row_names[PM3R_VEC_ROW_TAU_CAUSE + c], 32, "tau_cause[%s]", cause_names[c]);
    }
    for (int b = 0; b < PM3R_VEC_BODIES; ++b) {
        snprintf(row_names[PM3R_VEC_ROW_TAU_BODY + b], 32, "tau_body[%s]", body_names[b]);
    }
    snprintf(row_names[PM3R_VEC_ROW_POWER], 32, "power");
    snprintf(row_names[PM3R_VEC_ROW_POWER_CAUSE], 32, "power_cause[*]");
    snprintf(row_names[PM3R_VEC_ROW_POWER_BODY], 32, "power_body[*]");
}

static double peak3(double peak, const double v[3])
{
    for (int i = 0; i < 3; ++i) {
        peak = fabs(v[i]) > peak ? fabs(v[i]) : peak;
    }
    return peak;
}

void pm3r_vec_cmp_init(pm3r_vec_cmp *cmp, const pm3r_vec_set *set, const pm3r_vec_tol *tol,
                       int parts, const char *label)
{
    memset(cmp, 0, sizeof *cmp);
    name_rows();
    cmp->set = set;
    cmp->tol = *tol;
    cmp->parts = parts;
    snprintf(cmp->label, sizeof cmp->label, "%s", label);
    for (size_t k = 0; k < set->n; ++k) {
        if (set->expect[k] != 0) {
            continue;
        }
        const pm3r_ref_output *r = &set->ref[k];
        cmp->peak_qd = peak3(cmp->peak_qd, r->qd);
        cmp->peak_qdd = peak3(cmp->peak_qdd, r->qdd);
        cmp->peak_qddd = peak3(cmp->peak_qddd, r->qddd);
        cmp->peak_tau = peak3(cmp->peak_tau, r->tau);
        cmp->peak_dtheta = peak3(cmp->peak_dtheta, r->dtheta);
    }
    const double tau_b = tol->tau_rel * cmp->peak_tau;
    const double pow_b = (tol->tau_rel + tol->kin_rel) * cmp->peak_tau * cmp->peak_dtheta;
    for (int j = 0; j < PM3R_VEC_ROWS; ++j) {
        pm3r_vec_row *row = &cmp->row[j];
        row->name = row_names[j];
        row->judged = 1;
        if (j >= PM3R_VEC_ROW_TAU && j < PM3R_VEC_ROW_POWER) {
            row->unit = "N*m";
            row->bound = tau_b;
        } else if (j >= PM3R_VEC_ROW_POWER) {
            row->unit = "W";
            row->bound = pow_b;
        }
    }
    cmp->row[PM3R_VEC_ROW_Q].unit = "m";
    cmp->row[PM3R_VEC_ROW_Q].bound = tol->q_abs;
    cmp->row[PM3R_VEC_ROW_QD].unit = "m/s";
    cmp->row[PM3R_VEC_ROW_QD].bound = tol->kin_rel * cmp->peak_qd;
    cmp->row[PM3R_VEC_ROW_QDD].unit = "m/s^2";
    cmp->row[PM3R_VEC_ROW_QDD].bound = tol->kin_rel * cmp->peak_qdd;
    cmp->row[PM3R_VEC_ROW_QDDD].unit = "m/s^3";
    cmp->row[PM3R_VEC_ROW_QDDD].bound = tol->kin_rel * cmp->peak_qddd;
    for (int j = PM3R_VEC_ROW_INV_INDEX; j <= PM3R_VEC_ROW_DIR_INDEX; ++j) {
        cmp->row[j].unit = "1";
        cmp->row[j].bound = 0.0;
        cmp->row[j].judged = 0;
    }
    if (!parts) {
        for (int j = PM3R_VEC_ROW_TAU_CAUSE; j < PM3R_VEC_ROWS; ++j) {
            if (j != PM3R_VEC_ROW_POWER) {
                cmp->row[j].judged = 0;
            }
        }
    }
}

static void track(pm3r_vec_row *row, double cand, double ref, size_t k, int chain)
{
    const double e = fabs(cand - ref);
    /* a NaN error counts as infinitely bad */
    const double err = isnan(e) ? HUGE_VAL : e;
    if (err > row->worst) {
        row->worst = err;
        row->worst_step = k;
        row->worst_chain = chain;
    }
}

static int near_threshold(const pm3r_vec_tol *tol, const pm3r_vec_margin *m)
{
    return m->input_rel < tol->band_input_rel || m->q < tol->band_q
        || m->inverse < tol->band_index || m->direct < tol->band_index;
}

void pm3r_vec_cmp_step(pm3r_vec_cmp *cmp, size_t k, int status, const pm3r_vec_result *res)
{
    const pm3r_vec_set *set = cmp->set;
    const int expect = set->expect[k];
    cmp->steps++;
    if (near_threshold(&cmp->tol, &set->margin[k]) && status != expect) {
        cmp->skipped++;
        return;
    }
    if (status != expect) {
        if (cmp->status_mismatch == 0) {
            cmp->first_mismatch = k;
            cmp->first_mismatch_status = status;
            cmp->first_mismatch_expect = expect;
        }
        cmp->status_mismatch++;
        return;
    }
    if (status != 0) {
        cmp->refused++;
        return;
    }
    cmp->accepted++;
    const pm3r_ref_output *r = &set->ref[k];
    for (int i = 0; i < PM3R_VEC_CHAINS; ++i) {
        track(&cmp->row[PM3R_VEC_ROW_Q], res->q[i], r->q[i], k, i);
        track(&cmp->row[PM3R_VEC_ROW_QD], res->qd[i], r->qd[i], k, i);
        track(&cmp->row[PM3R_VEC_ROW_QDD], res->qdd[i], r->qdd[i], k, i);
        track(&cmp->row[PM3R_VEC_ROW_QDDD], res->qddd[i], r->qddd[i], k, i);
        track(&cmp->row[PM3R_VEC_ROW_TAU], res->tau[i], r->tau[i], k, i);
        track(&cmp->row[PM3R_VEC_ROW_POWER], res->power[i], r->power[i], k, i);
        if (!cmp->parts) {
            continue;
        }
        for (int c = 0; c < PM3R_VEC_CAUSES; ++c) {
            track(&cmp->row[PM3R_VEC_ROW_TAU_CAUSE + c], res->tau_cause[c][i], r->tau_cause[c][i], k, i);
            track(&cmp->row[PM3R_VEC_ROW_POWER_CAUSE], res->power_cause[c][i], r->power_cause[c][i], k, i);
        }
        for (int b = 0; b < PM3R_VEC_BODIES; ++b) {
            track(&cmp->row[PM3R_VEC_ROW_TAU_BODY + b], res->tau_body[b][i], r->tau_body[b][i], k, i);
            track(&cmp->row[PM3R_VEC_ROW_POWER_BODY], res->power_body[b][i], r->power_body[b][i], k, i);
        }
    }
    track(&cmp->row[PM3R_VEC_ROW_INV_INDEX], res->inverse_index, r->inverse_index, k, -1);
    track(&cmp->row[PM3R_VEC_ROW_DIR_INDEX], res->direct_index, r->direct_index, k, -1);
}

int pm3r_vec_cmp_passed(const pm3r_vec_cmp *cmp)
{
    if (cmp->status_mismatch != 0 || cmp->steps != cmp->set->n) {
        return 0;
    }
    for (int j = 0; j < PM3R_VEC_ROWS; ++j) {
        if (cmp->row[j].judged && !(cmp->row[j].worst <= cmp->row[j].bound)) {
            return 0;
        }
    }
    return 1;
}

int pm3r_vec_cmp_print(const pm3r_vec_cmp *cmp, FILE *f)
{
    const pm3r_vec_set *set = cmp->set;
    const int passed = pm3r_vec_cmp_passed(cmp);
    fprintf(f, "\n%s on %s%s (%s tolerances): %zu of %zu steps seen at %g Hz; %zu accepted and "
               "%zu refused as the reference says, %zu skipped within a band of a threshold, "
               "%zu status mismatches\n",
            cmp->label, set->name, set->has_wrench ? " with a wrench" : "", cmp->tol.variant,
            cmp->steps, set->n, set->rate, cmp->accepted, cmp->refused, cmp->skipped,
            cmp->status_mismatch);
    if (cmp->status_mismatch != 0) {
        fprintf(f, "  first mismatch at step %zu (t = %.6f s): status %d, expected %d\n",
                cmp->first_mismatch, (double)cmp->first_mismatch / set->rate,
                cmp->first_mismatch_status, cmp->first_mismatch_expect);
    }
    fprintf(f, "  peaks: |qd| %.4g m/s, |qdd| %.4g m/s^2, |qddd| %.4g m/s^3, |tau| %.4g N*m, "
               "|dtheta| %.4g rad/s\n",
            cmp->peak_qd, cmp->peak_qdd, cmp->peak_qddd, cmp->peak_tau, cmp->peak_dtheta);
    fprintf(f, "  %-20s %-6s %12s %8s %6s %12s %8s  %s\n", "quantity", "unit", "worst", "step",
            "chain", "bound", "ratio", "verdict");
    for (int j = 0; j < PM3R_VEC_ROWS; ++j) {
        const pm3r_vec_row *row = &cmp->row[j];
        if (!cmp->parts && row->judged == 0 && j > PM3R_VEC_ROW_DIR_INDEX) {
            continue;
        }
        const double ratio = row->bound > 0.0 ? row->worst / row->bound : 0.0;
        fprintf(f, "  %-20s %-6s %12.3e %8zu %6d %12.3e %8.3f  %s\n", row->name, row->unit,
                row->worst, row->worst_step, row->worst_chain + 1, row->bound, ratio,
                !row->judged ? "(reported)" : row->worst <= row->bound ? "ok" : "FAIL");
    }
    fprintf(f, "  => %s\n", passed ? "pass" : "FAIL");
    return passed;
}

int pm3r_vec_write_raw(const char *path, const void *data, size_t size)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL) {
        fprintf(stderr, "vectors: cannot write %s\n", path);
        return -1;
    }
    const size_t put = fwrite(data, 1, size, f);
    const int closed = fclose(f);
    if (put != size || closed != 0) {
        fprintf(stderr, "vectors: short write to %s\n", path);
        return -1;
    }
    return 0;
}

int pm3r_vec_write_inputs(const char *path, const pm3r_vec_set *set, size_t record_size,
                          pm3r_vec_to_input_fn to_input, void *ctx)
{
    unsigned char *rec = calloc(1, record_size);
    FILE *f = rec != NULL ? fopen(path, "wb") : NULL;
    if (f == NULL) {
        free(rec);
        fprintf(stderr, "vectors: cannot write %s\n", path);
        return -1;
    }
    int rc = 0;
    for (size_t k = 0; k < set->n && rc == 0; ++k) {
        memset(rec, 0, record_size);
        if (to_input(&set->in[k], set->has_wrench, rec, ctx) != 0) {
            fprintf(stderr, "vectors: %s: input %zu cannot be converted\n", path, k);
            rc = -1;
        } else if (fwrite(rec, 1, record_size, f) != record_size) {
            fprintf(stderr, "vectors: short write to %s\n", path);
            rc = -1;
        }
    }
    if (fclose(f) != 0) {
        rc = -1;
    }
    free(rec);
    return rc;
}

int pm3r_vec_read_outputs(const char *path, const pm3r_vec_set *set, size_t record_size,
                          pm3r_vec_from_output_fn from_output, void *ctx, pm3r_vec_cmp *full,
                          pm3r_vec_cmp *fast)
{
    FILE *f = fopen(path, "rb");
    unsigned char *rec = malloc(record_size + 1u);
    if (f == NULL || rec == NULL) {
        if (f != NULL) {
            fclose(f);
        }
        free(rec);
        fprintf(stderr, "vectors: cannot read %s\n", path);
        return -1;
    }
    int rc = 0;
    for (size_t k = 0; k < set->n; ++k) {
        if (fread(rec, 1, record_size, f) != record_size) {
            fprintf(stderr, "vectors: %s holds %zu records, expected %zu\n", path, k, set->n);
            rc = -1;
            break;
        }
        int status_full = 0, status_fast = 0;
        pm3r_vec_result res_full, res_fast;
        memset(&res_full, 0, sizeof res_full);
        memset(&res_fast, 0, sizeof res_fast);
        if (from_output(rec, &status_full, &res_full, &status_fast, &res_fast, ctx) != 0) {
            fprintf(stderr, "vectors: %s: record %zu cannot be converted\n", path, k);
            rc = -1;
            break;
        }
        pm3r_vec_cmp_step(full, k, status_full, &res_full);
        pm3r_vec_cmp_step(fast, k, status_fast, &res_fast);
    }
    if (rc == 0 && fread(rec, 1, 1, f) != 0) {
        fprintf(stderr, "vectors: %s holds more than %zu records\n", path, set->n);
        rc = -1;
    }
    fclose(f);
    free(rec);
    return rc;
}

int pm3r_vec_files_round_trip(const pm3r_ref_params *ref, const pm3r_vec_set *set,
                              const char *stem, pm3r_vec_write_files_fn write_files,
                              pm3r_vec_run_files_fn run_files, const void *run_ctx,
                              const pm3r_vec_tol *tol, size_t record_size,
                              pm3r_vec_from_output_fn from_output)
{
    char params_path[1024], inputs_path[1024], outputs_path[1024];
    snprintf(params_path, sizeof params_path, "%s.params.bin", stem);
    snprintf(inputs_path, sizeof inputs_path, "%s.inputs.bin", stem);
    snprintf(outputs_path, sizeof outputs_path, "%s.outputs.bin", stem);
    if (write_files(params_path, inputs_path, ref, set) != 0) {
        fprintf(stderr, "vectors: round trip: the %s files were not written\n", tol->variant);
        return -1;
    }
    const size_t records = run_files(run_ctx, params_path, inputs_path, outputs_path);
    if (records != set->n) {
        fprintf(stderr, "vectors: round trip: %zu records run, expected %zu\n", records, set->n);
        return -1;
    }

    pm3r_vec_cmp full, fast;
    char label[96];
    snprintf(label, sizeof label, "%s full path via vector files", tol->variant);
    pm3r_vec_cmp_init(&full, set, tol, 1, label);
    snprintf(label, sizeof label, "%s fast path via vector files", tol->variant);
    pm3r_vec_cmp_init(&fast, set, tol, 0, label);
    if (pm3r_vec_read_outputs(outputs_path, set, record_size, from_output, NULL, &full, &fast)
        != 0) {
        fprintf(stderr, "vectors: round trip: the outputs file was refused\n");
        return -1;
    }
    const int ok = pm3r_vec_cmp_print(&full, stdout) & pm3r_vec_cmp_print(&fast, stdout);
    if (full.accepted != set->n) {
        fprintf(stderr, "vectors: round trip: the full path accepted %zu of %zu steps\n",
                full.accepted, set->n);
        return -1;
    }

    /* a truncated outputs file is refused, not judged on what is there */
    const unsigned char none = 0;
    if (pm3r_vec_write_raw(outputs_path, &none, 0) != 0) {
        return -1;
    }
    pm3r_vec_cmp_init(&full, set, tol, 1, "empty");
    pm3r_vec_cmp_init(&fast, set, tol, 0, "empty");
    if (pm3r_vec_read_outputs(outputs_path, set, record_size, from_output, NULL, &full, &fast)
            != -1
        || pm3r_vec_cmp_passed(&full)) {
        fprintf(stderr, "vectors: round trip: an empty outputs file was not refused\n");
        return -1;
    }
    remove(params_path);
    remove(inputs_path);
    remove(outputs_path);
    if (!ok) {
        fprintf(stderr, "vectors: round trip: a path failed the comparator\n");
        return -1;
    }
    return 0;
}
