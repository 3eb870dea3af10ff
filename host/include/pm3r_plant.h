/* pm3r_plant.h: the C ABI of pm3r-plant's core (host/src/plant/), the simulated machine the
 * drives close their loops on: motors, lead screws, encoders and the mechanism.
 *
 * Everything here is portable and testable without a socket: the integrator (RK4 on the
 * reference's forward dynamics, pm3r_ref.h), the torque limit, the encoder model, the faults,
 * the plant bus frames (firmware/protocol/pm3r_plant.dbc, packed by the generated
 * pm3r_plant_can.c) and the lockstep and real-time bookkeeping. pm3r-plant's main adds the
 * SocketCAN socket, the clock and the log file. Built into libpm3r_ref.so. SI units; motor i is
 * chain i and drive node i (1..3 on the bus, index i-1 in arrays). See docs/plant.md. */
#ifndef PM3R_PLANT_H
#define PM3R_PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r_ref.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PM3R_PLANT_NODES 3

/* Plant bus frame IDs (pm3r_plant.dbc): PlantTorque_N at TORQUE_BASE + N. */
#define PM3R_PLANT_ID_TORQUE_BASE 0x200u
#define PM3R_PLANT_ID_ENCODER 0x210u
#define PM3R_PLANT_ID_QUERY 0x21Fu
#define PM3R_PLANT_LEN_TORQUE 12u
#define PM3R_PLANT_LEN_ENCODER 20u
#define PM3R_PLANT_LEN_QUERY 8u
/* N*m per raw unit of PlantTorque_N.tau (2^-24). */
#define PM3R_PLANT_TAU_LSB (1.0 / 16777216.0)

/* Bounds of the settings (pm3r-plant's options are checked against the same numbers). */
#define PM3R_PLANT_CYCLE_MIN_S 10e-6
#define PM3R_PLANT_CYCLE_MAX_S 0.1
#define PM3R_PLANT_SUBSTEPS_MAX 1000
#define PM3R_PLANT_CPR_MIN 2
#define PM3R_PLANT_CPR_MAX (1L << 30)
#define PM3R_PLANT_TORQUE_LIMIT_MAX 128.0 /* N*m: the frame's range */

typedef struct pm3r_plant_config {
    double cycle_s;           /* s: the control cycle, the plant's step between encoder frames */
    int substeps;             /* RK4 steps per cycle, 1..PM3R_PLANT_SUBSTEPS_MAX */
    long encoder_cpr;         /* counts per motor revolution, PM3R_PLANT_CPR_MIN..MAX */
    double torque_limit[3];   /* N*m > 0: the applied torque is clamped to +-this */
    int friction;             /* 1: the machine's friction acts on the shafts; 0: none */
    double phi0[3], dphi0[3]; /* rad, rad/s: the state at cycle 0 */
    /* Faults, s of plant time (INFINITY: never). Each acts from the first cycle boundary at or
     * after its time. frozen_at: encoder i's count stops changing (it keeps the count of that
     * boundary). jam_at: slider i is held fixed (see pm3r_plant_step). */
    double frozen_at[3];
    double jam_at[3];
} pm3r_plant_config;

/* The plant's state between cycles. Fields are read freely; change them only through the
 * functions below. */
typedef struct pm3r_plant {
    pm3r_ref_params params;
    pm3r_plant_config config;
    uint64_t cycles;            /* cycles integrated since cycle 0 */
    double t;                   /* s: cycles * cycle_s */
    double phi[3], dphi[3];     /* rad, rad/s */
    double work_tau[3];         /* J: work of the applied torque on shaft i since cycle 0 */
    double work_friction[3];    /* J: work of the friction torque on shaft i (<= 0) */
    int jammed[3];              /* 1: slider i is held (from its jam cycle on) */
    int frozen[3];              /* 1: encoder i is frozen at frozen_count[i] */
    int32_t frozen_count[3];
    uint64_t jam_cycle[3];      /* the cycle each fault acts from (UINT64_MAX: never) */
    uint64_t frozen_cycle[3];
} pm3r_plant;

/* One cycle as the log writes it: the state at the start of the cycle (time t), the torque held
 * over it, and the accelerations and friction at t with that torque. */
typedef struct pm3r_plant_row {
    double t;                             /* s */
    double phi[3], dphi[3], ddphi[3];     /* rad, rad/s, rad/s^2 */
    double theta[3], omega[3];            /* rad, rad/s: motor angles and speeds */
    double tau[3];                        /* N*m: applied at motor i's shaft, after the limit */
    double tau_friction[3];               /* N*m: friction acting on shaft i */
    double tau_reaction[3];               /* N*m: a jam's reaction on shaft i (0 if not jammed) */
    double kinetic_energy, potential_energy; /* J */
} pm3r_plant_row;

/* Defaults for a machine: 100 us cycle, 4 sub-steps, 2^20 counts/rev, limits at each motor's
 * torque_peak, friction on, start at home at rest, no faults. */
void pm3r_plant_config_default(const pm3r_ref_params *params, pm3r_plant_config *out);

/* Checks the settings and the start state (it must have a forward dynamics: reachable, not
 * singular) and that every count of each stroke fits the 32-bit count; applies faults due at
 * cycle 0. Returns 0, or PM3R_REF_ERR_ARG (a setting out of range) or the reference's code for the
 * start state, with a message; plant is then unusable. */
int pm3r_plant_init(pm3r_plant *plant, const pm3r_ref_params *params,
                    const pm3r_plant_config *config, char *err, size_t err_len);

/* Accelerations at a state with the applied torques tau held, the plant's friction setting, and
 * the jammed sliders held: their shafts get the reaction torque (tau_reaction) that keeps their
 * accelerations at zero. Returns 0 or the reference's code with a message. */
int pm3r_plant_accel(const pm3r_plant *plant, const double phi[3], const double dphi[3],
                     const double tau[3], pm3r_ref_fd_output *out, double tau_reaction[3],
                     char *err, size_t err_len);

/* One control cycle: tau (N*m, applied: limit it first) held over cycle_s, integrated by
 * substeps classical RK4 steps (order 4) on (phi, dphi) and the work integrals. Fills row (may
 * be NULL) with the state at the cycle's start. Afterwards the faults due at the new cycle
 * boundary take effect: a jam stops its slider by a plastic impact (the velocity jump the
 * impulse on that shaft gives, so its speed becomes 0) and holds it from then on. Returns 0, or
 * the reference's code with a message (the state is then unchanged). */
int pm3r_plant_step(pm3r_plant *plant, const double tau[3], pm3r_plant_row *row, char *err,
                    size_t err_len);

/* The torque applied at motor node (1..3): 0 if not active, else tau_cmd clamped to
 * +-torque_limit; *limited (may be NULL) says whether the clamp acted. */
double pm3r_plant_limit(const pm3r_plant *plant, int node, double tau_cmd, int active, int *limited);

/* Nearest count of a motor angle: round(theta cpr / 2 pi), halves away from zero. Returns 0,
 * or PM3R_REF_ERR_INPUT_LIMIT when the count does not fit an int32 (or theta is not finite)
 * or PM3R_REF_ERR_ARG for a cpr out of range. */
int pm3r_plant_quantise(double theta, long cpr, int32_t *count);

/* The counts the encoders show now (frozen ones at their frozen count). Returns 0 or
 * PM3R_REF_ERR_INPUT_LIMIT / the reference's code (a motor angle beyond the count's range). */
int pm3r_plant_encoder(const pm3r_plant *plant, int32_t count[3], char *err, size_t err_len);

/* ---- Frames ---- */

enum { PM3R_PLANT_FRAME_FD = 1, PM3R_PLANT_FRAME_EXT = 2, PM3R_PLANT_FRAME_RTR = 4, PM3R_PLANT_FRAME_ERR = 8 };

typedef struct pm3r_plant_frame {
    uint32_t id;  /* 11 or 29 bits (flags) */
    uint8_t len;  /* bytes, <= 64 */
    uint8_t flags;
    uint8_t data[64];
} pm3r_plant_frame;

/* Why a frame was refused: the keys of pm3r-plant's summary. */
enum {
    PM3R_PLANT_REFUSED_ID = 0,    /* not a frame the plant takes (or extended, RTR, error) */
    PM3R_PLANT_REFUSED_LENGTH,    /* a plant frame of the wrong length */
    PM3R_PLANT_REFUSED_VALUE,     /* PlantQuery.node outside 1..3 */
    PM3R_PLANT_REFUSED_CYCLE,     /* a torque for another cycle (lockstep) or older (real time) */
    PM3R_PLANT_REFUSED_DUPLICATE, /* a second torque from a node for the same cycle */
    PM3R_PLANT_REFUSALS
};
const char *pm3r_plant_refusal_name(int reason);

enum { PM3R_PLANT_MSG_TORQUE = 1, PM3R_PLANT_MSG_QUERY = 2 };

typedef struct pm3r_plant_msg {
    int kind;        /* PM3R_PLANT_MSG_* */
    int node;        /* 1..3 */
    uint32_t cycle;  /* torque: the PlantEncoder cycle it was computed from */
    double tau;      /* N*m, torque command before the limit */
    int active, hold;
} pm3r_plant_msg;

/* A received frame to a message: returns PM3R_PLANT_MSG_TORQUE or _QUERY with msg filled, or -1
 * with *reason (PM3R_PLANT_REFUSED_ID, _LENGTH or _VALUE). */
int pm3r_plant_frame_parse(const pm3r_plant_frame *frame, pm3r_plant_msg *msg, int *reason);

/* PlantEncoder(cycle, counts, time_us). */
void pm3r_plant_encoder_frame(uint32_t cycle, const int32_t count[3], uint32_t time_us,
                              pm3r_plant_frame *out);
/* PlantTorque_node (what a drive sends; for tests and tools): 0, or PM3R_REF_ERR_ARG for a node
 * outside 1..3 or a torque outside the frame's range. */
int pm3r_plant_torque_frame(int node, uint32_t cycle, double tau, int active, int hold,
                            pm3r_plant_frame *out);
/* PlantQuery(node). */
void pm3r_plant_query_frame(int node, pm3r_plant_frame *out);
/* A received PlantEncoder back to its fields: 0, or -1 (not a PlantEncoder of 20 bytes). */
int pm3r_plant_encoder_parse(const pm3r_plant_frame *frame, uint32_t *cycle, int32_t count[3],
                             uint32_t *time_us);

/* ---- Lockstep: the plant advances cycle k once all three torques for k are in ---- */

typedef struct pm3r_plant_lockstep {
    uint32_t cycle;             /* the cycle being collected (the last PlantEncoder sent) */
    int have[3];
    double tau[3];              /* N*m, commands before the limit */
    int active[3], hold[3];
} pm3r_plant_lockstep;

void pm3r_plant_lockstep_start(pm3r_plant_lockstep *ls, uint32_t cycle);
/* A torque message: 0 (taken), or -1 with *reason PM3R_PLANT_REFUSED_CYCLE (another cycle) or
 * _DUPLICATE (the node's torque for this cycle is already in; the first one stands). */
int pm3r_plant_lockstep_offer(pm3r_plant_lockstep *ls, const pm3r_plant_msg *msg, int *reason);
int pm3r_plant_lockstep_ready(const pm3r_plant_lockstep *ls);
/* Nodes whose torque is not in: missing[i] = 1 for node i+1; returns how many. */
int pm3r_plant_lockstep_missing(const pm3r_plant_lockstep *ls, int missing[3]);

/* ---- Real time: the plant advances every period with each node's latest torque ---- */

typedef struct pm3r_plant_realtime {
    double tau[3];              /* N*m: each node's latest command (0 before the first) */
    int active[3], hold[3];
    int seen[3];                /* 1: a torque from the node has been taken */
    int fresh[3];               /* 1: one came in this period */
    uint32_t last_cycle[3];
} pm3r_plant_realtime;

void pm3r_plant_realtime_start(pm3r_plant_realtime *rt);
/* A torque message while the plant's current cycle is `cycle`: taken (0) if it is not newer
 * than cycle and newer than the node's last one; else -1 with *reason _CYCLE (from the future,
 * or older) or _DUPLICATE (the same cycle again). */
int pm3r_plant_realtime_offer(pm3r_plant_realtime *rt, const pm3r_plant_msg *msg, uint32_t cycle,
                              int *reason);
/* At the end of a period: missing[i] = 1 for each node with no fresh torque (its last one is
 * held); clears the fresh marks; returns how many were missing. */
int pm3r_plant_realtime_take(pm3r_plant_realtime *rt, int missing[3]);

#ifdef __cplusplus
}
#endif
#endif
