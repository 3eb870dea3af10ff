/* pm3r_cnc.h: the controller side of the pm3r drives' bus, as LinuxCNC's HAL component
 * (pm3r_can.comp) runs it each servo period; plain C with no HAL in it, so that the unit tests
 * run it on the host.
 *
 * Each period (pm3r_cnc_period): the frames received since the last period are taken
 * (pm3r_cnc_rx, by the caller, without blocking), then the period builds the frames to send:
 * commands on an amp-enable edge, a feedforward switch, and one setpoint while streaming.
 *
 * The setpoint (docs/linuxcnc.md, "The setpoint"). LinuxCNC gives a position command p_k per
 * servo period T. The component sends, in period k, the setpoint of time t_{k-1} = (k-1) T:
 *   phi    = p_{k-1}
 *   dphi   = (p_k - p_{k-2}) / (2 T)              (central difference)
 *   ddphi  = (p_k - 2 p_{k-1} + p_{k-2}) / T^2    (central second difference)
 *   dddphi = (ddphi_{k-1} - ddphi_{k-2}) / T      (backward difference of the sent ddphi)
 * These are exact for a quadratic in t, so a setpoint and the next agree as the drives' step
 * check needs (docs/safety.md); LinuxCNC's own joint vel-cmd and acc-cmd are the backward
 * differences (p_k - p_{k-1}) / T and their difference, which give the same ddphi and, averaged
 * over two periods, the same dphi: the component therefore reads the position only. dddphi is
 * clamped to the machine's dddphi_max. Angles on the pins are degrees (the INI's
 * ANGULAR_UNITS), converted here to rad. */
#ifndef PM3R_CNC_H
#define PM3R_CNC_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_core_f32.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r/pm3r_port.h"

#define PM3R_CNC_NODES 3
/* Frames one period may send: per drive CLEAR_FAULT, SET_MODE, ENABLE or DISABLE, SET_FF;
 * and the setpoint. */
#define PM3R_CNC_TX_MAX (4 * PM3R_CNC_NODES + 1)
/* Newton's tolerance on the slider travels for the position feedback (m): 1e-7 m is about
 * 1e-6 rad, 0.2 arcsec, through dq/dphi of about 0.1 m/rad. */
#define PM3R_CNC_FK_TOL_M 1e-7f

typedef enum pm3r_cnc_profile { PM3R_CNC_FULL = 0, PM3R_CNC_COMPACT = 1 } pm3r_cnc_profile;

/* Why a joint's amp-fault is raised (pm3r_cnc_drive.why). */
typedef enum pm3r_cnc_why {
    PM3R_CNC_OK = 0,
    PM3R_CNC_DRIVE_FAULT = 1, /* the drive reports FAULT (fault says which; PEER: group stop) */
    PM3R_CNC_SILENT = 2,      /* no frame from the drive within the silence limit */
    PM3R_CNC_NO_ENABLE = 3,   /* not ENABLED within the enable timeout after ENABLE */
    PM3R_CNC_FEEDBACK = 4,    /* the forward kinematics refused the measured angles */
    PM3R_CNC_TX = 5           /* a frame could not be sent */
} pm3r_cnc_why;

typedef struct pm3r_cnc_drive {
    int heard;          /* any frame since load */
    int state;          /* pm3r_drive_state, the newest reported */
    int fault;          /* pm3r_drive_fault, the newest reported */
    uint64_t heard_us;  /* component time of the newest frame */
    uint64_t status_us; /* of the newest Status/Compact */
    double theta_cmd;   /* rad, motor angle command (Status/Compact) */
    double theta_meas;  /* rad, measured (Servo; open loop: theta_cmd) */
    double following_error; /* rad, Servo/Compact (0 in open loop) */
    double tau_ff;      /* N*m, the feedforward torque (Servo's tau_ff; else Status/Compact tau) */
    int have_servo;     /* a Servo frame has come: theta_meas is measured */
    int compact_anchor; /* theta_cmd holds a whole angle to unwrap Compact's 24 bits against */
    pm3r_cnc_why why;   /* why amp-fault is raised, or OK */
} pm3r_cnc_drive;

typedef struct pm3r_cnc_config {
    pm3r_cnc_profile profile;
    uint32_t period_us;   /* the servo period */
    uint32_t lead_ms;     /* SET_MODE lead_ms: a multiple of 4, 4..1020 */
    uint32_t watchdog_ms; /* SET_MODE watchdog_ms: 1..10000 */
    uint32_t silent_us;   /* a drive silent this long (streaming) raises amp-fault */
    uint32_t enable_timeout_us; /* ENABLE to ENABLED on all three */
} pm3r_cnc_config;

typedef struct pm3r_cnc {
    pm3r_cnc_config cfg;
    pm3r_instance_f32 S;
    double rad_per_m[PM3R_CNC_NODES]; /* 2 pi / lead of each chain: theta = q rad_per_m */
    double phi_max, dddphi_max;
    pm3r_cnc_drive drive[PM3R_CNC_NODES];
    uint64_t now_us;      /* component time: periods times the period */
    int enabled;          /* amp-enable as last seen */
    int streaming;        /* setpoints are being sent */
    uint64_t enable_us;   /* when amp-enable rose */
    uint64_t stream_us;   /* when ENABLE went out and the stream began */
    double p[3][3];       /* rad, position commands: [0] p_k, [1] p_{k-1}, [2] p_{k-2} */
    int history;          /* position commands held (0..3) */
    double ddphi_prev[3]; /* rad/s^2, the previous setpoint's */
    uint32_t seq;         /* the next setpoint's seq */
    uint64_t t_us;        /* the next setpoint's time */
    int ff;               /* the feedforward switch as last sent (-1: never) */
    uint8_t token;
    float phi_fb[3];      /* rad, the last orientation the feedback found */
    int fb_valid;
    int fb_status;        /* pm3r_fk_status of the last feedback */
    uint32_t cnt_rx, cnt_rx_bad, cnt_tx, cnt_setpoints;
} pm3r_cnc;

/* Checks the configuration and the machine (as the drives do: pm3r_machine_to_f32 and
 * pm3r_init_f32) and sets c up. Returns 0, or -1 with one line in err saying what is wrong. */
int pm3r_cnc_init(pm3r_cnc *c, const pm3r_machine *m, const pm3r_cnc_config *cfg, char *err,
                  size_t err_len);

/* Takes one received frame (any ID: the drives' frames are used, others counted). */
void pm3r_cnc_rx(pm3r_cnc *c, const pm3r_can_frame *f);

/* One servo period. pos_cmd: the three joints' position commands (degrees); amp_enable: the
 * joints' amp-enable (all three must be on to stream; any off disables all three: they move one
 * mechanism); estop: stop now (DISABLE) whatever amp_enable says; ff: feedforward on (SET_FF on a
 * change). Writes up to PM3R_CNC_TX_MAX frames into tx and returns how many. */
size_t pm3r_cnc_period(pm3r_cnc *c, const double pos_cmd[3], const int amp_enable[3], int estop,
                       int ff, pm3r_can_frame *tx);

/* The joints' position feedback (degrees) from the three measured motor angles by the core's
 * forward kinematics, tracking the previous answer. Returns the pm3r_fk_status; on failure pos
 * keeps the previous answer and every joint's amp-fault is raised. Before any measured angle,
 * the position command is returned. */
int pm3r_cnc_feedback(pm3r_cnc *c, const double pos_cmd[3], double pos_fb[3]);

/* Whether joint i's amp-fault is raised. */
int pm3r_cnc_amp_fault(const pm3r_cnc *c, int i);

#endif
