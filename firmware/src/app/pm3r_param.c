/* pm3r_param.c: the parameter service and the machine's rules (pm3r_param.h). */
#include "pm3r/pm3r_param.h"

#include <math.h>
#include <string.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_drive_internal.h"

/* ---- CRC-32 and the set's bytes ------------------------------------------------------------ */

uint32_t pm3r_param_crc32(uint32_t crc, const void *bytes, size_t n)
{
    /* A nibble at a time: 16 entries of the reflected polynomial 0xEDB88320's table. */
    static const uint32_t t[16] = {0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu,
                                   0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
                                   0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu,
                                   0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};
    const uint8_t *p = bytes;
    crc = ~crc;
    for (size_t i = 0; i < n; ++i) {
        crc ^= p[i];
        crc = (crc >> 4) ^ t[crc & 15u];
        crc = (crc >> 4) ^ t[crc & 15u];
    }
    return ~crc;
}

/* pm3r_machine is doubles alone, in index order (pm3r_param_table.h lists them in its memory
 * order): scalar k is scalars(m)[k]; the gains follow it in a set (pm3r_param_value). By
 * pointer, not a copy: 840 bytes of stack matter on a 16 KiB part. */
_Static_assert(sizeof(pm3r_machine) == PM3R_PARAM_MACHINE_COUNT * sizeof(double),
               "pm3r_machine and the parameter index table disagree");

static const double *scalars(const pm3r_machine *m)
{
    return (const double *)(const void *)m;
}

static double *scalars_mut(pm3r_machine *m)
{
    return (double *)(void *)m;
}

static void put64(uint8_t *out, double x)
{
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    for (unsigned b = 0; b < 8u; ++b) {
        out[b] = (uint8_t)(u >> (8u * b));
    }
}

static double get64(const uint8_t *in)
{
    uint64_t u = 0u;
    for (unsigned b = 0; b < 8u; ++b) {
        u |= (uint64_t)in[b] << (8u * b);
    }
    double x;
    memcpy(&x, &u, sizeof x);
    return x;
}

/* The gains' slots in a configuration (index k of the table, k >= PM3R_PARAM_MACHINE_COUNT). */
static const double *gain_of(const pm3r_drive_config *c, unsigned k)
{
#define PM3R_GAIN_OF(index, lvalue, rule, name) if (k == (index)) { return &c->lvalue; }
    PM3R_PARAM_GAIN_INDEX(PM3R_GAIN_OF)
#undef PM3R_GAIN_OF
    return NULL;
}

static double *gain_slot(pm3r_drive_config *c, unsigned k)
{
#define PM3R_GAIN_SLOT(index, lvalue, rule, name) if (k == (index)) { return &c->lvalue; }
    PM3R_PARAM_GAIN_INDEX(PM3R_GAIN_SLOT)
#undef PM3R_GAIN_SLOT
    return NULL;
}

double pm3r_param_value(const pm3r_machine *m, const pm3r_drive_config *gains, unsigned k)
{
    if (k < PM3R_PARAM_MACHINE_COUNT) {
        return scalars(m)[k];
    }
    const double *g = k < PM3R_PARAM_SET_COUNT ? gain_of(gains, k) : NULL;
    return g != NULL ? *g : 0.0;
}

void pm3r_param_encode(const pm3r_machine *m, const pm3r_drive_config *gains, uint8_t out[PM3R_PARAM_SET_BYTES])
{
    for (unsigned k = 0; k < PM3R_PARAM_SET_COUNT; ++k) {
        put64(out + 8u * k, pm3r_param_value(m, gains, k));
    }
}

void pm3r_param_decode(const uint8_t in[PM3R_PARAM_SET_BYTES], pm3r_machine *m, pm3r_drive_config *gains)
{
    double *v = scalars_mut(m);
    for (unsigned k = 0; k < PM3R_PARAM_MACHINE_COUNT; ++k) {
        v[k] = get64(in + 8u * k);
    }
    for (unsigned k = PM3R_PARAM_MACHINE_COUNT; k < PM3R_PARAM_SET_COUNT; ++k) {
        *gain_slot(gains, k) = get64(in + 8u * k);
    }
}

uint32_t pm3r_param_id(const pm3r_machine *m, const pm3r_drive_config *gains)
{
    /* Scalar by scalar: no 872-byte buffer. */
    uint32_t crc = 0u;
    for (unsigned k = 0; k < PM3R_PARAM_SET_COUNT; ++k) {
        uint8_t b[8];
        put64(b, pm3r_param_value(m, gains, k));
        crc = pm3r_param_crc32(crc, b, sizeof b);
    }
    return crc;
}

/* ---- The rules ----------------------------------------------------------------------------- */

#define PM3R_ROW_RULE(index, lvalue, rule, name) (uint8_t)(rule),
static const uint8_t rules[PM3R_PARAM_COUNT] = {PM3R_PARAM_MACHINE_INDEX(PM3R_ROW_RULE)
                                                    PM3R_PARAM_GAIN_INDEX(PM3R_ROW_RULE)};
#undef PM3R_ROW_RULE
#define PM3R_ROW_NAME(index, lvalue, rule, name) name,
static const char *const names[PM3R_PARAM_COUNT] = {PM3R_PARAM_MACHINE_INDEX(PM3R_ROW_NAME)
                                                        PM3R_PARAM_GAIN_INDEX(PM3R_ROW_NAME)};
#undef PM3R_ROW_NAME
/* The index of a machine member's first scalar. */
#define IDX(member) ((uint16_t)(offsetof(pm3r_machine, member) / sizeof(double)))

const char *pm3r_param_name(unsigned k)
{
    return k < PM3R_PARAM_COUNT ? names[k] : NULL;
}

const char *pm3r_param_reason_str(unsigned reason)
{
    switch ((pm3r_param_reason)reason) {
    case PM3R_PARAM_REASON_NONE: return "ok";
    case PM3R_PARAM_REASON_NOT_FINITE: return "not finite";
    case PM3R_PARAM_REASON_NOT_POSITIVE: return "must be positive";
    case PM3R_PARAM_REASON_NEGATIVE: return "must not be negative";
    case PM3R_PARAM_REASON_NOT_SYMMETRIC: return "must be symmetric";
    case PM3R_PARAM_REASON_NOT_POSITIVE_DEFINITE: return "must be positive definite";
    case PM3R_PARAM_REASON_TRIANGLE: return "principal moments violate the triangle inequality";
    case PM3R_PARAM_REASON_NOT_UNIT: return "must be a unit vector";
    case PM3R_PARAM_REASON_AT_CENTRE: return "must not be at the platform's centre";
    case PM3R_PARAM_REASON_COM_OUTSIDE: return "must lie between the strut's ends (0, length)";
    case PM3R_PARAM_REASON_STROKE_ORDER: return "needs min < max";
    case PM3R_PARAM_REASON_INDEX_MIN: return "must lie in (0, 1)";
    case PM3R_PARAM_REASON_CORE: return "refused by the core or beyond its number format";
    case PM3R_PARAM_REASON_SERVO: return "refused by the servo (gains, torque, friction or inertia)";
    case PM3R_PARAM_REASON_SCHEMA: return "a set of another length";
    }
    return "unknown reason";
}

static int rule_ok(uint8_t rule, double x)
{
    return rule == PM3R_PARAM_RULE_POSITIVE ? x > 0.0 : rule == PM3R_PARAM_RULE_NON_NEGATIVE ? x >= 0.0 : 1;
}

static int refuse(pm3r_param_verdict *v, pm3r_param_reason reason, uint16_t index)
{
    v->reason = (uint8_t)reason;
    v->index = index;
    return -1;
}

static double norm3(const double *x)
{
    return sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
}

/* The eigenvalues of a symmetric 3x3 matrix, ascending: cyclic Jacobi rotations, a fixed
 * number of sweeps (quadratic convergence: 3x3 is at rounding level after 4 or 5), sqrt alone
 * of libm. */
static void eigenvalues_sym3(const double a_in[3][3], double ev[3])
{
    double a[3][3];
    memcpy(a, a_in, sizeof a);
    for (int sweep = 0; sweep < 12; ++sweep) {
        for (int p = 0; p < 2; ++p) {
            for (int q = p + 1; q < 3; ++q) {
                if (a[p][q] == 0.0) {
                    continue;
                }
                const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                const double t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                const double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < 3; ++k) { /* A <- A J, then J^T A */
                    const double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {
                    const double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    ev[0] = a[0][0];
    ev[1] = a[1][1];
    ev[2] = a[2][2];
    for (int i = 0; i < 2; ++i) { /* three values: sort by exchange */
        for (int j = 0; j < 2 - i; ++j) {
            if (ev[j] > ev[j + 1]) {
                const double x = ev[j];
                ev[j] = ev[j + 1];
                ev[j + 1] = x;
            }
        }
    }
}

int pm3r_param_check(const pm3r_machine *m, pm3r_param_verdict *v)
{
    const double *x = scalars(m);
    for (uint16_t k = 0; k < PM3R_PARAM_MACHINE_COUNT; ++k) {
        if (!isfinite(x[k])) {
            return refuse(v, PM3R_PARAM_REASON_NOT_FINITE, k);
        }
    }
    for (uint16_t k = 0; k < PM3R_PARAM_MACHINE_COUNT; ++k) {
        if (!rule_ok(rules[k], x[k])) {
            return refuse(v, rules[k] == PM3R_PARAM_RULE_POSITIVE ? PM3R_PARAM_REASON_NOT_POSITIVE
                                                                  : PM3R_PARAM_REASON_NEGATIVE,
                          k);
        }
    }
    const double(*ip)[3] = m->platform_inertia;
    double asym = 0.0, big = 0.0;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            asym = fmax(asym, fabs(ip[r][c] - ip[c][r]));
            big = fmax(big, fabs(ip[r][c]));
        }
    }
    if (asym > 1e-12 * big) {
        return refuse(v, PM3R_PARAM_REASON_NOT_SYMMETRIC, IDX(platform_inertia));
    }
    double ev[3];
    eigenvalues_sym3(ip, ev);
    if (!(ev[0] > 0.0)) {
        return refuse(v, PM3R_PARAM_REASON_NOT_POSITIVE_DEFINITE, IDX(platform_inertia));
    }
    /* A rigid body's principal moments obey the triangle inequality. */
    if (ev[0] + ev[1] < ev[2] * (1.0 - 1e-12)) {
        return refuse(v, PM3R_PARAM_REASON_TRIANGLE, IDX(platform_inertia));
    }
    for (int i = 0; i < PM3R_NUM_CHAINS; ++i) {
        const pm3r_machine_chain *c = &m->chain[i];
        if (fabs(norm3(c->e) - 1.0) > 1e-9) {
            return refuse(v, PM3R_PARAM_REASON_NOT_UNIT, IDX(chain[i].e));
        }
        if (!(norm3(c->a) > 0.0)) {
            return refuse(v, PM3R_PARAM_REASON_AT_CENTRE, IDX(chain[i].a));
        }
        if (!(c->strut_com < c->strut_length)) {
            return refuse(v, PM3R_PARAM_REASON_COM_OUTSIDE, IDX(chain[i].strut_com));
        }
        if (!(c->stroke_min < c->stroke_max)) {
            return refuse(v, PM3R_PARAM_REASON_STROKE_ORDER, IDX(chain[i].stroke_min));
        }
    }
    if (!(m->limits.inverse_index_min < 1.0)) {
        return refuse(v, PM3R_PARAM_REASON_INDEX_MIN, IDX(limits.inverse_index_min));
    }
    if (!(m->limits.direct_index_min < 1.0)) {
        return refuse(v, PM3R_PARAM_REASON_INDEX_MIN, IDX(limits.direct_index_min));
    }
    v->reason = PM3R_PARAM_REASON_NONE;
    v->index = 0u;
    return 0;
}

/* ---- The service --------------------------------------------------------------------------- */

void pm3r_param_init(pm3r_param_state *s, const pm3r_machine *m, const pm3r_drive_config *gains)
{
    memset(s, 0, sizeof *s);
    s->machine = *m;
    s->id = pm3r_param_id(m, gains);
}

static pm3r_param_reason rule_broken(uint8_t rule, double x)
{
    return !isfinite(x)                         ? PM3R_PARAM_REASON_NOT_FINITE
           : rule_ok(rule, x)                   ? PM3R_PARAM_REASON_NONE
           : rule == PM3R_PARAM_RULE_POSITIVE   ? PM3R_PARAM_REASON_NOT_POSITIVE
                                                : PM3R_PARAM_REASON_NEGATIVE;
}

int pm3r_param_check_gains(const pm3r_drive_config *gains, pm3r_param_verdict *v)
{
    for (uint16_t k = PM3R_PARAM_MACHINE_COUNT; k < PM3R_PARAM_SET_COUNT; ++k) {
        const pm3r_param_reason r = rule_broken(rules[k], *gain_of(gains, k));
        if (r != PM3R_PARAM_REASON_NONE) {
            return refuse(v, r, k);
        }
    }
    v->reason = PM3R_PARAM_REASON_NONE;
    v->index = 0u;
    return 0;
}

static void reply(pm3r_drive *d, uint8_t op, uint8_t token, pm3r_param_result result,
                  const pm3r_param_verdict *v, uint16_t index, const uint8_t *value)
{
    pm3r_param_state *s = &d->param;
    if (result != PM3R_PARAM_OK) {
        ++s->cnt_refused;
        if (d->cnt.refused != UINT32_MAX) {
            ++d->cnt.refused;
        }
    }
    struct pm3r_can_param_reply_1_t r;
    memset(&r, 0, sizeof r);
    r.op = op;
    r.token = token;
    r.result = (uint8_t)result;
    r.reason = v != NULL ? v->reason : 0u;
    r.index = v != NULL && v->reason != PM3R_PARAM_REASON_NONE ? v->index : index;
    r.count = PM3R_PARAM_COUNT;
    if (value != NULL) {
        r.value = get64(value);
    }
    r.set_id = s->id;
    r.cnt_refused = s->cnt_refused > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)s->cnt_refused;
    unsigned n = 0u;
    for (unsigned b = 0; b < PM3R_PARAM_SEGMENTS; ++b) {
        n += ((unsigned)s->segments >> b) & 1u;
    }
    r.segments = s->receiving ? (uint8_t)n : 0u;
    pm3r_can_frame f;
    memset(&f, 0, sizeof f);
    f.id = PM3R_DRIVE_ID_PARAM_REPLY + d->config.node;
    f.len = (uint8_t)PM3R_CAN_PARAM_REPLY_1_LENGTH;
    f.flags = PM3R_CAN_FLAG_FD | PM3R_CAN_FLAG_BRS;
    (void)pm3r_can_param_reply_1_pack(f.data, &r, sizeof f.data);
    if (d->port.bus.send(d->port.bus.context, &f) != 0 && d->cnt.tx_error != UINT32_MAX) {
        ++d->cnt.tx_error;
    }
}

/* The value in force at index k, binary64 little-endian (k < PM3R_PARAM_COUNT). */
static void value_at(pm3r_drive *d, unsigned k, uint8_t out[8])
{
    put64(out, pm3r_param_value(&d->param.machine, &d->config, k));
}

void pm3r_param_on_request(pm3r_drive *d, const uint8_t *data)
{
    pm3r_param_state *s = &d->param;
    struct pm3r_can_param_request_1_t q;
    (void)pm3r_can_param_request_1_unpack(&q, data, PM3R_CAN_PARAM_REQUEST_1_LENGTH);
    uint8_t value[8];
    const int idle = d->state == PM3R_DRIVE_IDLE;
    switch ((pm3r_param_op)q.op) {
    case PM3R_PARAM_OP_READ:
        if (q.index >= PM3R_PARAM_COUNT) {
            reply(d, q.op, q.token, PM3R_PARAM_BAD_INDEX, NULL, q.index, NULL);
            return;
        }
        value_at(d, q.index, value);
        reply(d, q.op, q.token, PM3R_PARAM_OK, NULL, q.index, value);
        return;
    case PM3R_PARAM_OP_WRITE:
        if (q.index >= PM3R_PARAM_COUNT) {
            reply(d, q.op, q.token, PM3R_PARAM_BAD_INDEX, NULL, q.index, NULL);
        } else if (!idle) {
            reply(d, q.op, q.token, PM3R_PARAM_REFUSED_STATE, NULL, q.index, NULL);
        } else if (s->work != 0u) {
            reply(d, q.op, q.token, PM3R_PARAM_BUSY, NULL, q.index, NULL);
        } else {
            s->work = PM3R_PARAM_OP_WRITE;
            s->work_token = q.token;
            s->work_index = q.index;
            put64(s->work_value, q.value_0);
        }
        return;
    case PM3R_PARAM_OP_SET_BEGIN:
        if (!idle) {
            reply(d, q.op, q.token, PM3R_PARAM_REFUSED_STATE, NULL, 0u, NULL);
            return;
        }
        if (s->work == PM3R_PARAM_OP_SET_COMMIT) {
            reply(d, q.op, q.token, PM3R_PARAM_BUSY, NULL, 0u, NULL);
            return;
        }
        memset(s->set, 0, sizeof s->set);
        s->set_id = q.set_id;
        s->segments = 0u;
        s->receiving = 1u;
        reply(d, q.op, q.token, PM3R_PARAM_OK, NULL, 0u, NULL);
        return;
    case PM3R_PARAM_OP_SET_DATA: {
        if (!s->receiving || s->work == PM3R_PARAM_OP_SET_COMMIT) {
            reply(d, q.op, q.token, s->receiving ? PM3R_PARAM_BUSY : PM3R_PARAM_INCOMPLETE, NULL,
                  q.index, NULL);
            return;
        }
        if (q.index >= PM3R_PARAM_SEGMENTS) {
            reply(d, q.op, q.token, PM3R_PARAM_BAD_INDEX, NULL, q.index, NULL);
            return;
        }
        const double vals[PM3R_PARAM_SEGMENT_SCALARS] = {q.value_0, q.value_1, q.value_2, q.value_3,
                                                         q.value_4, q.value_5, q.value_6};
        for (unsigned j = 0; j < PM3R_PARAM_SEGMENT_SCALARS; ++j) {
            const unsigned k = PM3R_PARAM_SEGMENT_SCALARS * q.index + j;
            if (k < PM3R_PARAM_SET_COUNT) {
                put64(s->set + 8u * k, vals[j]);
            }
        }
        s->segments = (uint16_t)(s->segments | (1u << q.index));
        reply(d, q.op, q.token, PM3R_PARAM_OK, NULL, q.index, NULL);
        return;
    }
    case PM3R_PARAM_OP_SET_COMMIT: {
        const uint16_t all = (uint16_t)((1u << PM3R_PARAM_SEGMENTS) - 1u);
        pm3r_param_result r = PM3R_PARAM_OK;
        if (!s->receiving) {
            r = PM3R_PARAM_INCOMPLETE;
        } else if (s->work != 0u) {
            r = PM3R_PARAM_BUSY;
        } else if (!idle) {
            r = PM3R_PARAM_REFUSED_STATE;
        } else if (q.set_id != s->set_id) {
            r = PM3R_PARAM_BAD_CRC;
        } else if (s->segments != all) {
            r = PM3R_PARAM_INCOMPLETE;
        }
        if (r != PM3R_PARAM_OK) {
            if (r != PM3R_PARAM_BUSY) {
                s->receiving = 0u; /* a set that cannot commit is dropped whole */
            }
            reply(d, q.op, q.token, r, NULL, 0u, NULL);
            return;
        }
        s->work = PM3R_PARAM_OP_SET_COMMIT;
        s->work_token = q.token;
        return;
    }
    case PM3R_PARAM_OP_SET_ABORT:
        if (s->work == PM3R_PARAM_OP_SET_COMMIT) {
            reply(d, q.op, q.token, PM3R_PARAM_BUSY, NULL, 0u, NULL);
            return;
        }
        s->receiving = 0u;
        s->segments = 0u;
        reply(d, q.op, q.token, PM3R_PARAM_OK, NULL, 0u, NULL);
        return;
    }
    reply(d, q.op, q.token, PM3R_PARAM_BAD_OP, NULL, q.index, NULL);
}

/* Checks m (and cfg's gains) and, if the rules, the core and the servo take them, stores the
 * set through the port and puts it in force. */
static pm3r_param_result apply(pm3r_drive *d, const pm3r_machine *m, const pm3r_drive_config *cfg,
                               uint32_t id, pm3r_param_verdict *v)
{
    if (pm3r_param_check(m, v) != 0 || pm3r_param_check_gains(cfg, v) != 0) {
        return PM3R_PARAM_INVALID;
    }
    /* The core's and the servo's own checks, into parts on the stack (pm3r_drive_init's
     * first half): nothing of d changes yet. */
    pm3r_drive_machine_parts parts;
    const int rc = pm3r_drive_prepare_machine(cfg, m, &parts);
    if (rc != PM3R_DRIVE_OK) {
        v->reason = (uint8_t)(rc == PM3R_DRIVE_ERR_CONFIG ? PM3R_PARAM_REASON_SERVO : PM3R_PARAM_REASON_CORE);
        v->index = 0u;
        return PM3R_PARAM_INVALID;
    }
    if (d->port.store.write != NULL && id != d->param.id) {
        /* The receive buffer holds the set's bytes now (a commit's, or a write's encoded
         * here): no second 872 bytes. A set being received when a write comes is dropped
         * (its commit is then INCOMPLETE). */
        pm3r_param_encode(m, cfg, d->param.set);
        d->param.receiving = 0u;
        d->param.segments = 0u;
        if (d->port.store.write(d->port.store.context, d->param.set, PM3R_PARAM_SET_BYTES, id) != 0) {
            return PM3R_PARAM_STORE_FAILED;
        }
    }
    d->param.machine = *m;
    d->param.id = id;
    pm3r_drive_take_machine(d, m, cfg, &parts);
    return PM3R_PARAM_OK;
}

int pm3r_param_work(pm3r_drive *d)
{
    if (d == NULL || d->param.work == 0u) {
        return 0;
    }
    pm3r_param_state *s = &d->param;
    const uint8_t op = s->work;
    s->work = 0u;
    pm3r_param_verdict v = {PM3R_PARAM_REASON_NONE, 0u};
    pm3r_param_result r = PM3R_PARAM_REFUSED_STATE;
    if (op == PM3R_PARAM_OP_SET_COMMIT) {
        s->receiving = 0u;
        if (d->state == PM3R_DRIVE_IDLE) {
            pm3r_machine m;
            pm3r_drive_config cfg = d->config;
            pm3r_param_decode(s->set, &m, &cfg);
            const uint32_t id = pm3r_param_crc32(0u, s->set, sizeof s->set);
            r = id != s->set_id ? PM3R_PARAM_BAD_CRC : apply(d, &m, &cfg, id, &v);
        }
        s->segments = 0u;
        reply(d, op, s->work_token, r, &v, 0u, NULL);
        return 1;
    }
    const unsigned k = s->work_index;
    if (d->state == PM3R_DRIVE_IDLE) {
        pm3r_machine m = s->machine;
        pm3r_drive_config cfg = d->config;
        const double x = get64(s->work_value);
        if (k < PM3R_PARAM_MACHINE_COUNT) {
            scalars_mut(&m)[k] = x;
        } else {
            *gain_slot(&cfg, k) = x;
        }
        /* A gain is part of the set: a write of one is a new set, with its own ID, stored. */
        r = apply(d, &m, &cfg, pm3r_param_id(&m, &cfg), &v);
    }
    uint8_t value[8];
    value_at(d, k, value);
    reply(d, op, s->work_token, r, &v, (uint16_t)k, value);
    return 1;
}

unsigned pm3r_param_peer_mismatch(const pm3r_drive *d, uint32_t *peer_id)
{
    const pm3r_peer_watch *w = &d->peers;
    if (w->periods == 0u) {
        return 0u;
    }
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        const pm3r_peer *p = &w->peer[k];
        if (p->param_id_heard && p->param_id != d->param.id) {
            *peer_id = p->param_id;
            return p->node;
        }
    }
    return 0u;
}
