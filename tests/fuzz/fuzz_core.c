/* fuzz_core.c: both cores' step functions (pm3r_core_f32.h, pm3r_core_q31.h) on arbitrary
 * setpoints and wrenches, on the default machine or one changed by the input (gravity in any
 * direction, other leads, other strut masses).
 *
 * Input: a header byte (bit 0 the q31 core; bits 1-3 which machine changes follow: 3 bytes of
 * gravity direction, 3 lead scales, 3 strut mass scales), then calls, each a byte (bit 0 raw
 * values, else scaled within the limits; bit 1 a wrench; bit 2 scaled up to 1.25 times past the
 * limits) and its values: 12 of the setpoint, 9 of the wrench if any (4 raw bytes, or 2 scaled).
 *
 * Invariants. init either accepts or leaves its instance untouched. Each call runs the fast
 * and the full step on the same input, into outputs pre-filled with a sentinel: both give the
 * same status; a refusal is one of the documented codes, with the output untouched; an
 * acceptance (f32) has every value finite, q within its stroke and both indices at or above
 * their thresholds and at most 1, the decompositions summing to the total (within float
 * roundings); (q31) the same ranges in the Q formats, the decompositions
 * summing exactly, no power below -INT32_MAX, the fast path's kinematics identical to the
 * full one's; in both, the fast path's torque within twice the variant's tolerance of the full
 * one's (each is held to it against the reference). */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_common.h"
#include "pm3r/pm3r_core_f32.h"
#include "pm3r/pm3r_core_q31.h"
#include "pm3r/pm3r_drive.h"

#define SENTINEL 0xA5

static int untouched(const void *p, size_t n)
{
    const uint8_t *b = p;
    for (size_t i = 0; i < n; ++i) {
        if (b[i] != SENTINEL) {
            return 0;
        }
    }
    return 1;
}

static int known_refusal(pm3r_status rc, int q31)
{
    switch (rc) {
    case PM3R_ERR_NOT_FINITE:
        return !q31;
    case PM3R_ERR_INPUT_LIMIT:
    case PM3R_ERR_UNREACHABLE:
    case PM3R_ERR_STROKE:
    case PM3R_ERR_INVERSE_SINGULAR:
    case PM3R_ERR_DIRECT_SINGULAR:
        return 1;
    case PM3R_ERR_OVERFLOW:
        return q31;
    default:
        return 0;
    }
}

/* The machine of the input: the default one, changed as the header says. */
static void machine_of(fuzz_reader *r, uint8_t head, pm3r_machine *m)
{
    const pm3r_machine_entry *e = pm3r_machine_by_name("default");
    FUZZ_CHECK(e != NULL, "no default machine");
    *m = e->machine;
    if (head & 0x02u) {
        /* Gravity of 0 to 1.7 g in any direction. */
        for (int k = 0; k < 3; ++k) {
            m->gravity[k] = 9.81 * (double)(int8_t)fuzz_u8(r) / 127.0;
        }
    }
    if (head & 0x04u) {
        for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
            m->chain[i].lead *= ldexp(1.0, fuzz_u8(r) % 7 - 3); /* 1/8 .. 8 times */
        }
    }
    if (head & 0x08u) {
        for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
            m->chain[i].strut_mass *= 0.25 + (double)fuzz_u8(r) / 64.0; /* 0.25 .. 4.2 times */
        }
    }
}

static float f32_value(fuzz_reader *r, uint8_t op, float limit)
{
    if (op & 1u) {
        const uint32_t u = fuzz_u32(r);
        float f;
        memcpy(&f, &u, sizeof f);
        return f;
    }
    const float scale = (op & 4u) ? 1.25f : 1.0f;
    return limit * scale * (float)fuzz_i16(r) / 32767.0f;
}

static int32_t q31_value(fuzz_reader *r, uint8_t op, int32_t limit)
{
    if (op & 1u) {
        return fuzz_i32(r);
    }
    const int64_t v = (int64_t)fuzz_scaled(r, limit) * ((op & 4u) ? 5 : 4) / 4;
    return v < INT32_MIN ? INT32_MIN : v > INT32_MAX ? INT32_MAX : (int32_t)v;
}

static void all_finite(const float *v, size_t n, const char *what)
{
    for (size_t i = 0; i < n; ++i) {
        FUZZ_CHECK(isfinite(v[i]), "%s[%zu] = %g", what, i, (double)v[i]);
    }
}

/* |total - sum of parts| within float roundings of the parts' size, and a floor of 1e-6 (N*m,
 * W) for totals that cancel. */
static void sums_to(const float *parts, size_t n, size_t stride, float total, const char *what)
{
    double sum = 0.0, size = fabs((double)total);
    for (size_t k = 0; k < n; ++k) {
        sum += (double)parts[k * stride];
        size += fabs((double)parts[k * stride]);
    }
    FUZZ_CHECK(fabs(sum - (double)total) <= 1e-4 * size + 1e-6, "%s: parts sum to %.9g, total %.9g", what,
               sum, (double)total);
}

static void check_kin_f32(const pm3r_params_f32 *p, const pm3r_kin_f32 *k)
{
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        FUZZ_CHECK(k->q[i] >= p->chain[i].stroke_min && k->q[i] <= p->chain[i].stroke_max,
                   "q[%d] = %g outside the stroke", i, (double)k->q[i]);
    }
    FUZZ_CHECK(k->inverse_index >= p->limits.inverse_index_min && k->inverse_index <= 1.0f + 1e-5f,
               "inverse index %g", (double)k->inverse_index);
    FUZZ_CHECK(k->direct_index >= p->limits.direct_index_min && k->direct_index <= 1.0f + 1e-5f,
               "direct index %g", (double)k->direct_index);
}

static void call_f32(const pm3r_instance_f32 *S, const pm3r_params_f32 *p, fuzz_reader *r, uint8_t op)
{
    const pm3r_limits_f32 *l = &p->limits;
    pm3r_setpoint_f32 sp;
    const float lim[4] = {l->phi_max, l->dphi_max, l->ddphi_max, l->dddphi_max};
    float *dst[4] = {sp.phi, sp.dphi, sp.ddphi, sp.dddphi};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            dst[q][i] = f32_value(r, op, lim[q]);
        }
    }
    pm3r_wrench_f32 w;
    memset(&w, 0, sizeof w);
    for (int i = 0; i < 3 && (op & 2u); ++i) {
        w.force[i] = f32_value(r, op, l->force_max);
        w.point[i] = f32_value(r, op, l->point_max);
        w.moment[i] = f32_value(r, op, l->moment_max);
    }
    const pm3r_wrench_f32 *ext = (op & 2u) ? &w : NULL;
    pm3r_ff_f32 fast;
    pm3r_ff_full_f32 full;
    memset(&fast, SENTINEL, sizeof fast);
    memset(&full, SENTINEL, sizeof full);
    const pm3r_status rf = pm3r_ff_step_f32(S, &sp, ext, &fast);
    const pm3r_status rF = pm3r_ff_step_full_f32(S, &sp, ext, &full);
    FUZZ_CHECK(rf == rF, "fast %d, full %d", (int)rf, (int)rF);
    if (rf != PM3R_OK) {
        FUZZ_CHECK(known_refusal(rf, 0), "status %d", (int)rf);
        FUZZ_CHECK(untouched(&fast, sizeof fast) && untouched(&full, sizeof full), "refusal %d wrote its output",
                   (int)rf);
        return;
    }
    all_finite((const float *)&fast, sizeof fast / sizeof(float), "fast");
    all_finite((const float *)&full, sizeof full / sizeof(float), "full");
    check_kin_f32(p, &fast.kin);
    check_kin_f32(p, &full.kin);
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        sums_to(&full.tau_cause[0][i], PM3R_NUM_CAUSES, 3, full.tau[i], "tau by cause");
        sums_to(&full.tau_body[0][i], PM3R_NUM_BODIES, 3, full.tau[i], "tau by body");
        sums_to(&full.power_cause[0][i], PM3R_NUM_CAUSES, 3, full.power[i], "power by cause");
        sums_to(&full.power_body[0][i], PM3R_NUM_BODIES, 3, full.power[i], "power by body");
        double size = 0.0;
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            size += fabs((double)full.tau_cause[c][i]);
        }
        /* Each path is held to the f32 tolerance of tau, 1e-4 of the torque: the two within
         * twice that of each other, and a floor of 1 uN*m for totals that cancel. */
        FUZZ_CHECK(fabs((double)fast.tau[i] - (double)full.tau[i]) <= 2e-4 * size + 1e-6,
                   "tau[%d]: fast %.9g, full %.9g", i, (double)fast.tau[i], (double)full.tau[i]);
    }
}

static void check_kin_q31(const pm3r_params_q31 *p, const pm3r_kin_q31 *k)
{
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        FUZZ_CHECK(k->q[i] >= p->chain[i].stroke_min && k->q[i] <= p->chain[i].stroke_max,
                   "q[%d] = %d outside the stroke", i, (int)k->q[i]);
    }
    const int32_t one = INT32_C(1) << PM3R_QF_UNIT;
    FUZZ_CHECK(k->inverse_index >= p->limits.inverse_index_min && k->inverse_index <= one,
               "inverse index %d", (int)k->inverse_index);
    FUZZ_CHECK(k->direct_index >= p->limits.direct_index_min && k->direct_index <= one,
               "direct index %d", (int)k->direct_index);
}

static void sums_exactly(const int32_t *parts, size_t n, int32_t total, const char *what)
{
    int64_t sum = 0;
    for (size_t k = 0; k < n; ++k) {
        sum += parts[k * 3u];
    }
    FUZZ_CHECK(sum == total, "%s: parts sum to %lld, total %d", what, (long long)sum, (int)total);
}

static void call_q31(const pm3r_instance_q31 *S, const pm3r_params_q31 *p, fuzz_reader *r, uint8_t op)
{
    const pm3r_limits_q31 *l = &p->limits;
    pm3r_setpoint_q31 sp;
    const int32_t lim[4] = {l->phi_max, l->dphi_max, l->ddphi_max, l->dddphi_max};
    int32_t *dst[4] = {sp.phi, sp.dphi, sp.ddphi, sp.dddphi};
    for (int q = 0; q < 4; ++q) {
        for (int i = 0; i < 3; ++i) {
            dst[q][i] = q31_value(r, op, lim[q]);
        }
    }
    pm3r_wrench_q31 w;
    memset(&w, 0, sizeof w);
    for (int i = 0; i < 3 && (op & 2u); ++i) {
        w.force[i] = q31_value(r, op, l->force_max);
        w.point[i] = q31_value(r, op, l->point_max);
        w.moment[i] = q31_value(r, op, l->moment_max);
    }
    const pm3r_wrench_q31 *ext = (op & 2u) ? &w : NULL;
    pm3r_ff_q31 fast;
    pm3r_ff_full_q31 full;
    memset(&fast, SENTINEL, sizeof fast);
    memset(&full, SENTINEL, sizeof full);
    const pm3r_status rf = pm3r_ff_step_q31(S, &sp, ext, &fast);
    const pm3r_status rF = pm3r_ff_step_full_q31(S, &sp, ext, &full);
    FUZZ_CHECK(rf == rF, "fast %d, full %d", (int)rf, (int)rF);
    if (rf != PM3R_OK) {
        FUZZ_CHECK(known_refusal(rf, 1), "status %d", (int)rf);
        FUZZ_CHECK(untouched(&fast, sizeof fast) && untouched(&full, sizeof full), "refusal %d wrote its output",
                   (int)rf);
        return;
    }
    check_kin_q31(p, &fast.kin);
    check_kin_q31(p, &full.kin);
    FUZZ_CHECK(memcmp(&fast.kin, &full.kin, sizeof fast.kin) == 0, "fast and full kinematics differ");
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        /* Each path is held to the q31 tolerance of tau against the reference, 1e-3 of the
         * torque (tests/support/vectors.c): so the two within twice that of each other, taken
         * of the parts' size, plus 16 LSB for totals that cancel. */
        const int64_t apart = llabs((int64_t)fast.tau[i] - full.tau[i]);
        int64_t size = 0;
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            size += llabs((int64_t)full.tau_cause[c][i]);
        }
        FUZZ_CHECK(apart <= 16 + size / 500, "tau[%d]: fast %d, full %d (parts' size %lld)", i, (int)fast.tau[i],
                   (int)full.tau[i], (long long)size);
        sums_exactly(&full.tau_cause[0][i], PM3R_NUM_CAUSES, full.tau[i], "tau by cause");
        sums_exactly(&full.tau_body[0][i], PM3R_NUM_BODIES, full.tau[i], "tau by body");
        FUZZ_CHECK(full.tau_cause[PM3R_CAUSE_EXT][i] == full.tau_body[PM3R_BODY_EXT][i], "external parts differ");
        FUZZ_CHECK(fast.power[i] != INT32_MIN && full.power[i] != INT32_MIN, "power past -INT32_MAX");
        for (int c = 0; c < PM3R_NUM_CAUSES; ++c) {
            FUZZ_CHECK(full.power_cause[c][i] != INT32_MIN, "power part past -INT32_MAX");
        }
        for (int b = 0; b < PM3R_NUM_BODIES; ++b) {
            FUZZ_CHECK(full.power_body[b][i] != INT32_MIN, "power part past -INT32_MAX");
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_reader r = {data, size, 0u};
    const uint8_t head = fuzz_u8(&r);
    pm3r_machine m;
    machine_of(&r, head, &m);
    /* At most this many calls an input, so that one input stays well within the timeout. */
    const int max_calls = 256;
    if (head & 1u) {
        pm3r_params_q31 p;
        if (pm3r_machine_to_q31(&m, &p) != PM3R_DRIVE_OK) {
            return 0;
        }
        static pm3r_instance_q31 S;
        memset(&S, SENTINEL, sizeof S);
        if (pm3r_init_q31(&S, &p) != PM3R_OK) {
            FUZZ_CHECK(untouched(&S, sizeof S), "a refused init wrote its instance");
            return 0;
        }
        for (int n = 0; n < max_calls && fuzz_more(&r); ++n) {
            call_q31(&S, &p, &r, fuzz_u8(&r));
        }
    } else {
        pm3r_params_f32 p;
        if (pm3r_machine_to_f32(&m, &p) != PM3R_DRIVE_OK) {
            return 0;
        }
        static pm3r_instance_f32 S;
        memset(&S, SENTINEL, sizeof S);
        if (pm3r_init_f32(&S, &p) != PM3R_OK) {
            FUZZ_CHECK(untouched(&S, sizeof S), "a refused init wrote its instance");
            return 0;
        }
        for (int n = 0; n < max_calls && fuzz_more(&r); ++n) {
            call_f32(&S, &p, &r, fuzz_u8(&r));
        }
    }
    return 0;
}
