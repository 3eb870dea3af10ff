/* pm3r_peer.h: group stop. The three drives move one closed mechanism: one axis stopped while
 * the other two keep moving makes the struts fight. So each drive watches its two peers on the
 * bus (their Status, Heartbeat and Fault frames, firmware/protocol/pm3r.dbc; a Compact frame
 * counts as a Status at the time of the setpoint whose seq it echoes) and stops when one
 * of them stops: the drive (pm3r_drive.h) asks this module for a verdict at the points listed
 * below and raises fault PEER, with the peer's node as the Fault frame's detail.
 *
 * What counts (firmware/protocol/README.md has the table):
 *   faulted  a peer's Fault frame, or a Status or Heartbeat of it in state FAULT; cleared by a
 *            Status or Heartbeat of it in another state.
 *   heard    a Status or Heartbeat of it since this drive booted, and no timeout since.
 *   missing  not heard.
 *   silent   streaming: the peer's newest Status is older than t - N * period, where t is the
 *            stream's time (lockstep: the setpoint just received; real time: the drive clock,
 *            but never past the newest setpoint, so that a stream which stopped for everyone is
 *            the watchdog's business) and period the stream's (the step between the two newest
 *            setpoints, or period_us when set). The peer then counts as missing.
 *   timed out  real time only: no Status or Heartbeat for hb_periods heartbeat periods of the
 *            drive clock (a lockstep drive has no clock outside the stream). Missing too.
 * A peer's WATCHDOG fault holding a setpoint at least as new as this drive's newest is the
 * stream stopping for the whole group (each drive holds the last setpoint it has and trips its
 * own watchdog within the clocks' skew): it is recorded, and stops this drive only if another
 * setpoint comes.
 *
 * Time: uint32 microseconds compared modulo 2^32, as the drive's. Every call is bounded (two
 * peers; a Compact frame looks through PM3R_PEER_RECENT setpoints), no heap, no globals: the watch lives in the pm3r_drive. periods 0 turns group stop off (a drive alone
 * on its bus): every verdict is then 0. */
#ifndef PM3R_PEER_H
#define PM3R_PEER_H

#include <stdint.h>

#include "pm3r_port.h"

#define PM3R_PEER_COUNT 2u
/* The fault code of a peer that stopped the group (the DBC's PEER); the others are the
 * drive's pm3r_drive_fault values. */
#define PM3R_PEER_FAULT_CODE 5u
#define PM3R_PEER_FAULT_WATCHDOG 2u
#define PM3R_PEER_STATE_FAULT 3u

/* Setpoints remembered for the Compact frames: more than a real-time drive buffers
 * (PM3R_DRIVE_KNOTS, 32: a peer answers the setpoint at its clock, up to the lead behind the
 * newest), and fewer than 256, so that the low 8 bits of a seq name one of them. */
#define PM3R_PEER_RECENT 40u

typedef struct pm3r_peer {
    uint8_t node;       /* 1..3 */
    uint8_t heard;      /* see above */
    uint8_t faulted;    /* see above */
    uint8_t fault;      /* its fault code while faulted (the DBC's value table) */
    uint8_t fault_seq_valid; /* a Fault frame came since it was last heard out of FAULT ... */
    uint16_t fault_seq; /* ... with this seq: the newest setpoint it had */
    uint32_t heard_us;  /* drive clock when it was last heard */
    uint32_t status_us; /* streaming: time_us of its newest Status, or the stream's start */
    uint8_t param_id_heard; /* a Heartbeat came: param_id is its parameter set's ID */
    uint32_t param_id;
} pm3r_peer;

typedef struct pm3r_peer_watch {
    uint8_t self;          /* this drive's node */
    uint8_t periods;       /* N: setpoint periods of silence allowed; 0: group stop off */
    uint8_t hb_periods;    /* heartbeat periods of silence allowed (real time) */
    uint8_t realtime;      /* the drive runs on its own clock */
    uint8_t streaming;     /* a setpoint was accepted since ENABLE */
    uint32_t period_us;    /* the stream's period if set; 0: from successive setpoints */
    uint32_t hb_period_us; /* the peers' heartbeat period (the drive's own) */
    uint32_t step_us;      /* the newest step between two accepted setpoints, 0: none yet */
    uint32_t newest_us;    /* the newest accepted setpoint's time ... */
    uint16_t newest_seq;   /* ... and seq */
    /* The newest accepted setpoints' times and seqs (a ring), for the Compact frames, which
     * carry the low 8 bits of the seq they answer and no time. */
    uint32_t recent_us[PM3R_PEER_RECENT];
    uint16_t recent_seq[PM3R_PEER_RECENT];
    uint8_t recent_next, recent_count;
    pm3r_peer peer[PM3R_PEER_COUNT];
} pm3r_peer_watch;

/* A watch for drive `self` (1..3) of its two peers, none heard yet. */
void pm3r_peer_init(pm3r_peer_watch *w, unsigned self, unsigned periods, uint32_t period_us,
                    unsigned hb_periods, uint32_t hb_period_us, int realtime);

/* A frame with another node's ID (the drive's router calls this for those only). Takes a
 * peer's Status, Compact, Heartbeat or Fault of the DBC's exact length (CAN FD); anything
 * else is ignored. Returns a node if this frame says the peer is faulted and the drive should stop now
 * (not the stopped-stream case above), else 0: the peer's, or, when its Fault frame is PEER
 * naming the third drive, that one's (where the group stop began). */
unsigned pm3r_peer_frame(pm3r_peer_watch *w, const pm3r_can_frame *f, uint32_t now_us);

/* An accepted setpoint (after the drive's own checks). The first after ENABLE starts the
 * stream: it is every peer's reference for silence, and the drive clock's new base. */
void pm3r_peer_setpoint(pm3r_peer_watch *w, uint32_t t_us, uint16_t seq);

/* The stream ended (ENABLE, DISABLE, a fault). */
void pm3r_peer_stream_end(pm3r_peer_watch *w);

/* While streaming, at stream time t: the node of a peer that is faulted (but for the stopped
 * stream) or, if silence is set, silent (it is then marked missing); 0 if none. */
unsigned pm3r_peer_check_stream(pm3r_peer_watch *w, uint32_t t_us, int silence);

/* Real time, each control cycle: the node of a heard peer that timed out (now missing), 0 if
 * none. Always 0 in lockstep. */
unsigned pm3r_peer_check_clock(pm3r_peer_watch *w, uint32_t now_us);

/* The node of the first peer that forbids ENABLE (missing or faulted), 0 if none. */
unsigned pm3r_peer_blocks_enable(const pm3r_peer_watch *w);

/* The node of the first peer that forbids CLEAR_FAULT, 0 if none: a missing peer; and, when
 * the drive's own fault is PEER, a peer in FAULT with a fault of its own (not PEER: else the
 * three, having stopped one another, could never be cleared). */
unsigned pm3r_peer_blocks_clear(const pm3r_peer_watch *w, int own_fault_is_peer);

#endif
