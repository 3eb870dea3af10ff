/* test_drive_param.c: the parameter service (pm3r/pm3r_param.h) and the machine's rules.
 *
 * Expected values: the CRC-32 check value of "123456789" (0xCBF43926, the standard one); the
 * rules' verdicts against the parameter library's (pm3r_params_check, the reference's C++) on
 * the same edited machines; the state a set leaves, against the machine that was sent (the
 * built-in table's entries, read from host/params/ *.json). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "check.h"
#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_param.h"
#include "pm3r_can.h"
#include "pm3r_linux_params.h"
#include "pm3r_params.h"
#include "test_main.h"

static pm3r_drive d;
static fake_port fp;

static void request(pm3r_can_frame *f, unsigned node, const struct pm3r_can_param_request_1_t *q)
{
    uint8_t data[PM3R_CAN_PARAM_REQUEST_1_LENGTH];
    assert_int_equal(pm3r_can_param_request_1_pack(data, q, sizeof data), (int)sizeof data);
    fake_fd_frame(f, PM3R_DRIVE_ID_PARAM_REQUEST + node, data, (uint8_t)sizeof data);
}

/* The drive's newest ParamReply. */
static struct pm3r_can_param_reply_1_t last_reply(void)
{
    const uint32_t id = PM3R_DRIVE_ID_PARAM_REPLY + d.config.node;
    const size_t n = fake_port_count_id(&fp, id);
    assert_true(n > 0u);
    const pm3r_can_frame *f = fake_port_find_id(&fp, id, n - 1u);
    assert_non_null(f);
    assert_int_equal(f->len, PM3R_CAN_PARAM_REPLY_1_LENGTH);
    struct pm3r_can_param_reply_1_t r;
    assert_int_equal(pm3r_can_param_reply_1_unpack(&r, f->data, f->len), 0);
    return r;
}

/* One request to the lone drive d; its answer (checked to echo op and token). */
static struct pm3r_can_param_reply_1_t ask(unsigned op, unsigned index, uint32_t set_id,
                                          const double v[7])
{
    static uint8_t token;
    struct pm3r_can_param_request_1_t q;
    memset(&q, 0, sizeof q);
    q.op = (uint8_t)op;
    q.token = ++token;
    q.index = (uint16_t)index;
    q.set_id = set_id;
    if (v != NULL) {
        q.value_0 = v[0];
        q.value_1 = v[1];
        q.value_2 = v[2];
        q.value_3 = v[3];
        q.value_4 = v[4];
        q.value_5 = v[5];
        q.value_6 = v[6];
    }
    pm3r_can_frame f;
    request(&f, d.config.node, &q);
    const size_t before = fake_port_count_id(&fp, PM3R_DRIVE_ID_PARAM_REPLY + d.config.node);
    fake_send_frame(&d, &fp, &f);
    assert_int_equal(fake_port_count_id(&fp, PM3R_DRIVE_ID_PARAM_REPLY + d.config.node), before + 1u);
    const struct pm3r_can_param_reply_1_t r = last_reply();
    assert_int_equal(r.op, op);
    assert_int_equal(r.token, token);
    assert_int_equal(r.count, PM3R_PARAM_COUNT);
    return r;
}

/* The gains of the sets built here: pm3r_drive_config_default's (the test drives'). */
static const pm3r_drive_config *gains(void)
{
    static pm3r_drive_config c;
    pm3r_drive_config_default(&c);
    return &c;
}

/* The ID of m's set with those gains. */
static uint32_t set_id(const pm3r_machine *m)
{
    return pm3r_param_id(m, gains());
}

static double scalar(const pm3r_machine *m, unsigned k)
{
    double v[PM3R_PARAM_MACHINE_COUNT];
    memcpy(v, m, sizeof v);
    return v[k];
}

static void set_scalar(pm3r_machine *m, unsigned k, double x)
{
    double v[PM3R_PARAM_MACHINE_COUNT];
    memcpy(v, m, sizeof v);
    v[k] = x;
    memcpy(m, v, sizeof v);
}

/* Segment s of the set of m and g's gains: its seven values, zero beyond the last index. */
static void segment_values(const pm3r_machine *m, const pm3r_drive_config *g, unsigned s, double v[7])
{
    for (unsigned j = 0; j < 7u; ++j) {
        v[j] = pm3r_param_value(m, g, 7u * s + j);
    }
}

/* Segments first..last - 1 of the set of m and g's gains. */
static void send_segments_gains(const pm3r_machine *m, const pm3r_drive_config *g, unsigned first,
                                unsigned last)
{
    for (unsigned s = first; s < last; ++s) {
        double v[7];
        segment_values(m, g, s, v);
        const struct pm3r_can_param_reply_1_t r = ask(PM3R_PARAM_OP_SET_DATA, s, 0u, v);
        assert_int_equal(r.result, PM3R_PARAM_OK);
        assert_int_equal(r.segments, s - first + 1u);
    }
}

/* Segments first..last - 1 of m's set (the default gains). */
static void send_segments(const pm3r_machine *m, unsigned first, unsigned last)
{
    send_segments_gains(m, gains(), first, last);
}

/* A whole set: BEGIN (id), every segment, COMMIT (id); the commit's answer. */
static struct pm3r_can_param_reply_1_t push_gains(const pm3r_machine *m, const pm3r_drive_config *g,
                                                  uint32_t id)
{
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    send_segments_gains(m, g, 0u, PM3R_PARAM_SEGMENTS);
    return ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id, NULL);
}

static struct pm3r_can_param_reply_1_t push(const pm3r_machine *m, uint32_t id)
{
    return push_gains(m, gains(), id);
}

static uint32_t heartbeat_id(void)
{
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(&fp, PM3R_DRIVE_ID_HEARTBEAT + d.config.node, FAKE_LAST, &hb), 0);
    return hb.param_id;
}

/* d's state that a set determines, to compare before and after a refused one. */
typedef struct {
    pm3r_machine machine;
    uint32_t id;
    int32_t limit_raw[4];
    float rad_per_m;
    uint8_t core[sizeof(((pm3r_drive *)0)->core)];
} snapshot;

static snapshot snap(void)
{
    snapshot s;
    memset(&s, 0, sizeof s);
    s.machine = d.param.machine;
    s.id = d.param.id;
    memcpy(s.limit_raw, d.limit_raw, sizeof s.limit_raw);
    s.rad_per_m = d.rad_per_m;
    memcpy(s.core, &d.core, sizeof s.core);
    return s;
}

static void assert_unchanged(const snapshot *before)
{
    const snapshot now = snap();
    assert_memory_equal(&now, before, sizeof now);
}

static int setup_f32(void **state)
{
    (void)state;
    return fake_drive_init(&d, &fp, 2u, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP);
}

static int setup_q31(void **state)
{
    (void)state;
    return fake_drive_init(&d, &fp, 3u, PM3R_DRIVE_Q31, PM3R_DRIVE_LOCKSTEP);
}

/* ---- CRC and the set's bytes ------------------------------------------------------------- */

static void test_crc32_check_value(void **state)
{
    (void)state;
    assert_int_equal(pm3r_param_crc32(0u, "123456789", 9u), 0xCBF43926u);
    assert_int_equal(pm3r_param_crc32(0u, "", 0u), 0u);
    /* In two pieces: the running CRC continues. */
    assert_int_equal(pm3r_param_crc32(pm3r_param_crc32(0u, "1234", 4u), "56789", 5u), 0xCBF43926u);
}

static void test_set_bytes_little_endian(void **state)
{
    (void)state;
    pm3r_machine m = *check_machine("default");
    set_scalar(&m, 0u, 1.0); /* binary64 1.0: 0x3FF0000000000000 */
    pm3r_drive_config g = *gains();
    g.fi = 0.0; /* binary64 0.0: eight zero bytes */
    uint8_t b[PM3R_PARAM_SET_BYTES];
    pm3r_param_encode(&m, &g, b);
    static const uint8_t one[8] = {0, 0, 0, 0, 0, 0, 0xF0, 0x3F};
    assert_memory_equal(b, one, 8u);
    /* The gains follow the machine, in index order: kp 50 is 0x4049000000000000. */
    static const uint8_t fifty[8] = {0, 0, 0, 0, 0, 0, 0x49, 0x40}, zero[8] = {0};
    assert_memory_equal(b + 8u * PM3R_PARAM_MACHINE_COUNT, fifty, 8u);
    assert_memory_equal(b + 8u * (PM3R_PARAM_MACHINE_COUNT + 2u), zero, 8u);
    pm3r_machine back;
    pm3r_drive_config gback = *gains();
    pm3r_param_decode(b, &back, &gback);
    assert_memory_equal(&back, &m, sizeof m);
    assert_true(gback.kp == g.kp && gback.fv == g.fv && gback.fi == 0.0 &&
                gback.following_error_max == g.following_error_max);
    assert_int_equal(pm3r_param_id(&m, &g), pm3r_param_crc32(0u, b, sizeof b));
    /* 105 machine scalars and 4 gains, 7 to a segment. */
    assert_int_equal(PM3R_PARAM_SET_BYTES, 8u * 109u);
    assert_int_equal(PM3R_PARAM_SEGMENTS, 16);
}

/* ---- The rules, against the parameter library's ------------------------------------------- */

static pm3r_ref_params ref_default(void)
{
    pm3r_ref_params p;
    char err[256];
    assert_int_equal(pm3r_params_load(PM3R_TOP "/host/params/default.json", &p, err, sizeof err), 0);
    return p;
}

typedef void (*edit_fn)(pm3r_ref_params *p);
static void e_nan(pm3r_ref_params *p) { p->chain[1].lead = (double)NAN; }
static void e_mass(pm3r_ref_params *p) { p->chain[0].strut_mass = 0.0; }
static void e_friction(pm3r_ref_params *p) { p->chain[2].friction_viscous = -1e-6; }
static void e_asym(pm3r_ref_params *p) { p->platform_inertia[0][1] += 1e-3; }
static void e_negdef(pm3r_ref_params *p) { p->platform_inertia[2][2] = -p->platform_inertia[2][2]; }
static void e_triangle(pm3r_ref_params *p)
{
    /* Diagonal moments 1, 1, 2.5: 1 + 1 < 2.5. */
    memset(p->platform_inertia, 0, sizeof p->platform_inertia);
    p->platform_inertia[0][0] = 1.0;
    p->platform_inertia[1][1] = 1.0;
    p->platform_inertia[2][2] = 2.5;
}
static void e_triangle_rotated(pm3r_ref_params *p)
{
    /* The same moments about axes turned 30 degrees about z: the rule is on the eigenvalues. */
    const double c = cos(0.5235987755982988), s = sin(0.5235987755982988);
    const double d0 = 1.0, d1 = 1.0, d2 = 2.5;
    memset(p->platform_inertia, 0, sizeof p->platform_inertia);
    p->platform_inertia[0][0] = c * c * d0 + s * s * d1;
    p->platform_inertia[1][1] = s * s * d0 + c * c * d1;
    p->platform_inertia[0][1] = p->platform_inertia[1][0] = c * s * (d0 - d1);
    p->platform_inertia[2][2] = d2;
}
static void e_unit(pm3r_ref_params *p) { p->chain[1].e[2] *= 1.001; }
static void e_centre(pm3r_ref_params *p) { memset(p->chain[2].a, 0, sizeof p->chain[2].a); }
static void e_com(pm3r_ref_params *p) { p->chain[0].strut_com = p->chain[0].strut_length; }
static void e_stroke(pm3r_ref_params *p) { p->chain[1].stroke_min = p->chain[1].stroke_max; }
static void e_index(pm3r_ref_params *p) { p->limits.direct_index_min = 1.0; }
static void e_limit(pm3r_ref_params *p) { p->limits.dddphi_max = 0.0; }

static void test_rules_match_the_library(void **state)
{
    (void)state;
    const struct {
        edit_fn edit;
        pm3r_param_reason reason;
        const char *name; /* of the index the drive names */
    } cases[] = {
        {e_nan, PM3R_PARAM_REASON_NOT_FINITE, "chains[1].screw.lead"},
        {e_mass, PM3R_PARAM_REASON_NOT_POSITIVE, "chains[0].strut.mass"},
        {e_friction, PM3R_PARAM_REASON_NEGATIVE, "chains[2].friction.viscous"},
        {e_asym, PM3R_PARAM_REASON_NOT_SYMMETRIC, "platform.inertia[0][0]"},
        {e_negdef, PM3R_PARAM_REASON_NOT_POSITIVE_DEFINITE, "platform.inertia[0][0]"},
        {e_triangle, PM3R_PARAM_REASON_TRIANGLE, "platform.inertia[0][0]"},
        {e_triangle_rotated, PM3R_PARAM_REASON_TRIANGLE, "platform.inertia[0][0]"},
        {e_unit, PM3R_PARAM_REASON_NOT_UNIT, "chains[1].e[0]"},
        {e_centre, PM3R_PARAM_REASON_AT_CENTRE, "chains[2].a[0]"},
        {e_com, PM3R_PARAM_REASON_COM_OUTSIDE, "chains[0].strut.com"},
        {e_stroke, PM3R_PARAM_REASON_STROKE_ORDER, "chains[1].slider.stroke[0]"},
        {e_index, PM3R_PARAM_REASON_INDEX_MIN, "limits.direct_index_min"},
        {e_limit, PM3R_PARAM_REASON_NOT_POSITIVE, "limits.dddphi_max"},
    };
    pm3r_param_verdict v;
    pm3r_machine m;
    const pm3r_ref_params base = ref_default();
    pm3r_machine_from_ref(&base, &m);
    assert_int_equal(pm3r_param_check(&m, &v), 0);
    assert_int_equal(v.reason, PM3R_PARAM_REASON_NONE);
    assert_int_equal(pm3r_param_check(check_machine("asymmetric"), &v), 0);
    assert_int_equal(pm3r_param_check(check_machine("mismatch"), &v), 0);
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
        pm3r_ref_params p = base;
        cases[i].edit(&p);
        char err[256];
        /* The library refuses it ... */
        assert_int_equal(pm3r_params_check(&p, err, sizeof err), PM3R_REF_ERR_PARAM);
        /* ... and so does the drive, for the reason and field given. */
        pm3r_machine_from_ref(&p, &m);
        assert_int_equal(pm3r_param_check(&m, &v), -1);
        assert_int_equal(v.reason, cases[i].reason);
        assert_string_equal(pm3r_param_name(v.index), cases[i].name);
    }
    /* Just inside the triangle inequality: both take it. */
    pm3r_ref_params p = base;
    e_triangle(&p);
    p.platform_inertia[2][2] = 2.0;
    char err[256];
    assert_int_equal(pm3r_params_check(&p, err, sizeof err), PM3R_REF_OK);
    pm3r_machine_from_ref(&p, &m);
    assert_int_equal(pm3r_param_check(&m, &v), 0);
}

/* ---- Reads and writes by index ------------------------------------------------------------- */

static void test_read_each_index(void **state)
{
    (void)state;
    const pm3r_machine *m = check_machine("default");
    for (unsigned k = 0; k < PM3R_PARAM_MACHINE_COUNT; ++k) {
        const struct pm3r_can_param_reply_1_t r = ask(PM3R_PARAM_OP_READ, k, 0u, NULL);
        assert_int_equal(r.result, PM3R_PARAM_OK);
        assert_int_equal(r.index, k);
        assert_memory_equal(&r.value, &(double){scalar(m, k)}, sizeof(double));
    }
    /* The servo gains: pm3r_drive_config's defaults (kp 50 1/s, fv 100 Hz, fi 20 Hz, 1 rad). */
    const double want[4] = {50.0, 100.0, 20.0, 1.0};
    for (unsigned g = 0; g < 4u; ++g) {
        const struct pm3r_can_param_reply_1_t r = ask(PM3R_PARAM_OP_READ, PM3R_PARAM_MACHINE_COUNT + g, 0u, NULL);
        assert_int_equal(r.result, PM3R_PARAM_OK);
        assert_true(r.value == want[g]);
    }
    /* The schema's defaults (the host tools' set of a machine file) are those very values. */
    const double schema[PM3R_PARAM_GAIN_COUNT] = PM3R_PARAM_GAIN_DEFAULTS;
    assert_memory_equal(schema, want, sizeof want);
    assert_string_equal(pm3r_param_name(PM3R_PARAM_MACHINE_COUNT), "servo.kp");
    const struct pm3r_can_param_reply_1_t bad = ask(PM3R_PARAM_OP_READ, PM3R_PARAM_COUNT, 0u, NULL);
    assert_int_equal(bad.result, PM3R_PARAM_BAD_INDEX);
    assert_int_equal(bad.cnt_refused, 1);
    assert_int_equal(bad.set_id, set_id(m));
}

static void test_write_one_field(void **state)
{
    (void)state;
    /* chains[0].friction.coulomb: its index from the table's name. */
    unsigned k = 0;
    while (strcmp(pm3r_param_name(k), "chains[1].friction.coulomb") != 0) {
        ++k;
    }
    pm3r_machine want = *check_machine("default");
    set_scalar(&want, k, 0.0123);
    const double v[7] = {0.0123, 0, 0, 0, 0, 0, 0};
    const struct pm3r_can_param_reply_1_t r = ask(PM3R_PARAM_OP_WRITE, k, 0u, v);
    assert_int_equal(r.result, PM3R_PARAM_OK);
    assert_true(r.value == 0.0123);
    assert_int_equal(r.set_id, set_id(&want));
    assert_int_equal(heartbeat_id(), set_id(&want));
    assert_memory_equal(&d.param.machine, &want, sizeof want);
    /* A negative friction: refused, naming the rule and the index; nothing changes. */
    const snapshot before = snap();
    const double neg[7] = {-1.0, 0, 0, 0, 0, 0, 0};
    const struct pm3r_can_param_reply_1_t bad = ask(PM3R_PARAM_OP_WRITE, k, 0u, neg);
    assert_int_equal(bad.result, PM3R_PARAM_INVALID);
    assert_int_equal(bad.reason, PM3R_PARAM_REASON_NEGATIVE);
    assert_int_equal(bad.index, k);
    assert_true(bad.value == 0.0123);
    assert_unchanged(&before);
    /* A gain: kp 0 is not positive; kp 40 is taken. */
    const double kp0[7] = {0.0, 0, 0, 0, 0, 0, 0};
    assert_int_equal(ask(PM3R_PARAM_OP_WRITE, PM3R_PARAM_MACHINE_COUNT, 0u, kp0).reason,
                     PM3R_PARAM_REASON_NOT_POSITIVE);
    const double kp40[7] = {40.0, 0, 0, 0, 0, 0, 0};
    assert_int_equal(ask(PM3R_PARAM_OP_WRITE, PM3R_PARAM_MACHINE_COUNT, 0u, kp40).result, PM3R_PARAM_OK);
    assert_true(d.config.kp == 40.0);
    /* A gain is part of the set: a new ID, the set with kp 40. */
    assert_int_not_equal(d.param.id, set_id(&want));
    assert_int_equal(d.param.id, pm3r_param_id(&want, &d.config));
    assert_int_equal(heartbeat_id(), d.param.id);
}

/* ---- Whole sets ------------------------------------------------------------------------------ */

static void test_push_set(void **state)
{
    (void)state;
    const pm3r_machine *m = check_machine("asymmetric");
    const uint32_t id = set_id(m);
    assert_int_not_equal(id, d.param.id);
    const struct pm3r_can_param_reply_1_t r = push(m, id);
    assert_int_equal(r.result, PM3R_PARAM_OK);
    assert_int_equal(r.set_id, id);
    assert_int_equal(heartbeat_id(), id);
    assert_memory_equal(&d.param.machine, m, sizeof *m);
    /* The drive runs the new machine: the same state as a drive initialised with it. */
    static pm3r_drive fresh;
    static fake_port fresh_port;
    pm3r_port port;
    fake_port_init(&fresh_port, &port);
    assert_int_equal(pm3r_drive_init(&fresh, &d.config, m, &port), PM3R_DRIVE_OK);
    assert_memory_equal(&d.core, &fresh.core, sizeof d.core);
    assert_memory_equal(d.limit_raw, fresh.limit_raw, sizeof d.limit_raw);
    assert_true(d.rad_per_m == fresh.rad_per_m && d.rad_per_m_q == fresh.rad_per_m_q);
    /* And it streams with it. */
    fake_send_command(&d, &fp, PM3R_DRIVE_CMD_ENABLE, 9u);
    assert_int_equal(d.state, PM3R_DRIVE_ENABLED);
}

static void test_refused_sets_change_nothing(void **state)
{
    (void)state;
    const pm3r_machine *m = check_machine("asymmetric");
    const uint32_t id = set_id(m);
    const snapshot before = snap();
    /* Half a set, then COMMIT: incomplete. */
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    send_segments(m, 0u, 7u);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id, NULL).result, PM3R_PARAM_INCOMPLETE);
    assert_unchanged(&before);
    /* Every segment but the last: incomplete too, and the set is dropped (DATA needs BEGIN). */
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    send_segments(m, 0u, PM3R_PARAM_SEGMENTS - 1u);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id, NULL).result, PM3R_PARAM_INCOMPLETE);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_DATA, 0u, 0u, NULL).result, PM3R_PARAM_INCOMPLETE);
    assert_unchanged(&before);
    /* A value altered on the way (the ID is the sent set's): bad CRC. */
    pm3r_machine bent = *m;
    uint64_t bits;
    memcpy(&bits, &(double){scalar(m, 15u)}, sizeof bits);
    bits ^= 1u; /* the lowest bit of chains[0].a[0]'s mantissa */
    double flipped;
    memcpy(&flipped, &bits, sizeof flipped);
    set_scalar(&bent, 15u, flipped);
    assert_int_equal(push(&bent, id).result, PM3R_PARAM_BAD_CRC);
    assert_unchanged(&before);
    /* COMMIT naming another ID than BEGIN's. */
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    send_segments(m, 0u, PM3R_PARAM_SEGMENTS);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id ^ 1u, NULL).result, PM3R_PARAM_BAD_CRC);
    assert_unchanged(&before);
    /* A set against the rules, its CRC right: invalid, naming the rule and the field. */
    pm3r_machine bad = *m;
    bad.chain[2].strut_com = bad.chain[2].strut_length * 1.5;
    const struct pm3r_can_param_reply_1_t r = push(&bad, set_id(&bad));
    assert_int_equal(r.result, PM3R_PARAM_INVALID);
    assert_int_equal(r.reason, PM3R_PARAM_REASON_COM_OUTSIDE);
    assert_string_equal(pm3r_param_name(r.index), "chains[2].strut.com");
    assert_unchanged(&before);
    /* A set the rules take but the core cannot hold (q31: beyond its format; f32: a lead
     * whose 2 pi / lead overflows float): refused as CORE. */
    pm3r_machine huge = *m;
    huge.chain[d.axis].lead = 1e-40;
    const struct pm3r_can_param_reply_1_t rc = push(&huge, set_id(&huge));
    assert_int_equal(rc.result, PM3R_PARAM_INVALID);
    assert_int_equal(rc.reason, PM3R_PARAM_REASON_CORE);
    assert_unchanged(&before);
    /* Out of range segment. */
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_DATA, PM3R_PARAM_SEGMENTS, 0u, NULL).result, PM3R_PARAM_BAD_INDEX);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_ABORT, 0u, 0u, NULL).result, PM3R_PARAM_OK);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id, NULL).result, PM3R_PARAM_INCOMPLETE);
    /* An unknown op. */
    assert_int_equal(ask(9u, 0u, 0u, NULL).result, PM3R_PARAM_BAD_OP);
    assert_unchanged(&before);
    /* Each refusal counted: 10 in this test (the bad index and the bad op among them). */
    assert_int_equal(last_reply().cnt_refused, 10);
    /* The good set after all that goes through. */
    assert_int_equal(push(m, id).result, PM3R_PARAM_OK);
    assert_int_equal(d.param.id, id);
}

static void test_refused_while_enabled(void **state)
{
    (void)state;
    const pm3r_machine *m = check_machine("asymmetric");
    const uint32_t id = set_id(m);
    const snapshot before = snap();
    fake_send_command(&d, &fp, PM3R_DRIVE_CMD_ENABLE, 1u);
    assert_int_equal(d.state, PM3R_DRIVE_ENABLED);
    const uint32_t refused_before = d.cnt.refused;
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_REFUSED_STATE);
    const double v[7] = {1.0, 0, 0, 0, 0, 0, 0};
    assert_int_equal(ask(PM3R_PARAM_OP_WRITE, 3u, 0u, v).result, PM3R_PARAM_REFUSED_STATE);
    /* Reads are answered in any state. */
    assert_int_equal(ask(PM3R_PARAM_OP_READ, 3u, 0u, NULL).result, PM3R_PARAM_OK);
    assert_unchanged(&before);
    assert_int_equal(d.cnt.refused, refused_before + 2u);
    /* Begun in IDLE, enabled in the middle: the commit is refused. */
    fake_send_command(&d, &fp, PM3R_DRIVE_CMD_DISABLE, 2u);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_BEGIN, 0u, id, NULL).result, PM3R_PARAM_OK);
    send_segments(m, 0u, PM3R_PARAM_SEGMENTS);
    fake_send_command(&d, &fp, PM3R_DRIVE_CMD_ENABLE, 3u);
    assert_int_equal(ask(PM3R_PARAM_OP_SET_COMMIT, 0u, id, NULL).result, PM3R_PARAM_REFUSED_STATE);
    assert_unchanged(&before);
    fake_send_command(&d, &fp, PM3R_DRIVE_CMD_PING, 4u);
    struct pm3r_can_heartbeat_1_t hb;
    assert_int_equal(fake_port_heartbeat(&fp, PM3R_DRIVE_ID_HEARTBEAT + d.config.node, FAKE_LAST, &hb), 0);
    assert_int_equal(hb.param_id, before.id);
    assert_int_equal(hb.cnt_refused, d.cnt.refused);
}

/* A port that cannot store: the set is refused and not applied. */
static int store_fails(void *context, const uint8_t *set, size_t n, uint32_t id)
{
    (void)context;
    (void)set;
    (void)n;
    (void)id;
    return -1;
}

static uint32_t stored_id;
static size_t stored_n;
static int store_ok(void *context, const uint8_t *set, size_t n, uint32_t id)
{
    (void)context;
    assert_int_equal(pm3r_param_crc32(0u, set, n), id);
    stored_id = id;
    stored_n = n;
    return 0;
}

static void test_store(void **state)
{
    (void)state;
    const pm3r_machine *m = check_machine("asymmetric");
    const uint32_t id = set_id(m);
    const snapshot before = snap();
    d.port.store.write = store_fails;
    assert_int_equal(push(m, id).result, PM3R_PARAM_STORE_FAILED);
    assert_unchanged(&before);
    d.port.store.write = store_ok;
    assert_int_equal(push(m, id).result, PM3R_PARAM_OK);
    assert_int_equal(stored_id, id);
    assert_int_equal(stored_n, PM3R_PARAM_SET_BYTES);
}

/* A set that differs from the one in force in its gains alone: a new ID, the gains in force,
 * the machine as it was, the store given every scalar; a gain against its rule refused. */
static void test_push_gains_only(void **state)
{
    (void)state;
    d.port.store.write = store_ok;
    const snapshot before = snap();
    pm3r_drive_config g = *gains();
    g.kp = 40.0;
    g.fi = 10.0;
    const pm3r_machine m = d.param.machine;
    const uint32_t id = pm3r_param_id(&m, &g);
    assert_int_not_equal(id, d.param.id);
    const struct pm3r_can_param_reply_1_t r = push_gains(&m, &g, id);
    assert_int_equal(r.result, PM3R_PARAM_OK);
    assert_int_equal(r.set_id, id);
    assert_int_equal(heartbeat_id(), id);
    assert_int_equal(stored_id, id);
    assert_int_equal(stored_n, PM3R_PARAM_SET_BYTES);
    assert_true(d.config.kp == 40.0 && d.config.fi == 10.0 && d.config.fv == gains()->fv);
    assert_memory_equal(&d.param.machine, &before.machine, sizeof before.machine);
    assert_memory_equal(&d.core, before.core, sizeof before.core);
    /* READ answers the set's gains. */
    assert_true(ask(PM3R_PARAM_OP_READ, PM3R_PARAM_MACHINE_COUNT, 0u, NULL).value == 40.0);
    /* kp 0 in a set: invalid, naming servo.kp; nothing changes. */
    const snapshot now = snap();
    pm3r_drive_config bad = g;
    bad.kp = 0.0;
    const struct pm3r_can_param_reply_1_t rb = push_gains(&m, &bad, pm3r_param_id(&m, &bad));
    assert_int_equal(rb.result, PM3R_PARAM_INVALID);
    assert_int_equal(rb.reason, PM3R_PARAM_REASON_NOT_POSITIVE);
    assert_string_equal(pm3r_param_name(rb.index), "servo.kp");
    assert_unchanged(&now);
    assert_true(d.config.kp == 40.0);
    /* Back to the defaults: the first ID again. */
    assert_int_equal(push(&m, before.id).result, PM3R_PARAM_OK);
    assert_int_equal(d.param.id, before.id);
}

/* ---- Three drives: ENABLE refused while their sets differ ---------------------------------- */

static fake_group g;

/* Pushes m as set set_id to drive `node` of the group: SET_BEGIN, every SET_DATA, SET_COMMIT. */
static void group_push(unsigned node, const pm3r_machine *m, uint32_t set_id)
{
    struct pm3r_can_param_request_1_t q;
    memset(&q, 0, sizeof q);
    pm3r_can_frame f;
    q.op = PM3R_PARAM_OP_SET_BEGIN;
    q.set_id = set_id;
    request(&f, node, &q);
    fake_group_send(&g, &f);
    for (unsigned s = 0; s < PM3R_PARAM_SEGMENTS; ++s) {
        double v[7];
        segment_values(m, gains(), s, v);
        q.op = PM3R_PARAM_OP_SET_DATA;
        q.index = (uint16_t)s;
        q.value_0 = v[0], q.value_1 = v[1], q.value_2 = v[2], q.value_3 = v[3];
        q.value_4 = v[4], q.value_5 = v[5], q.value_6 = v[6];
        request(&f, node, &q);
        fake_group_send(&g, &f);
    }
    q.op = PM3R_PARAM_OP_SET_COMMIT;
    request(&f, node, &q);
    fake_group_send(&g, &f);
}

static void test_enable_refused_on_mismatch(void **state)
{
    (void)state;
    assert_int_equal(fake_group_init(&g, PM3R_DRIVE_F32, PM3R_DRIVE_LOCKSTEP, 3u), 0);
    const pm3r_machine *m = check_machine("asymmetric");
    const uint32_t old_id = set_id(check_machine("default")), new_id = set_id(m);
    /* Drive 1 alone gets the new set (its heartbeat tells the others). */
    group_push(1u, m, new_id);
    assert_int_equal(g.drive[0].param.id, new_id);
    assert_int_equal(g.drive[1].param.id, old_id);
    /* ENABLE on drive 2: a PARAMS fault naming drive 1 and both IDs; group stop follows. */
    fake_group_clear_tx(&g);
    fake_group_command(&g, 2u, PM3R_DRIVE_CMD_ENABLE, 5u);
    assert_int_equal(g.drive[1].state, PM3R_DRIVE_FAULT);
    assert_int_equal(g.drive[1].fault, PM3R_DRIVE_FAULT_PARAMS);
    struct pm3r_can_fault_1_t ft;
    assert_int_equal(fake_port_fault(&g.port[1], PM3R_DRIVE_ID_FAULT + 2u, 0u, &ft), 0);
    assert_int_equal(ft.fault, PM3R_DRIVE_FAULT_PARAMS);
    assert_int_equal(ft.detail, 1);
    assert_int_equal(ft.param_id, old_id);
    assert_int_equal(ft.peer_param_id, new_id);
    assert_int_not_equal(g.drive[0].state, PM3R_DRIVE_ENABLED);
    assert_int_not_equal(g.drive[2].state, PM3R_DRIVE_ENABLED);
    /* Once all three hold the new set, ENABLE goes through. */
    fake_group_command(&g, 2u, PM3R_DRIVE_CMD_CLEAR_FAULT, 6u);
    fake_group_command(&g, 1u, PM3R_DRIVE_CMD_CLEAR_FAULT, 7u);
    fake_group_command(&g, 3u, PM3R_DRIVE_CMD_CLEAR_FAULT, 8u);
    for (unsigned n = 2u; n <= 3u; ++n) {
        assert_int_equal(g.drive[n - 1u].state, PM3R_DRIVE_IDLE);
        group_push(n, m, new_id);
        assert_int_equal(g.drive[n - 1u].param.id, new_id);
    }
    for (unsigned n = 1u; n <= 3u; ++n) {
        fake_group_command(&g, n, PM3R_DRIVE_CMD_ENABLE, 10u + n);
        assert_int_equal(g.drive[n - 1u].state, PM3R_DRIVE_ENABLED);
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_crc32_check_value),
               cmocka_unit_test(test_set_bytes_little_endian),
               cmocka_unit_test(test_rules_match_the_library),
               cmocka_unit_test_setup(test_read_each_index, setup_f32),
               cmocka_unit_test_setup(test_write_one_field, setup_f32),
               cmocka_unit_test_setup(test_write_one_field, setup_q31),
               cmocka_unit_test_setup(test_push_set, setup_f32),
               cmocka_unit_test_setup(test_push_set, setup_q31),
               cmocka_unit_test_setup(test_refused_sets_change_nothing, setup_f32),
               cmocka_unit_test_setup(test_refused_sets_change_nothing, setup_q31),
               cmocka_unit_test_setup(test_refused_while_enabled, setup_f32),
               cmocka_unit_test_setup(test_store, setup_q31),
               cmocka_unit_test_setup(test_push_gains_only, setup_f32),
               cmocka_unit_test_setup(test_push_gains_only, setup_q31),
               cmocka_unit_test(test_enable_refused_on_mismatch))
