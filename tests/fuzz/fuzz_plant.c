/* fuzz_plant.c: sequences of CAN frames into the plant's frame handling (pm3r_plant.h): the
 * parser, the lockstep collector and the real-time one, as pm3r-plant drives them.
 *
 * Input: a header byte (bit 0: real time), then operations, each an opcode byte and its fields
 * (fuzz_common.h reads zeros past the end):
 *   0 raw frame: ID (4 bytes), flags, length, payload (length clamped to 64)
 *   1 a torque frame as a drive packs it: node, cycle offset, tau (scaled within +-128 N*m or
 *     raw), active, hold
 *   2 the next cycle: lockstep starts collecting it, real time takes the period's torques
 *   3 an encoder frame packed and parsed back: cycle, three counts, time
 *   4 a query frame for node 1..3
 *
 * Invariants: the parser returns TORQUE, QUERY or -1 with a reason ID, LENGTH or VALUE; a
 * message has node 1..3, active and hold 0 or 1, tau finite within the frame's range; only the
 * plant's own standard-ID, non-RTR frames parse; a frame the drive's packer made parses back to
 * its node, cycle and tau (to the frame's resolution); an offer refused leaves the collector
 * byte for byte as it was, an offer taken records that node's torque, and lockstep takes exactly
 * the current cycle's first torque per node; ready is all three in, missing counts the others;
 * real time never takes a torque from the future or one not newer than the node's last; an
 * encoder frame parses back to what was packed. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_common.h"
#include "pm3r_plant.h"

#define TAU_LSB 5.960464477539063e-08 /* N*m: the torque frame's scale, pm3r_plant.dbc */

typedef struct harness {
    int realtime;
    uint32_t cycle; /* the plant's current cycle */
    pm3r_plant_lockstep ls;
    pm3r_plant_realtime rt;
} harness;

static void check_msg(const pm3r_plant_frame *f, int kind, const pm3r_plant_msg *m, int reason)
{
    if (kind < 0) {
        FUZZ_CHECK(kind == -1, "parse returned %d", kind);
        FUZZ_CHECK(reason == PM3R_PLANT_REFUSED_ID || reason == PM3R_PLANT_REFUSED_LENGTH ||
                       reason == PM3R_PLANT_REFUSED_VALUE,
                   "refusal reason %d", reason);
        return;
    }
    FUZZ_CHECK(kind == PM3R_PLANT_MSG_TORQUE || kind == PM3R_PLANT_MSG_QUERY, "kind %d", kind);
    FUZZ_CHECK(m->kind == kind, "msg.kind %d for %d", m->kind, kind);
    FUZZ_CHECK(m->node >= 1 && m->node <= 3, "node %d", m->node);
    FUZZ_CHECK((f->flags & (PM3R_PLANT_FRAME_EXT | PM3R_PLANT_FRAME_RTR | PM3R_PLANT_FRAME_ERR)) == 0,
               "flags 0x%x parsed", f->flags);
    if (kind == PM3R_PLANT_MSG_TORQUE) {
        FUZZ_CHECK(isfinite(m->tau) && m->tau >= -128.0 && m->tau < 128.0, "tau %g", m->tau);
        FUZZ_CHECK((m->active == 0 || m->active == 1) && (m->hold == 0 || m->hold == 1), "active %d hold %d",
                   m->active, m->hold);
    }
}

static void offer(harness *h, const pm3r_plant_msg *m)
{
    int reason = -1;
    const int i = m->node - 1;
    if (!h->realtime) {
        const pm3r_plant_lockstep before = h->ls;
        const int rc = pm3r_plant_lockstep_offer(&h->ls, m, &reason);
        const int expect = m->cycle == before.cycle && !before.have[i];
        FUZZ_CHECK((rc == 0) == expect, "lockstep offer node %d cycle %u (collecting %u, have %d): %d", m->node,
                   m->cycle, before.cycle, before.have[i], rc);
        if (rc != 0) {
            FUZZ_CHECK(reason == PM3R_PLANT_REFUSED_CYCLE || reason == PM3R_PLANT_REFUSED_DUPLICATE, "reason %d",
                       reason);
            FUZZ_CHECK(memcmp(&before, &h->ls, sizeof before) == 0, "a refused offer changed the collector");
        } else {
            FUZZ_CHECK(h->ls.have[i] == 1 && h->ls.tau[i] == m->tau, "taken but not recorded");
        }
        int missing[3];
        const int n = pm3r_plant_lockstep_missing(&h->ls, missing);
        const int have = h->ls.have[0] + h->ls.have[1] + h->ls.have[2];
        FUZZ_CHECK(n == 3 - have, "missing %d with %d in", n, have);
        FUZZ_CHECK(pm3r_plant_lockstep_ready(&h->ls) == (have == 3), "ready with %d in", have);
        return;
    }
    const pm3r_plant_realtime before = h->rt;
    const int rc = pm3r_plant_realtime_offer(&h->rt, m, h->cycle, &reason);
    const int future = (int32_t)(m->cycle - h->cycle) > 0;
    const int stale = before.seen[i] && (int32_t)(m->cycle - before.last_cycle[i]) <= 0;
    FUZZ_CHECK((rc == 0) == (!future && !stale), "real-time offer node %d cycle %u at %u: %d", m->node, m->cycle,
               h->cycle, rc);
    if (rc != 0) {
        FUZZ_CHECK(memcmp(&before, &h->rt, sizeof before) == 0, "a refused offer changed the collector");
    } else {
        FUZZ_CHECK(h->rt.seen[i] && h->rt.fresh[i] && h->rt.last_cycle[i] == m->cycle && h->rt.tau[i] == m->tau,
                   "taken but not recorded");
    }
}

static void feed(harness *h, const pm3r_plant_frame *f)
{
    pm3r_plant_msg m;
    memset(&m, 0, sizeof m);
    int reason = -1;
    const int kind = pm3r_plant_frame_parse(f, &m, &reason);
    check_msg(f, kind, &m, reason);
    if (kind == PM3R_PLANT_MSG_TORQUE) offer(h, &m);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_reader r = {data, size, 0};
    harness h;
    memset(&h, 0, sizeof h);
    h.realtime = fuzz_u8(&r) & 1u;
    h.cycle = fuzz_u32(&r);
    pm3r_plant_lockstep_start(&h.ls, h.cycle);
    pm3r_plant_realtime_start(&h.rt);
    for (int op = 0; fuzz_more(&r) && op < 4096; ++op) {
        pm3r_plant_frame f;
        memset(&f, 0, sizeof f);
        switch (fuzz_u8(&r) % 5u) {
        case 0: {
            f.id = fuzz_u32(&r);
            f.flags = fuzz_u8(&r);
            const uint8_t len = fuzz_u8(&r);
            f.len = len > 64u ? 64u : len;
            for (uint8_t k = 0; k < f.len; ++k) f.data[k] = fuzz_u8(&r);
            feed(&h, &f);
            break;
        }
        case 1: {
            const int node = 1 + (int)(fuzz_u8(&r) % 4u); /* 4: outside, refused by the packer */
            const uint32_t cycle = h.cycle + (uint32_t)(int32_t)(int8_t)fuzz_u8(&r);
            const uint8_t how = fuzz_u8(&r);
            double tau;
            if (how & 1u) {
                const uint64_t bits = (uint64_t)fuzz_u32(&r) | ((uint64_t)fuzz_u32(&r) << 32);
                memcpy(&tau, &bits, sizeof tau);
            } else {
                tau = 128.0 * (double)fuzz_i16(&r) / 32767.0;
            }
            const int active = (how >> 1) & 1, hold = (how >> 2) & 1;
            const int rc = pm3r_plant_torque_frame(node, cycle, tau, active, hold, &f);
            const int fits = node <= 3 && isfinite(tau) && tau >= -128.0 && tau <= 128.0 - TAU_LSB;
            if (rc != 0) {
                FUZZ_CHECK(!(node <= 3 && isfinite(tau) && fabs(tau) <= 127.0), "packer refused node %d tau %g", node,
                           tau);
                break;
            }
            FUZZ_CHECK(node <= 3 && isfinite(tau), "packer took node %d tau %g", node, tau);
            pm3r_plant_msg m;
            int reason = -1;
            FUZZ_CHECK(pm3r_plant_frame_parse(&f, &m, &reason) == PM3R_PLANT_MSG_TORQUE, "own torque frame refused (%d)",
                       reason);
            FUZZ_CHECK(m.node == node && m.cycle == cycle && m.active == active && m.hold == hold,
                       "round trip node %d->%d cycle %u->%u", node, m.node, cycle, m.cycle);
            if (fits) FUZZ_CHECK(fabs(m.tau - tau) <= TAU_LSB, "tau %.17g -> %.17g", tau, m.tau);
            feed(&h, &f);
            break;
        }
        case 2:
            ++h.cycle;
            if (h.realtime) {
                const pm3r_plant_realtime before = h.rt;
                int missing[3];
                const int n = pm3r_plant_realtime_take(&h.rt, missing);
                int expect = 0;
                for (int i = 0; i < 3; ++i) {
                    FUZZ_CHECK(missing[i] == !before.fresh[i] && h.rt.fresh[i] == 0, "take node %d", i + 1);
                    FUZZ_CHECK(h.rt.tau[i] == before.tau[i], "take changed node %d's torque", i + 1);
                    expect += !before.fresh[i];
                }
                FUZZ_CHECK(n == expect, "take %d missing, expected %d", n, expect);
            } else {
                pm3r_plant_lockstep_start(&h.ls, h.cycle);
                FUZZ_CHECK(!pm3r_plant_lockstep_ready(&h.ls), "ready at the start of a cycle");
            }
            break;
        case 3: {
            int32_t count[3] = {fuzz_i32(&r), fuzz_i32(&r), fuzz_i32(&r)}, back[3];
            const uint32_t cycle = fuzz_u32(&r), time_us = fuzz_u32(&r);
            uint32_t c2 = 0, t2 = 0;
            pm3r_plant_encoder_frame(cycle, count, time_us, &f);
            FUZZ_CHECK(f.len <= 64u, "encoder frame of %u bytes", f.len);
            FUZZ_CHECK(pm3r_plant_encoder_parse(&f, &c2, back, &t2) == 0, "own encoder frame refused");
            FUZZ_CHECK(c2 == cycle && t2 == time_us && memcmp(back, count, sizeof count) == 0, "encoder round trip");
            feed(&h, &f); /* the plant's own frame is not a torque: never offered */
            break;
        }
        default: {
            const int node = 1 + (int)(fuzz_u8(&r) % 3u);
            pm3r_plant_query_frame(node, &f);
            pm3r_plant_msg m;
            int reason = -1;
            FUZZ_CHECK(pm3r_plant_frame_parse(&f, &m, &reason) == PM3R_PLANT_MSG_QUERY && m.node == node,
                       "own query frame for node %d", node);
            break;
        }
        }
    }
    return 0;
}
