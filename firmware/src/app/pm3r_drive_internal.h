/* pm3r_drive_internal.h: what the drive application's files share (private to firmware/src/app;
 * the public API is pm3r/pm3r_drive.h). The drive is split by role:
 *   pm3r_drive.c        init: configuration, machine, port checks, start, error texts
 *   pm3r_drive_rx.c     frames in: ID and length checks, setpoints, wrench, commands, poll
 *   pm3r_drive_state.c  the command state machine, faults and the safe outputs
 *   pm3r_drive_cycle.c  the control cycle: interpolation, core step, watchdog, lockstep, tick
 *   pm3r_drive_loop.c   the closed loop's glue: encoder counts, servo steps, torque out
 *   pm3r_drive_tx.c     frames out: Heartbeat, Status, Compact, Decomp, Servo
 *   pm3r_drive_f32.c    the float variant of every step that depends on the core variant
 *   pm3r_drive_q31.c    its fixed-point twin (same names with _q31, same shapes)
 * No other file has a variant branch: they call a twin through PM3R_DRIVE_RUNNING. */
#ifndef PM3R_DRIVE_INTERNAL_H
#define PM3R_DRIVE_INTERNAL_H

#include <stdint.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_param.h"
#include "pm3r_can.h"
#include "pm3r_drive_q31.h"
#include "pm3r_interp.h"

/* ---- Small helpers ------------------------------------------------------------------------ */

/* Signed difference a - b of two wrapping microsecond times. */
static inline int32_t pm3r_drive_time_diff(uint32_t a, uint32_t b)
{
    const uint32_t d = a - b;
    return d <= (uint32_t)INT32_MAX ? (int32_t)d : -(int32_t)(~d) - 1;
}

/* A saturating event counter. */
static inline void pm3r_drive_count(uint32_t *counter)
{
    if (*counter != UINT32_MAX) {
        ++*counter;
    }
}

static inline const pm3r_drive_knot *pm3r_drive_knot_at(const pm3r_drive *d, unsigned k)
{
    return &d->knot[(d->knot_first + k) % PM3R_DRIVE_KNOTS];
}

static inline const pm3r_drive_knot *pm3r_drive_knot_newest(const pm3r_drive *d)
{
    return pm3r_drive_knot_at(d, (unsigned)d->knot_count - 1u);
}

/* The port's nanosecond clock (0 without one): times the core step a status reports. */
static inline uint32_t pm3r_drive_clock_ns(const pm3r_drive *d)
{
    return d->port.clock.ns != NULL ? d->port.clock.ns(d->port.clock.context) : 0u;
}

static inline int pm3r_drive_closed_loop(const pm3r_drive *d)
{
    return d->config.closed_loop != 0u;
}

/* The watchdog and the lead (us) a cycle period allows: the watchdog at least two cycles and
 * at most 10 s, the lead at most PM3R_DRIVE_LEAD_MAX_US and a whole number of cycles (so the
 * cycles still fall on the setpoints' times). */
static inline int pm3r_drive_timing_ok(uint32_t watchdog_us, uint32_t lead_us, uint32_t cycle_us)
{
    return cycle_us > 0u && watchdog_us >= 2u * cycle_us && watchdog_us <= 10000000u &&
           lead_us <= PM3R_DRIVE_LEAD_MAX_US && lead_us % cycle_us == 0u;
}

/* ---- The core variant --------------------------------------------------------------------- */

/* 1 if the q31 core runs (the only one built, or the one configured). The closed loop's servo
 * is the same variant as the core: the q31 drive's loops are pm3r_servo_*_q31, on the q31
 * core's values, with no float in between. */
static inline int pm3r_drive_running_q31(const pm3r_drive *d)
{
    (void)d;
#if PM3R_DRIVE_HAVE_Q31 && PM3R_DRIVE_HAVE_F32
    return d->config.variant == PM3R_DRIVE_Q31;
#else
    return PM3R_DRIVE_HAVE_Q31;
#endif
}

/* fn_q31(...) if q31, else fn_f32(...): the one place that chooses a variant. A build without
 * one of them names only the other's functions, so that a build without the float core has
 * no float in its control cycle (tools/fw_nofloat.py proves it on the q31 images). */
#if PM3R_DRIVE_HAVE_Q31 && PM3R_DRIVE_HAVE_F32
#define PM3R_DRIVE_VARIANT(q31, fn, ...) ((q31) ? fn##_q31(__VA_ARGS__) : fn##_f32(__VA_ARGS__))
#elif PM3R_DRIVE_HAVE_Q31
#define PM3R_DRIVE_VARIANT(q31, fn, ...) ((void)(q31), fn##_q31(__VA_ARGS__))
#else
#define PM3R_DRIVE_VARIANT(q31, fn, ...) ((void)(q31), fn##_f32(__VA_ARGS__))
#endif
/* The twin of the variant drive d runs. */
#define PM3R_DRIVE_RUNNING(d, fn, ...) PM3R_DRIVE_VARIANT(pm3r_drive_running_q31(d), fn, __VA_ARGS__)

/* One cycle's setpoint in the running variant's form. */
typedef union pm3r_drive_cycle_point {
    pm3r_drive_point f32;
    pm3r_setpoint_q31 q31;
} pm3r_drive_cycle_point;

/* This axis' values of one core step: the wire values (decomposition only on the full path),
 * and q, qd, qdd and tau for the servo output and loops, in the running core's own numbers. */
typedef struct pm3r_drive_step {
    pm3r_drive_axis v;
    float q, qd, qdd, tau;                   /* the float core's (m, m/s, m/s^2, N*m) */
    int32_t q_q31, qd_q31, qdd_q31, tau_q31; /* the q31 core's (Q3.28, Q6.25, Q9.22, Q10.21) */
} pm3r_drive_step;

/* The part of a drive a machine (and the servo gains) determine: made and checked by
 * pm3r_drive_prepare_machine without touching a drive (pm3r_drive_init's first half), put in
 * force by pm3r_drive_init or, for a parameter set from the bus, pm3r_drive_take_machine. */
typedef struct pm3r_drive_machine_parts {
    pm3r_drive_core core;
    pm3r_drive_loop loop;
    float rad_per_m;
    int32_t rad_per_m_q;
    uint8_t rad_per_m_fb;
} pm3r_drive_machine_parts;

/* The twins, declared once for both variants (pm3r_drive_f32.c, pm3r_drive_q31.c):
 *   loop_arm        arms the servo loops bumplessly at count (pm3r_servo_arm)
 *   loop_holding    1 if the loops hold
 *   loop_hold       the loops hold the angle measured last (pm3r_servo_hold)
 *   loop_set_ff     the FF switches d->ff_torque, d->ff_friction into the loops
 *   loop_step       one servo step on d->count, following mid (NULL: holding); writes the
 *                   Servo frame's fields of d and the torque in 2^-27 N*m to *tau_wire;
 *                   returns 1 if the following error went over its maximum
 *   seg_setup       sets up seg[slot] between k0 and k1
 *   seg_eval        the point at t of seg[seg_cur]
 *   point_at_knot   knot k as a point
 *   extrapolate     the point dt_us after knot k by its Taylor series
 *   core_run        the core on one point (timed into *ns if not NULL, only when it accepts),
 *                   this axis' values into *s and d->servo's setpoints; returns pm3r_status
 *   wrench_set      the wrench in force from its wire values [force, point, moment][x, y, z]
 *   parts_make      the core's instance from machine (and the servo's from *sp, if not NULL)
 *                   and rad/m for a screw of lead m; returns a pm3r_drive_err */
#define PM3R_DRIVE_TWINS(v)                                                                       \
    void pm3r_drive_loop_arm_##v(pm3r_drive *d, int32_t count);                                   \
    int pm3r_drive_loop_holding_##v(const pm3r_drive *d);                                         \
    void pm3r_drive_loop_hold_##v(pm3r_drive *d);                                                 \
    void pm3r_drive_loop_set_ff_##v(pm3r_drive *d);                                               \
    int pm3r_drive_loop_step_##v(pm3r_drive *d, const pm3r_drive_step *mid, int32_t *tau_wire);   \
    void pm3r_drive_seg_setup_##v(pm3r_drive *d, unsigned slot, const pm3r_drive_knot *k0,           \
                                  const pm3r_drive_knot *k1);                                     \
    void pm3r_drive_seg_eval_##v(const pm3r_drive *d, uint32_t t, pm3r_drive_cycle_point *pt); \
    void pm3r_drive_point_at_knot_##v(const pm3r_drive_knot *k, pm3r_drive_cycle_point *pt);      \
    void pm3r_drive_extrapolate_##v(const pm3r_drive_knot *k, uint32_t dt_us, pm3r_drive_cycle_point *pt); \
    int pm3r_drive_core_run_##v(pm3r_drive *d, const pm3r_drive_cycle_point *pt, int full, uint32_t *ns, \
                                pm3r_drive_step *s);                                              \
    void pm3r_drive_wrench_set_##v(pm3r_drive *d, const int32_t raw[3][3]);                       \
    int pm3r_drive_parts_make_##v(const pm3r_machine *machine, double lead, const pm3r_servo_params *sp, \
                                  pm3r_drive_machine_parts *p);
PM3R_DRIVE_TWINS(f32)
PM3R_DRIVE_TWINS(q31)

/* ---- Frames out (pm3r_drive_tx.c) --------------------------------------------------------- */

/* Sends data as the frame of this node at base + node (FD, BRS); a port failure is counted. */
void pm3r_drive_send(pm3r_drive *d, uint32_t base, const uint8_t *data, uint8_t len);
void pm3r_drive_send_heartbeat(pm3r_drive *d);
void pm3r_drive_heartbeat_if_due(pm3r_drive *d);
/* The answer to one setpoint in the profile in force: the full Status (VERIFICATION, or a
 * REQUEST_STATUS pending) or the Compact frame. Returns 1 if the full Status went out (the
 * Servo frame goes with it in closed loop). */
int pm3r_drive_send_status(pm3r_drive *d, uint16_t seq);
void pm3r_drive_send_servo(pm3r_drive *d, uint16_t seq);
/* After a reported step: the Decomp if one is wanted. */
void pm3r_drive_decomp_if_wanted(pm3r_drive *d, uint16_t seq);

/* ---- State and faults (pm3r_drive_state.c) ------------------------------------------------ */

/* Hands d->servo to the port. */
void pm3r_drive_servo_write(pm3r_drive *d);
/* The servo output of a state without a valid step: theta held, no speed, no torque. */
void pm3r_drive_servo_rest(pm3r_drive *d, uint8_t active, uint8_t hold);
/* The reported values once no valid step stands behind them: q held, the rest 0. */
void pm3r_drive_last_rest(pm3r_drive *d);
void pm3r_drive_clear_stream(pm3r_drive *d);
/* Enters FAULT with the safe output, and says so once (Fault frame). */
void pm3r_drive_raise_fault(pm3r_drive *d, pm3r_drive_fault fault, int core_status, int32_t detail);
/* Group stop: a peer's verdict (pm3r_peer.h, node 0: none) stops an IDLE or ENABLED drive;
 * returns 1 if it did. */
int pm3r_drive_peer_fault(pm3r_drive *d, unsigned node);
/* The power stage (the port's axis fault()), read in IDLE and ENABLED: a fault raises
 * POWER_STAGE with its code as the detail; returns 1 if it did. */
int pm3r_drive_power_fault(pm3r_drive *d);
/* The state machine's answer to a command in range: the result, and the transition if any. */
pm3r_drive_result pm3r_drive_answer(pm3r_drive *d, const struct pm3r_can_command_1_t *c);

/* ---- The control cycle (pm3r_drive_cycle.c) ----------------------------------------------- */

/* Sets up segment j of the stream (0: knot[first] to the next, 1: the pair after it) in its
 * slot, unless it is set up or its second knot has not arrived. */
void pm3r_drive_segment_ready(pm3r_drive *d, unsigned j);
/* Lockstep: runs the cycles due up to t, reports the one at t, and answers setpoint seq. */
void pm3r_drive_lockstep_advance(pm3r_drive *d, uint32_t t, uint16_t seq);

/* ---- The closed loop's glue (pm3r_drive_loop.c) ------------------------------------------- */

/* Reads the encoder into d->count (or predicts it within encoder_hold_cycles); returns 1 if a
 * count stands behind this cycle, else encoder_read's 0 or its negative error. */
int pm3r_drive_loop_read(pm3r_drive *d);
/* Motor off (IDLE, BOOT, or no count ever read): torque 0, not active. */
void pm3r_drive_loop_off(pm3r_drive *d);
/* The safe state with feedback: hold the last angle read, FF off. */
void pm3r_drive_loop_hold(pm3r_drive *d);
void pm3r_drive_loop_set_ff(pm3r_drive *d);
/* A cycle with no core step behind it: the loops step holding (FAULT, before the first
 * setpoint). */
void pm3r_drive_loop_step_holding(pm3r_drive *d);
/* A cycle that follows the core step mid (arming the loops first if they were not following);
 * returns 1 if the following error went over its maximum. */
int pm3r_drive_loop_follow(pm3r_drive *d, const pm3r_drive_step *mid);

/* ---- The machine's parts and the parameter service (pm3r_drive.c, pm3r_param.c) ----------- */

/* PM3R_DRIVE_OK, or PM3R_DRIVE_ERR_MACHINE (the core, its number format or the servo refuses
 * the machine) or PM3R_DRIVE_ERR_CONFIG (the servo refuses the gains); config must have passed
 * pm3r_drive_init's checks (a running drive's config with other gains). */
pm3r_drive_err pm3r_drive_prepare_machine(const pm3r_drive_config *config, const pm3r_machine *machine,
                                          pm3r_drive_machine_parts *parts);

/* For the parameter service (pm3r_param.c), in IDLE only: puts in force the parts prepared
 * for machine with config (d's, with other gains perhaps: those are taken), and sends a
 * heartbeat with the new set's ID (d->param.id, set by the caller first). */
void pm3r_drive_take_machine(pm3r_drive *d, const pm3r_machine *machine, const pm3r_drive_config *config,
                             const pm3r_drive_machine_parts *parts);

/* The machine and gains in force at init (pm3r_drive_init). */
void pm3r_param_init(pm3r_param_state *s, const pm3r_machine *m, const struct pm3r_drive_config *gains);

/* A ParamRequest_N of this drive (its length checked): answered at once, or queued for
 * pm3r_param_work. No floating point, bounded time. */
void pm3r_param_on_request(struct pm3r_drive *d, const uint8_t *data);

/* The node of the first peer heard with a set other than this drive's (its ID in *peer_id),
 * or 0. */
unsigned pm3r_param_peer_mismatch(const struct pm3r_drive *d, uint32_t *peer_id);

#endif
