/* pm3r_peer.c: group stop, the watch of a drive's two peers (pm3r/pm3r_peer.h). Frames are
 * read with the code generated from firmware/protocol/pm3r.dbc; every node's copy of a message
 * has node 1's layout (the generator checks it). */
#include "pm3r/pm3r_peer.h"

#include <string.h>

#include "pm3r_can.h"

/* The frame bases of pm3r.dbc, from the generated code: a node's frame is base + node. */
#define ID_FAULT (PM3R_CAN_FAULT_1_FRAME_ID - 1u)
#define ID_STATUS (PM3R_CAN_STATUS_1_FRAME_ID - 1u)
#define ID_COMPACT (PM3R_CAN_COMPACT_1_FRAME_ID - 1u)
#define ID_HEARTBEAT (PM3R_CAN_HEARTBEAT_1_FRAME_ID - 1u)

static int32_t time_diff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    return d <= (uint32_t)INT32_MAX ? (int32_t)d : -(int32_t)(~d) - 1;
}

void pm3r_peer_init(pm3r_peer_watch *w, unsigned self, unsigned periods, uint32_t period_us,
                    unsigned hb_periods, uint32_t hb_period_us, int realtime)
{
    memset(w, 0, sizeof *w);
    w->self = (uint8_t)self;
    w->periods = (uint8_t)(periods > 255u ? 255u : periods);
    w->hb_periods = (uint8_t)(hb_periods > 255u ? 255u : hb_periods);
    w->realtime = (uint8_t)(realtime != 0);
    w->period_us = period_us;
    w->hb_period_us = hb_period_us;
    unsigned k = 0u;
    for (unsigned n = 1u; n <= 3u && k < PM3R_PEER_COUNT; ++n) {
        if (n != self) {
            w->peer[k++].node = (uint8_t)n;
        }
    }
}

static pm3r_peer *find(pm3r_peer_watch *w, unsigned node)
{
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        if (w->peer[k].node == node) {
            return &w->peer[k];
        }
    }
    return NULL;
}

/* A Status or Heartbeat: the peer is heard, and its state says whether it is faulted. */
static void heard(pm3r_peer *p, unsigned state, unsigned fault, uint32_t now_us)
{
    p->heard = 1u;
    p->heard_us = now_us;
    p->faulted = (uint8_t)(state == PM3R_PEER_STATE_FAULT);
    p->fault = p->faulted ? (uint8_t)fault : 0u;
    if (!p->faulted) {
        p->fault_seq_valid = 0u;
    }
}

/* The stopped stream: the peer's watchdog tripped holding a setpoint at least as new as this
 * drive's newest (seq compared modulo 2^16): nothing newer came to this drive either. */
static int stream_stopped(const pm3r_peer_watch *w, const pm3r_peer *p)
{
    const uint16_t ahead = (uint16_t)(p->fault_seq - w->newest_seq);
    return w->streaming && p->fault == PM3R_PEER_FAULT_WATCHDOG && p->fault_seq_valid &&
           ahead < 0x8000u;
}

/* The time of the newest remembered setpoint whose seq has these low 8 bits: 1 if there is
 * one. A Compact frame answers a setpoint this drive received first (the bus orders frames,
 * and a drive answers a setpoint only after it came), unless this drive refused it. */
static int recent_time(const pm3r_peer_watch *w, uint8_t seq8, uint32_t *t_us)
{
    for (unsigned k = 1u; k <= w->recent_count; ++k) {
        const unsigned i = (w->recent_next + PM3R_PEER_RECENT - k) % PM3R_PEER_RECENT;
        if ((uint8_t)w->recent_seq[i] == seq8) {
            *t_us = w->recent_us[i];
            return 1;
        }
    }
    return 0;
}

unsigned pm3r_peer_frame(pm3r_peer_watch *w, const pm3r_can_frame *f, uint32_t now_us)
{
    if (w->periods == 0u || (f->flags & PM3R_CAN_FLAG_FD) == 0u ||
        (f->flags & (PM3R_CAN_FLAG_EXT | PM3R_CAN_FLAG_RTR | PM3R_CAN_FLAG_ERR)) != 0u) {
        return 0u;
    }
    const uint32_t base = f->id & ~0xFu;
    pm3r_peer *p = find(w, f->id - base);
    if (p == NULL) {
        return 0u;
    }
    if (base == ID_STATUS && f->len == PM3R_CAN_STATUS_1_LENGTH) {
        struct pm3r_can_status_1_t st;
        (void)pm3r_can_status_1_unpack(&st, f->data, f->len);
        heard(p, st.state, st.fault, now_us);
        if (w->streaming && time_diff(st.time_us, p->status_us) > 0) {
            p->status_us = st.time_us;
        }
    } else if (base == ID_COMPACT && f->len == PM3R_CAN_COMPACT_1_LENGTH) {
        struct pm3r_can_compact_1_t st;
        (void)pm3r_can_compact_1_unpack(&st, f->data, f->len);
        heard(p, st.state, st.fault, now_us);
        uint32_t t_us = 0u;
        if (w->streaming && recent_time(w, st.seq, &t_us) && time_diff(t_us, p->status_us) > 0) {
            p->status_us = t_us;
        }
    } else if (base == ID_HEARTBEAT && f->len == PM3R_CAN_HEARTBEAT_1_LENGTH) {
        struct pm3r_can_heartbeat_1_t hb;
        (void)pm3r_can_heartbeat_1_unpack(&hb, f->data, f->len);
        if (hb.node != p->node) {
            return 0u;
        }
        heard(p, hb.state, hb.fault, now_us);
        p->param_id = hb.param_id;
        p->param_id_heard = 1u;
    } else if (base == ID_FAULT && f->len == PM3R_CAN_FAULT_1_LENGTH) {
        struct pm3r_can_fault_1_t ft;
        (void)pm3r_can_fault_1_unpack(&ft, f->data, f->len);
        p->faulted = 1u;
        p->fault = ft.fault;
        p->fault_seq = ft.seq;
        p->fault_seq_valid = 1u;
        /* A Fault frame says nothing about whether the peer is still there: heard unchanged. */
        if (stream_stopped(w, p)) {
            return 0u;
        }
        /* A peer stopped by a third drive: name that one, where the group stop began. */
        if (ft.fault == PM3R_PEER_FAULT_CODE && ft.detail >= 1 && ft.detail <= 3 &&
            ft.detail != (int32_t)w->self) {
            return (unsigned)ft.detail;
        }
        return p->node;
    } else {
        return 0u;
    }
    return p->faulted && !stream_stopped(w, p) ? p->node : 0u;
}

void pm3r_peer_setpoint(pm3r_peer_watch *w, uint32_t t_us, uint16_t seq)
{
    if (!w->streaming) {
        /* The stream's start: the drive clock jumps to t here, and every peer's silence is
         * counted from it. */
        w->streaming = 1u;
        w->step_us = 0u;
        w->recent_count = 0u;
        for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
            w->peer[k].status_us = t_us;
            w->peer[k].heard_us = t_us;
        }
    } else {
        w->step_us = (uint32_t)time_diff(t_us, w->newest_us);
    }
    w->newest_us = t_us;
    w->newest_seq = seq;
    w->recent_us[w->recent_next] = t_us;
    w->recent_seq[w->recent_next] = seq;
    w->recent_next = (uint8_t)((w->recent_next + 1u) % PM3R_PEER_RECENT);
    if (w->recent_count < PM3R_PEER_RECENT) {
        ++w->recent_count;
    }
}

void pm3r_peer_stream_end(pm3r_peer_watch *w)
{
    w->streaming = 0u;
    w->step_us = 0u;
}

unsigned pm3r_peer_check_stream(pm3r_peer_watch *w, uint32_t t_us, int silence)
{
    if (w->periods == 0u || !w->streaming) {
        return 0u;
    }
    const uint32_t period = w->period_us != 0u ? w->period_us : w->step_us;
    /* Both bounded: periods <= 255, and the drive's watchdog bounds the step to 10 s. */
    const uint64_t allowed = (uint64_t)w->periods * period;
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        pm3r_peer *p = &w->peer[k];
        if (p->faulted && !stream_stopped(w, p)) {
            return p->node;
        }
        if (silence && period != 0u && (int64_t)time_diff(t_us, p->status_us) > (int64_t)allowed) {
            p->heard = 0u;
            return p->node;
        }
    }
    return 0u;
}

unsigned pm3r_peer_check_clock(pm3r_peer_watch *w, uint32_t now_us)
{
    if (w->periods == 0u || !w->realtime) {
        return 0u;
    }
    const uint64_t allowed = (uint64_t)w->hb_periods * w->hb_period_us;
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        pm3r_peer *p = &w->peer[k];
        if (p->heard && (int64_t)time_diff(now_us, p->heard_us) > (int64_t)allowed) {
            p->heard = 0u;
            return p->node;
        }
    }
    return 0u;
}

unsigned pm3r_peer_blocks_enable(const pm3r_peer_watch *w)
{
    if (w->periods == 0u) {
        return 0u;
    }
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        if (!w->peer[k].heard || w->peer[k].faulted) {
            return w->peer[k].node;
        }
    }
    return 0u;
}

unsigned pm3r_peer_blocks_clear(const pm3r_peer_watch *w, int own_fault_is_peer)
{
    if (w->periods == 0u) {
        return 0u;
    }
    for (unsigned k = 0; k < PM3R_PEER_COUNT; ++k) {
        const pm3r_peer *p = &w->peer[k];
        if (!p->heard || (own_fault_is_peer && p->faulted && p->fault != PM3R_PEER_FAULT_CODE)) {
            return p->node;
        }
    }
    return 0u;
}
