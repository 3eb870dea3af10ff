/* vec_case.c: the vector tests' shared cases (see vec_case.h). */
#include "vec_case.h"

#include <setjmp.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "test_main.h"

/* The trajectories' sampling rate (Hz): pm3r_vec_check_trajectory. */
#define RATE_HZ 1000.0

/* Room for one record of either variant, aligned for any of their fields. */
typedef union record_buf {
    max_align_t align;
    unsigned char bytes[PM3R_VEC_CASE_RECORD_MAX];
} record_buf;

static void check_sizes(const pm3r_vec_variant *v)
{
    assert_true(v->input_size <= sizeof(record_buf));
    assert_true(v->output_size <= sizeof(record_buf));
}

/* Runs both paths over the set and feeds both comparators. */
static void run_set(const pm3r_vec_variant *v, const void *core, const pm3r_vec_set *set,
                    pm3r_vec_cmp *full, pm3r_vec_cmp *fast)
{
    check_sizes(v);
    for (size_t k = 0; k < set->n; ++k) {
        record_buf in, out;
        memset(&in, 0, sizeof in);
        memset(&out, 0, sizeof out);
        if (v->to_input(&set->in[k], set->has_wrench, &in, NULL) != 0) {
            fail_msg("%s step %zu: an input does not fit the %s core's format", set->name, k,
                     v->tol->variant);
        }
        v->step(core, &in, set->has_wrench, &out);
        int sf, ss;
        pm3r_vec_result rf, rs;
        assert_int_equal(v->from_output(&out, &sf, &rf, &ss, &rs, NULL), 0);
        pm3r_vec_cmp_step(full, k, sf, sf == 0 ? &rf : NULL);
        pm3r_vec_cmp_step(fast, k, ss, ss == 0 ? &rs : NULL);
    }
}

void pm3r_vec_check_trajectory(const pm3r_vec_fixture *fx, const char *name,
                               const pm3r_vec_wrench *w)
{
    const pm3r_vec_variant *v = fx->v;
    pm3r_vec_set set;
    const int rc = pm3r_vec_build(&fx->ref, name, RATE_HZ, w, &set);
    assert_int_equal(rc, 0);
    assert_true(set.n > 100);
    pm3r_vec_cmp full, fast;
    char label[64];
    snprintf(label, sizeof label, "%s full path", v->tol->variant);
    pm3r_vec_cmp_init(&full, &set, v->tol, 1, label);
    snprintf(label, sizeof label, "%s fast path", v->tol->variant);
    pm3r_vec_cmp_init(&fast, &set, v->tol, 0, label);
    run_set(v, &fx->core, &set, &full, &fast);
    const int full_ok = pm3r_vec_cmp_print(&full, stdout);
    const int fast_ok = pm3r_vec_cmp_print(&fast, stdout);
    /* every step judged or skipped within a band; at least most of them accepted and compared */
    assert_int_equal(full.steps, set.n);
    assert_true(full.accepted + full.refused + full.skipped == set.n);
    assert_true(full.accepted > set.n / 2);
    if (strcmp(name, "singularity_approach") == 0) {
        /* the reason this trajectory exists: the guard must have tripped where the reference
         * says, and the comparison above holds the core to the same steps */
        size_t ref_refusals = 0;
        for (size_t k = 0; k < set.n; ++k) {
            ref_refusals += set.expect[k] == PM3R_REF_ERR_DIRECT_SINGULAR;
        }
        assert_true(ref_refusals > 0);
        assert_true(full.refused > 0 && fast.refused > 0);
    }
    pm3r_vec_free(&set);
    assert_true(full_ok);
    assert_true(fast_ok);
}

size_t pm3r_vec_run_records(const pm3r_vec_variant *v, const void *core, const char *inputs_path,
                            const char *outputs_path)
{
    check_sizes(v);
    FILE *fi = fopen(inputs_path, "rb");
    FILE *fo = fopen(outputs_path, "wb");
    assert_non_null(fi);
    assert_non_null(fo);
    size_t records = 0;
    record_buf in;
    while (fread(&in, 1, v->input_size, fi) == v->input_size) {
        record_buf out;
        memset(&out, 0, sizeof out);
        v->step(core, &in, 1, &out);
        assert_int_equal(fwrite(&out, 1, v->output_size, fo), v->output_size);
        ++records;
    }
    fclose(fi);
    assert_int_equal(fclose(fo), 0);
    return records;
}

void pm3r_vec_read_exact(const char *path, void *data, size_t size)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    assert_int_equal(fread(data, 1, size, f), size);
    assert_int_equal(fgetc(f), EOF);
    fclose(f);
}

void pm3r_vec_check_inertial_wrench(const pm3r_vec_fixture *fx)
{
    const pm3r_vec_wrench w = {
        .force = {40.0, -25.0, 60.0},
        .point = {0.05, -0.03, 0.02},
        .moment = {1.5, -0.8, 0.6},
    };
    pm3r_vec_check_trajectory(fx, "coning", &w);
    pm3r_vec_check_trajectory(fx, "random_sines", &w);
}

void pm3r_vec_test_every_builtin_trajectory(void **state)
{
    const pm3r_vec_fixture *fx = *state;
    const int count = pm3r_ref_trajectory_count();
    assert_true(count >= 5);
    for (int t = 0; t < count; ++t) {
        pm3r_vec_check_trajectory(fx, pm3r_ref_trajectory_name(t), NULL);
    }
}

/* The stand-in for the runner: the raw params file, the core initialised from it, every
 * record run (run_ctx: the variant). */
static size_t run_files(const void *run_ctx, const char *params_path, const char *inputs_path,
                        const char *outputs_path)
{
    const pm3r_vec_variant *v = run_ctx;
    record_buf params;
    assert_true(v->params_size <= sizeof params);
    pm3r_vec_read_exact(params_path, &params, v->params_size);
    union {
        pm3r_instance_f32 f32;
        pm3r_instance_q31 q31;
    } core;
    assert_int_equal(v->init_raw(&core, &params), 0);
    return pm3r_vec_run_records(v, &core, inputs_path, outputs_path);
}

void pm3r_vec_test_vector_files_round_trip(void **state)
{
    const pm3r_vec_fixture *fx = *state;
    const pm3r_vec_wrench w = {.force = {10.0, 0.0, -5.0}, .point = {0.0, 0.04, 0.0},
                               .moment = {0.0, 0.2, 0.0}};
    pm3r_vec_set set;
    assert_int_equal(pm3r_vec_build(&fx->ref, "point_to_point", 200.0, &w, &set), 0);
    const int rc = pm3r_vec_files_round_trip(&fx->ref, &set, fx->file_stem, fx->v->write_files,
                                             run_files, fx->v, fx->v->tol, fx->v->output_size,
                                             fx->v->from_output);
    pm3r_vec_free(&set);
    assert_int_equal(rc, 0);
}

static int setup(void **state, const pm3r_vec_variant *v)
{
    pm3r_vec_fixture *fx = calloc(1, sizeof *fx);
    if (fx == NULL) {
        return -1;
    }
    if (pm3r_vec_load_params(PM3R_TOP, PM3R_VEC_DEFAULT_PARAMS, &fx->ref) != 0
        || v->init_ref(&fx->core, &fx->ref) != 0) {
        free(fx);
        return -1;
    }
    fx->v = v;
    fx->file_stem = pm3r_test_argv0;
    *state = fx;
    return 0;
}

int pm3r_vec_setup_f32(void **state)
{
    return setup(state, &pm3r_vec_variant_f32);
}

int pm3r_vec_setup_q31(void **state)
{
    return setup(state, &pm3r_vec_variant_q31);
}

int pm3r_vec_teardown(void **state)
{
    free(*state);
    return 0;
}

/* Each core from the reference's parameters: the float one by rounding (a machine beyond float
 * leaves the parameters zeroed, which init refuses), the q31 one refusing a value that does not
 * fit its Q format. */
static int init_ref_f32(void *core, const pm3r_ref_params *ref)
{
    pm3r_params_f32 p;
    pm3r_params_f32_from_ref(ref, &p);
    return pm3r_init_f32(core, &p) == PM3R_OK ? 0 : -1;
}

static int init_ref_q31(void *core, const pm3r_ref_params *ref)
{
    pm3r_params_q31 p;
    char err[256];
    if (pm3r_params_q31_from_ref(ref, &p, err, sizeof err) != 0) {
        return -1;
    }
    return pm3r_init_q31(core, &p) == PM3R_OK ? 0 : -1;
}

/* The rest of a variant is the same code in its own types: its step (both paths on one record,
 * as the QEMU runner calls them), its core from the raw params struct, and its table. */
#define PM3R_VEC_VARIANT(V)                                                                    \
    static void step_##V(const void *core, const void *input, int has_wrench, void *output)    \
    {                                                                                          \
        const pm3r_vec_input_##V *in = input;                                                  \
        pm3r_vec_output_##V *out = output;                                                     \
        const pm3r_wrench_##V *ext = has_wrench ? &in->wrench : NULL;                          \
        out->status_full = pm3r_ff_step_full_##V(core, &in->setpoint, ext, &out->full);        \
        out->status_fast = pm3r_ff_step_##V(core, &in->setpoint, ext, &out->fast);             \
    }                                                                                          \
    static int init_raw_##V(void *core, const void *params)                                    \
    {                                                                                          \
        return pm3r_init_##V(core, params) == PM3R_OK ? 0 : -1;                                \
    }                                                                                          \
    const pm3r_vec_variant pm3r_vec_variant_##V = {                                            \
        .tol = &pm3r_vec_tol_##V,                                                              \
        .params_size = sizeof(pm3r_params_##V),                                                \
        .input_size = sizeof(pm3r_vec_input_##V),                                              \
        .output_size = sizeof(pm3r_vec_output_##V),                                            \
        .to_input = pm3r_vec_to_input_##V,                                                     \
        .step = step_##V,                                                                      \
        .from_output = pm3r_vec_from_output_##V,                                               \
        .write_files = pm3r_vec_write_files_##V,                                               \
        .init_ref = init_ref_##V,                                                              \
        .init_raw = init_raw_##V,                                                              \
    }

PM3R_VEC_VARIANT(f32);
PM3R_VEC_VARIANT(q31);
