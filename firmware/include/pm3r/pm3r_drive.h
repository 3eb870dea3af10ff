/* pm3r_drive.h: the portable drive application of one pm3r axis: the CAN protocol of
 * firmware/protocol/pm3r.dbc, a state machine, a control cycle that interpolates the setpoint
 * stream and runs the core (float or fixed point), a watchdog, and the setpoints it hands to
 * the axis' servo loops. It reaches the hardware only through a pm3r_port (pm3r_port.h).
 *
 * One drive per axis: node N (1..3) drives chain N-1, receives Command_N and the broadcast
 * Setpoint and Wrench, and sends Status_N, Decomp_N, Heartbeat_N and Fault_N. Every drive runs
 * the whole core (all three chains) and reports its own chain.
 *
 * States (the DBC's values):
 *   BOOT     after pm3r_drive_init; pm3r_drive_start sends the boot heartbeat and enters IDLE
 *   IDLE     servo off (active 0, tau 0, omega 0, theta held); setpoints refused
 *   ENABLED  streaming: each cycle interpolates the setpoints, runs the core, outputs
 *            theta = 2 pi q / lead, omega = 2 pi qd / lead and tau (FEEDFORWARD mode) or 0
 *            (POSITION mode). Before the first setpoint after ENABLE: the safe output.
 *   FAULT    the safe output: servo on, theta held at its last valid value, omega 0, tau 0
 *            (hold 1). Entered when a core step refuses (fault CORE, with its pm3r_status),
 *            on the watchdog (fault WATCHDOG), when a peer drive stops (fault PEER, group
 *            stop: pm3r_peer.h) or when the power stage reports a fault (fault POWER_STAGE,
 *            the port's axis fault(), read every control cycle in IDLE and ENABLED and at
 *            ENABLE; detail its code; the closed loop's torque is then 0, motor off, not
 *            held); left only by CLEAR_FAULT, to IDLE.
 * Commands: PING in any state; ENABLE from IDLE; DISABLE from ENABLED; CLEAR_FAULT from FAULT;
 * SET_MODE in IDLE (output mode, decomposition stream, profile, watchdog and lead; INVALID and
 * nothing changed if the watchdog or the lead does not fit the cycle); REQUEST_DECOMP and
 * REQUEST_STATUS in ENABLED; SET_FF in any state. The profile chooses the answer to a setpoint:
 * Status (VERIFICATION, the default) or Compact (COMPACT; the full Status when a REQUEST_STATUS
 * is pending). Anything else is refused
 * (counted, state unchanged, acknowledged as REFUSED_STATE), and so are ENABLE while a peer is
 * missing or faulted and CLEAR_FAULT while pm3r_peer_blocks_clear says so.
 *
 * Frame checks, before a frame can touch the state: the ID (unknown or extended: ignored and
 * counted; another node's frames: only the peer watch reads them), CAN FD with the exact
 * length of its message (else counted as bad length), every field within its DBC range and the setpoint and wrench
 * within the machine's limits (else bad range), then the state: setpoints only when ENABLED,
 * with a time stamp after the newest one (else refused), and a step from the newest one that
 * a trajectory within the machine's jerk limit can make (else bad range: pm3r_plausible.h). A
 * sequence gap is counted and flagged in the next status; that setpoint is still used.
 *
 * Interpolation. Between two setpoints each quantity is interpolated from its own samples and
 * those of its next derivatives, never by differentiating a lower one (which would amplify the
 * position's quantisation by about 60 / h^2 into the acceleration):
 *   phi    quintic Hermite from phi, dphi, ddphi
 *   dphi   quintic Hermite from dphi, ddphi, dddphi
 *   ddphi  cubic Hermite from ddphi, dddphi
 *   dddphi the derivative of that cubic
 * Each reproduces any quintic trajectory exactly, and at a setpoint's time the values are the
 * setpoint's own.
 *
 * Time. Drive time is in microseconds (uint32, compared modulo 2^32), on the setpoints' time
 * base once streaming: the first setpoint after ENABLE sets the clock to its time stamp (real
 * time: minus config.lead_us, the lead the host streams with, so that the first setpoint
 * arrives as far ahead as the later ones; until its time the drive gives the safe output), and
 * the control cycles fall at that time plus multiples of the cycle period. After that the
 * clock runs on the drive's own timer: it follows the stream by that one offset, with no slew
 * (the drift this allows: docs/protocol.md).
 *   Lockstep (deterministic): an accepted setpoint at t runs the cycles due before t, then one
 *   step at exactly t, whose values the status reports; then the Decomp (if asked for) and a
 *   heartbeat if one is due. Output order for one setpoint: [Fault] Status [Decomp]
 *   [Heartbeat].
 *   Real time: the port calls pm3r_drive_tick every cycle period. A cycle interpolates
 *   between the two setpoints around its time; if the newest setpoint is already behind it,
 *   it holds the newest setpoint (an underrun, counted and flagged). When a cycle passes a
 *   setpoint's time, its values go out as that setpoint's status. The host must stream ahead
 *   of the drive's clock by at least one setpoint period (see firmware/protocol/README.md).
 * Watchdog: a fault when, in real time, the drive clock runs watchdog_us past the newest
 * setpoint (or past the ENABLE without any setpoint), or, in both modes, when a setpoint's
 * time stamp is more than watchdog_us after the previous one (the stream had a hole longer
 * than the watchdog allows).
 *
 * Closed loop (config.closed_loop, docs/servo.md): every control cycle reads the encoder
 * (port encoder_read), runs the servo loops (pm3r_servo.h) on the core's values at the middle
 * of the cycle (t + T/2: the torque is held over [t, t + T]) and writes the torque (port
 * torque_write); a Servo_N frame follows each Status_N. Faults ENCODER (no new count in a
 * cycle) and FOLLOWING_ERROR; in FAULT (and ENABLED before the first setpoint) the loops hold
 * the angle measured at the fault, feedforward off. In lockstep a setpoint in FAULT still
 * advances the cycles to its time (the hold runs on the plant) and is answered by Status and
 * Servo, though refused as a trajectory point. Lockstep cycles run on the grid only: a
 * setpoint's status is the cycle at its time (or the last before it).
 *
 * Storage: the caller provides the pm3r_drive (static or on the stack); no heap, no globals. */
#ifndef PM3R_DRIVE_H
#define PM3R_DRIVE_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r_core_f32.h"
#include "pm3r_peer.h"
#include "pm3r_port.h"
#include "pm3r_servo.h"

#include "pm3r_core_q31.h"

/* Whether the fixed-point core's code is built in: firmware/app.mk sets PM3R_DRIVE_HAVE_Q31;
 * without it a drive asked for the q31 variant refuses with PM3R_DRIVE_ERR_VARIANT. The
 * structs below hold both variants' forms either way, so that pm3r_drive has one layout. */
#ifndef PM3R_DRIVE_HAVE_Q31
#define PM3R_DRIVE_HAVE_Q31 0
#endif
/* The float core, built in unless a build leaves it out (PM3R_DRIVE_HAVE_F32=0: the q31 drive
 * images for FPU-less cores, firmware/app.mk), so that no float reaches their control cycle. */
#ifndef PM3R_DRIVE_HAVE_F32
#define PM3R_DRIVE_HAVE_F32 1
#endif
#if !PM3R_DRIVE_HAVE_F32 && !PM3R_DRIVE_HAVE_Q31
#error "a drive needs at least one core variant"
#endif

/* Setpoints buffered: the one behind the clock, those ahead, one in transit, so real time can
 * stream at most KNOTS - 2 periods ahead (the lead). A Linux host without a real-time kernel
 * sends a setpoint a few ms late now and then (tens of ms in a guest under load), and the lead
 * must cover a period plus that: 32 gives 30 periods, 30 ms at 1 kHz (28 ms as the lead's 4 ms
 * steps go). A power of two, so that the ring's % is a mask on every CPU. 56 bytes a knot:
 * 1,792 bytes in the pm3r_drive struct (8 knots: 448). A build may set another power of two
 * (a target.mk's TARGET_DRIVE_KNOTS): the M0+ image, in 16 KiB of RAM, takes 16, so its host may
 * lead by at most 14 periods. */
#ifndef PM3R_DRIVE_KNOTS
#define PM3R_DRIVE_KNOTS 32u
#endif
/* The largest lead_us (the DBC's lead_ms range), and lead_ms's step on the wire. */
#define PM3R_DRIVE_LEAD_MAX_US 1020000u
#define PM3R_DRIVE_LEAD_LSB_US 4000u
/* The largest peer_timeout_periods and peer_heartbeat_periods. */
#define PM3R_DRIVE_PEER_PERIODS_MAX 100u
/* The largest encoder_hold_cycles: a prediction from the last speed stays near the truth for a
 * few cycles only (docs/servo.md). */
#define PM3R_DRIVE_ENCODER_HOLD_MAX 100u
/* Frames handled per pm3r_drive_poll call at most (a bounded loop). */
#define PM3R_DRIVE_POLL_MAX 64u

/* One error space: each negative number has one meaning wherever it is returned, so the
 * enums keep apart: pm3r_status -1..-8 (the core, pm3r_status.h), pm3r_port_err -16..-18,
 * pm3r_drive_err -32..-37, pm3r_servo_err -48..-50 (pm3r_servo.h). */
typedef enum pm3r_drive_err {
    PM3R_DRIVE_OK = 0,
    PM3R_DRIVE_ERR_ARG = -32,     /* a NULL pointer */
    PM3R_DRIVE_ERR_CONFIG = -33,  /* a configuration field out of range */
    PM3R_DRIVE_ERR_MACHINE = -34, /* machine parameters the core refuses or its format cannot hold */
    PM3R_DRIVE_ERR_VARIANT = -35, /* the core variant asked for is not built into this program */
    PM3R_DRIVE_ERR_PORT = -36,    /* the port lacks a required function (pm3r_port.h) */
    PM3R_DRIVE_ERR_STATE = -37,   /* the call does not fit the drive's state or timing mode */
    /* A port's own result, handed on (pm3r_drive_poll): the same numbers as pm3r_port_err. */
    PM3R_DRIVE_ERR_PORT_AGAIN = PM3R_PORT_ERR_AGAIN,
    PM3R_DRIVE_ERR_PORT_IO = PM3R_PORT_ERR_IO,
    PM3R_DRIVE_ERR_PORT_DOWN = PM3R_PORT_ERR_DOWN
} pm3r_drive_err;

typedef enum pm3r_drive_variant { PM3R_DRIVE_F32 = 0, PM3R_DRIVE_Q31 = 1 } pm3r_drive_variant;
typedef enum pm3r_drive_timing { PM3R_DRIVE_LOCKSTEP = 0, PM3R_DRIVE_REALTIME = 1 } pm3r_drive_timing;

/* The DBC's value tables. */
typedef enum pm3r_drive_state {
    PM3R_DRIVE_BOOT = 0,
    PM3R_DRIVE_IDLE = 1,
    PM3R_DRIVE_ENABLED = 2,
    PM3R_DRIVE_FAULT = 3
} pm3r_drive_state;

typedef enum pm3r_drive_fault {
    PM3R_DRIVE_FAULT_NONE = 0,
    PM3R_DRIVE_FAULT_CORE = 1,
    PM3R_DRIVE_FAULT_WATCHDOG = 2,
    PM3R_DRIVE_FAULT_ENCODER = 3,        /* closed loop: no new encoder count in a cycle */
    PM3R_DRIVE_FAULT_FOLLOWING_ERROR = 4, /* closed loop: |theta_cmd - theta| > the maximum */
    PM3R_DRIVE_FAULT_PEER = 5, /* group stop (pm3r_peer.h): detail names the peer */
    PM3R_DRIVE_FAULT_PARAMS = 6, /* ENABLE while a peer holds another parameter set (pm3r_param.h) */
    PM3R_DRIVE_FAULT_POWER_STAGE = 7 /* the port's power stage reports a fault: detail its code */
} pm3r_drive_fault;

typedef enum pm3r_drive_command {
    PM3R_DRIVE_CMD_PING = 0,
    PM3R_DRIVE_CMD_ENABLE = 1,
    PM3R_DRIVE_CMD_DISABLE = 2,
    PM3R_DRIVE_CMD_CLEAR_FAULT = 3,
    PM3R_DRIVE_CMD_SET_MODE = 4,
    PM3R_DRIVE_CMD_REQUEST_DECOMP = 5,
    PM3R_DRIVE_CMD_SET_FF = 6, /* any state: ff_torque, ff_friction (closed loop; bumpless) */
    PM3R_DRIVE_CMD_REQUEST_STATUS = 7 /* ENABLED: the next answer is the full Status */
} pm3r_drive_command;

typedef enum pm3r_drive_result {
    PM3R_DRIVE_RESULT_OK = 0,
    PM3R_DRIVE_RESULT_REFUSED_STATE = 1,
    PM3R_DRIVE_RESULT_INVALID = 2
} pm3r_drive_result;

typedef enum pm3r_drive_output_mode {
    PM3R_DRIVE_MODE_POSITION = 0,   /* theta and omega; torque feedforward 0 */
    PM3R_DRIVE_MODE_FEEDFORWARD = 1 /* theta, omega and the feedforward torque */
} pm3r_drive_output_mode;

/* What the drive answers each setpoint with (SET_MODE profile). */
typedef enum pm3r_drive_profile {
    PM3R_DRIVE_PROFILE_VERIFICATION = 0, /* Status (and Servo in closed loop): every value */
    PM3R_DRIVE_PROFILE_COMPACT = 1       /* Compact: what a controller needs each period */
} pm3r_drive_profile;

/* Frame bases: a node's frame ID is base + node (the DBC's messages). */
#define PM3R_DRIVE_ID_FAULT 0x010u
#define PM3R_DRIVE_ID_COMMAND 0x020u
#define PM3R_DRIVE_ID_SETPOINT 0x080u
#define PM3R_DRIVE_ID_WRENCH 0x081u
#define PM3R_DRIVE_ID_SETPOINT_COMPACT 0x082u
#define PM3R_DRIVE_ID_STATUS 0x100u
#define PM3R_DRIVE_ID_DECOMP 0x110u
#define PM3R_DRIVE_ID_SERVO 0x120u
#define PM3R_DRIVE_ID_COMPACT 0x130u
#define PM3R_DRIVE_ID_HEARTBEAT 0x700u
#define PM3R_DRIVE_ID_PARAM_REPLY 0x580u
#define PM3R_DRIVE_ID_PARAM_REQUEST 0x600u
#define PM3R_DRIVE_NODE_MIN 1u
#define PM3R_DRIVE_NODE_MAX 3u

typedef struct pm3r_drive_config {
    uint8_t node;                       /* 1..3 */
    pm3r_drive_variant variant;         /* default PM3R_DRIVE_F32 */
    pm3r_drive_timing timing;           /* default PM3R_DRIVE_LOCKSTEP */
    uint32_t cycle_period_us;           /* control cycle, default 100 (10 kHz); 10..10000 */
    uint32_t watchdog_us;               /* default 5000 (five periods of the nominal 1 kHz
                                         * stream); at least 2 cycle periods, at most 10 s */
    uint32_t lead_us;                   /* real time: the first setpoint after ENABLE sets the
                                         * clock to its time minus this (how far ahead the host
                                         * streams); default 0; a whole number of cycle periods,
                                         * at most PM3R_DRIVE_LEAD_MAX_US. SET_MODE sets it and
                                         * the watchdog (watchdog_ms, lead_ms) */
    uint32_t heartbeat_period_us;       /* default 100000; at least one cycle period */
    pm3r_drive_output_mode output_mode; /* at boot, default FEEDFORWARD */
    /* Group stop (pm3r_peer.h): setpoint periods a peer may stay silent while streaming,
     * default 3, 1..100; 0: no peers watched (a drive alone on its bus). */
    uint8_t peer_timeout_periods;
    uint8_t peer_heartbeat_periods; /* real time: heartbeat periods, default 3, 1..100 */
    uint32_t peer_period_us;        /* the stream's period if known; 0 (default): measured */
    /* Closed loop (docs/servo.md): the servo loops run in the drive on the port's encoder
     * and write the torque (pm3r_port encoder_read, torque_write). Open loop by default. */
    uint8_t closed_loop;                /* 0 (default): open loop; 1: closed loop */
    uint32_t encoder_cpr;               /* counts per revolution, default 2^20; 2^8..2^24 */
    double kp;                          /* 1/s, position loop gain, default 50; (0, pi fv] */
    double fv;                          /* Hz, velocity loop crossover, default 100; fv T <= 1/4 */
    double fi;                          /* Hz, integral corner, default 20; [0, fv / 2] */
    double following_error_max;         /* rad, default 1; (0, 256] */
    /* ENABLED cycles in a row that may find no new encoder count (encoder_read 0: none came;
     * a port error faults at once) and run on the count predicted from the last speed, each
     * counted (encoder_held), before the next one faults ENCODER. Default 0: the first faults.
     * At most PM3R_DRIVE_ENCODER_HOLD_MAX. For an encoder sampled by another process or bus
     * whose frames may come a cycle late (docs/servo.md, "A late count"). */
    uint16_t encoder_hold_cycles;
    uint8_t ff_torque, ff_friction;     /* the FF switches at boot, default 1 and 1 */
} pm3r_drive_config;

/* The machine in SI doubles (pm3r_machine, generated from tools/machine_schema.py). The build
 * generates a const table of these from host/params/ *.json (tools/gen_machine.py). */
#include "pm3r_machine.h"
#include "pm3r_param.h"

/* One machine of the generated table. */
typedef struct pm3r_machine_entry {
    const char *name;     /* the JSON file's stem: "default" */
    const char *source;   /* its path in the repository */
    uint32_t source_size; /* bytes of the JSON file */
    uint64_t source_fnv1a; /* FNV-1a 64 of those bytes: a file matches its entry by content */
    pm3r_machine machine;
} pm3r_machine_entry;

/* The generated table (build/gen/pm3r_machine_table.c). */
extern const pm3r_machine_entry pm3r_machine_table[];
extern const size_t pm3r_machine_table_len;

/* The table's entry of that name ("default": host/params/default.json), or NULL. */
const pm3r_machine_entry *pm3r_machine_by_name(const char *name);

/* The reflected inertia of chain `axis` at its motor shaft, kg*m^2, from which the servo's
 * gains follow (docs/servo.md): rotor + screw + (lead / 2 pi)^2 (slider mass + strut mass). */
double pm3r_machine_axis_inertia(const pm3r_machine *m, unsigned axis);

/* FNV-1a 64 of n bytes, as the table's source_fnv1a. */
uint64_t pm3r_machine_fnv1a(const void *bytes, size_t n);

/* Converts a machine to the float core's parameters (each double rounded to nearest float; the
 * tests convert through this very function). Returns
 * PM3R_DRIVE_OK, or PM3R_DRIVE_ERR_MACHINE if a value is not finite or beyond float. */
pm3r_drive_err pm3r_machine_to_f32(const pm3r_machine *m, pm3r_params_f32 *out);

#if PM3R_DRIVE_HAVE_Q31
/* Converts a machine to the fixed-point core's parameters: each value rounded to nearest in
 * the Q format of its kind (pm3r_core_q31.h). Returns PM3R_DRIVE_OK, or
 * PM3R_DRIVE_ERR_MACHINE if a value is not finite or its format cannot hold it. */
pm3r_drive_err pm3r_machine_to_q31(const pm3r_machine *m, pm3r_params_q31 *out);
#endif

/* ---- Setpoint stream and interpolation ---------------------------------------------------- */
/* The types the drive's stream is held in (its interpolation functions: src/app/pm3r_interp.h). */

/* Quantities of a setpoint, in wire units (the DBC's raw integers). */
enum { PM3R_DRIVE_PHI = 0, PM3R_DRIVE_DPHI = 1, PM3R_DRIVE_DDPHI = 2, PM3R_DRIVE_DDDPHI = 3 };

/* One accepted setpoint, exactly as received. */
typedef struct pm3r_drive_knot {
    uint32_t t_us;
    uint16_t seq;
    int32_t raw[4][3]; /* [PM3R_DRIVE_PHI..DDDPHI][x, y, z], LSB 2^-31, 2^-27, 2^-23, 2^-17 */
} pm3r_drive_knot;

/* The interpolant between two knots, in the physical units of each quantity relative to
 * knot 0: value(s) = knot0 + sum_k c[k] s^(k+1), s = (t - t0) / h. */
typedef struct pm3r_drive_segment {
    pm3r_drive_knot k0, k1;
    uint32_t h_us;     /* t1 - t0, > 0 */
    float h_s;         /* s */
    float phi[3][5];   /* rad: quintic from phi, dphi, ddphi */
    float dphi[3][5];  /* rad/s: quintic from dphi, ddphi, dddphi */
    float ddphi[3][3]; /* rad/s^2: cubic from ddphi, dddphi */
} pm3r_drive_segment;

/* The interpolated setpoint at one time: the base knot's raw values plus float increments
 * (rad, rad/s, rad/s^2, rad/s^3), so that neither core variant loses the knot's resolution. */
typedef struct pm3r_drive_point {
    int32_t base[4][3];
    float delta[4][3];
} pm3r_drive_point;

/* The fixed-point twin of pm3r_drive_segment (pm3r_interp.h declares both variants'
 * functions): the same interpolants, set up and evaluated in integers only
 * (firmware/src/app/pm3r_interp_q31.c), for a drive with no FPU.
 *
 * Formats. Quantity q (phi..dddphi) has the wire's fraction bits F_q = 31, 27, 23, 17
 * (pm3r_drive_knot.raw). The interpolants' coefficients of quantity q, axis i, are int32 in a
 * block format chosen per segment: value = c * 2^(shift[q][i] - F_q - 4) in q's unit (rad,
 * rad/s, rad/s^2, rad/s^3): LSB 2^(shift - F_q - 4), range +-2^(28 + shift - F_q - 4), since
 * each |c| < 2^28 (so that a Horner sum of five stays within int32). shift is the least
 * exponent that holds the segment's largest coefficient: the 4 guard bits make the LSB 1/16
 * of the wire's at shift 0 (2^-35 rad for phi) and no coarser than the wire's up to shift 4,
 * which covers 1 kHz segments within the default machine's limits; a longer or wilder segment
 * gets a larger shift and so keeps its range instead of saturating (exactly up to h = 2^24 us,
 * 16.7 s; beyond, the setup's int64 intermediates saturate too, pm3r_interp_q31.c).
 * s = (t - t0) / h is Q0.31 (uint32 LSB 2^-31, [0, 1)); 1/h in rs_q63 is 2^63 / h_us. */
typedef struct pm3r_drive_segment_q31 {
    pm3r_drive_knot k0, k1;
    uint32_t h_us;        /* t1 - t0; 0 (not a caller's use) makes every point knot 1 */
    uint64_t rs_q63;      /* floor(2^63 / h_us): s = (dt * rs_q63) >> 32 */
    int32_t phi[3][5];    /* quintic from phi, dphi, ddphi: increments of phi over knot 0 */
    int32_t dphi[3][5];   /* quintic from dphi, ddphi, dddphi */
    int32_t ddphi[3][3];  /* cubic from ddphi, dddphi */
    int32_t dddphi[3][2]; /* that cubic's time derivative less knot 0's jerk: d1 s + d2 s^2 */
    uint8_t shift[4][3];  /* the block exponent of each [quantity][axis] above */
} pm3r_drive_segment_q31;


/* ---- The drive ----------------------------------------------------------------------------- */

typedef struct pm3r_drive_counters {
    uint32_t setpoints, bad_length, bad_range, refused, unknown_id, seq_gap, underrun, tx_error;
} pm3r_drive_counters;

/* The values of the last step of the drive's own axis, in wire units (the DBC's raw integers:
 * q 2^-31 m, qd 2^-28, qdd 2^-24, tau and parts 2^-27, power 2^-20). */
typedef struct pm3r_drive_axis {
    int32_t q, qd, qdd, tau, power;
    int32_t tau_cause[PM3R_NUM_CAUSES];
    int32_t tau_body[PM3R_NUM_BODIES];
    uint8_t saturated;        /* a value above was clamped */
    uint8_t decomp_saturated; /* a part was clamped */
} pm3r_drive_axis;

/* The core's instance and the closed loop's servo, in the running variant's form (one named
 * type each, for pm3r_drive and pm3r_drive_machine_parts alike). */
typedef union pm3r_drive_core {
    pm3r_instance_f32 f32;
    pm3r_instance_q31 q31;
} pm3r_drive_core;
typedef union pm3r_drive_loop {
    pm3r_servo_instance_f32 f32;
    pm3r_servo_instance_q31 q31;
} pm3r_drive_loop;

typedef struct pm3r_drive {
    pm3r_drive_config config;
    pm3r_port port;
    pm3r_drive_state state;
    pm3r_drive_fault fault;
    int8_t core_status;       /* pm3r_status of the refused step (fault CORE), else 0 */
    uint8_t axis;             /* node - 1 */
    uint8_t output_mode;      /* pm3r_drive_output_mode */
    uint8_t decomp_stream;    /* 1: a Decomp after every status */
    uint8_t decomp_once;      /* REQUEST_DECOMP pending */
    uint8_t profile;          /* pm3r_drive_profile */
    uint8_t status_once;      /* REQUEST_STATUS pending */
    uint8_t last_command, last_result, token;

    pm3r_drive_core core;     /* the running variant's */
    union {
        pm3r_wrench_f32 f32;
        pm3r_wrench_q31 q31;
    } wrench;
    uint8_t wrench_active;    /* a non-zero Wrench is in force */
    float rad_per_m;          /* rad/m, 2 pi / lead of this axis */
    int32_t rad_per_m_q;      /* rad/m, the same for the q31 drive in units of 2^-rad_per_m_fb */
    uint8_t rad_per_m_fb;     /* chosen at init so that rad_per_m_q lies in [2^29, 2^30) */
    int32_t limit_raw[4];     /* the machine's phi..dddphi limits in wire units */
    int32_t wrench_limit_raw[3]; /* force, point, moment limits in wire units */

    /* The stream: knots in a ring, oldest first. Two segment slots in the running variant's
     * form: seg[seg_cur] spans knot[first] and the next, seg[seg_cur ^ 1] the pair after it.
     * Each is set up when the setpoint that completes it is received, so that no control cycle
     * pays for a set-up unless its setpoint came late; bit s of seg_valid: slot s is set up. */
    pm3r_drive_knot knot[PM3R_DRIVE_KNOTS];
    uint8_t knot_first, knot_count;
    uint8_t seg_cur, seg_valid;
    union {
        pm3r_drive_segment f32;
        pm3r_drive_segment_q31 q31;
    } seg[2];
    uint8_t streaming;        /* a setpoint has been accepted since ENABLE */
    uint8_t reported_any;     /* real time: a knot has been reported since ENABLE ... */
    uint32_t reported_t_us;   /* ... the last one, by its time */
    uint8_t flag_seq_gap, flag_underrun;

    uint32_t now_us;          /* drive time */
    uint32_t next_cycle_us;   /* time of the next control cycle */
    uint32_t enabled_at_us;   /* when ENABLE was accepted */
    uint32_t next_heartbeat_us;
    uint32_t compute_ns;      /* the last status step's time */

    pm3r_drive_axis last;     /* the last valid step of this axis */
    pm3r_servo_cmd servo;     /* what the servo loops last got */
    pm3r_drive_counters cnt;
    pm3r_peer_watch peers;    /* group stop */

    /* Closed loop (config.closed_loop). */
    pm3r_drive_loop loop;     /* the running variant's */
    uint8_t ff_torque, ff_friction; /* SET_FF's switches */
    uint8_t loop_armed;       /* the loops took a count since ENABLE */
    uint8_t loop_limited;     /* the last cycle's torque was clamped */
    int32_t count;            /* the count the loops ran on last: read, or predicted */
    int32_t count_read;       /* the last count encoder_read gave */
    int32_t count_step;       /* counts per cycle over the last read's interval (prediction) */
    uint16_t held_run;        /* cycles since count_read that ran on a prediction */
    uint16_t held_longest;    /* the longest such run */
    uint32_t encoder_held;    /* cycles that ran on a predicted count (encoder_hold_cycles) */
    uint8_t loop_tracking;    /* the loops follow the core (else they hold) */
    uint8_t have_count;       /* a count has been read since init */
    /* The last cycle's values in the Servo frame's wire units: rad 2^-20, rad 2^-28,
     * rad/s 2^-17, N*m 2^-27 (pm3r.dbc). */
    int32_t theta_meas, following_error, omega_meas, tau_motor, tau_ff;
    int64_t tau_sum;          /* sum of tau_motor since the previous Servo or Compact ... */
    uint32_t tau_cycles;      /* ... over this many cycles */

    pm3r_param_state param;   /* the parameter service (pm3r_param.h) */
} pm3r_drive;


/* The defaults listed in pm3r_drive_config, with node 1. */
void pm3r_drive_config_default(pm3r_drive_config *config);

/* The same with group stop off (peer_timeout_periods 0): a drive alone on its bus, which has
 * no peers to watch (a test's fake bus, an image that plays the bus itself). */
void pm3r_drive_config_alone(pm3r_drive_config *config);

/* Whether this program carries that core variant. */
int pm3r_drive_variant_built(pm3r_drive_variant variant);

/* Checks the configuration and the port, converts the machine to the variant's parameters and
 * initialises the core, then fills *d in state BOOT. Returns PM3R_DRIVE_OK, or
 * PM3R_DRIVE_ERR_ARG, _CONFIG, _PORT, _VARIANT (not built) or _MACHINE with *d unchanged. */
pm3r_drive_err pm3r_drive_init(pm3r_drive *d, const pm3r_drive_config *config, const pm3r_machine *machine,
                               const pm3r_port *port);

/* BOOT -> IDLE: sends the boot heartbeat. Returns PM3R_DRIVE_OK, or PM3R_DRIVE_ERR_STATE if
 * the drive is not in BOOT. */
pm3r_drive_err pm3r_drive_start(pm3r_drive *d);

/* Handles one received frame (all the checks above, then its effect). */
void pm3r_drive_handle_frame(pm3r_drive *d, const pm3r_can_frame *frame);

/* Takes the frames waiting in the port (PM3R_DRIVE_POLL_MAX at most) and handles each. Returns
 * the number handled, or the port's negative pm3r_port_err if its bus recv failed (the frames
 * before it are handled). */
int pm3r_drive_poll(pm3r_drive *d);

/* Real time: runs one control cycle at the next cycle time and advances the clock by one
 * cycle period. Returns PM3R_DRIVE_OK, or PM3R_DRIVE_ERR_STATE in lockstep (nothing done). */
pm3r_drive_err pm3r_drive_tick(pm3r_drive *d);

/* A short English text for a pm3r_drive_err (the port's codes among them); never NULL. */
const char *pm3r_drive_err_str(int err);

#endif
