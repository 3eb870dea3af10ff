/* vec_case.c: the vector tests' shared cases (see vec_case.h). */
#include "vec_case.h"

#include <setjmp.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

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

void pm3r_vec_check_trajectory(const pm3r_vec_variant *v, const void *core,
                               const pm3r_ref_params *ref, const char *name, double rate,
                               const pm3r_vec_wrench *w)
{
    pm3r_vec_set set;
    const int rc = pm3r_vec_build(ref, name, rate, w, &set);
    assert_int_equal(rc, 0);
    assert_true(set.n > 100);
    pm3r_vec_cmp full, fast;
    char label[64];
    snprintf(label, sizeof label, "%s full path", v->tol->variant);
    pm3r_vec_cmp_init(&full, &set, v->tol, 1, label);
    snprintf(label, sizeof label, "%s fast path", v->tol->variant);
    pm3r_vec_cmp_init(&fast, &set, v->tol, 0, label);
    run_set(v, core, &set, &full, &fast);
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
