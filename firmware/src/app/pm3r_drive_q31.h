/* pm3r_drive_q31.h: the q31 drive's integer route from a core step to the servo setpoints
 * (private to firmware/src/app; pm3r_drive.c calls it). */
#ifndef PM3R_DRIVE_Q31_H
#define PM3R_DRIVE_Q31_H

#include <stdint.h>

#include "pm3r/pm3r_drive.h"

#if PM3R_DRIVE_HAVE_Q31
/* 2 pi / lead as rad_per_m_q 2^-fb, rad_per_m_q in [2^29, 2^30) (init time: double allowed).
 * Returns 0, or -1 when 2 pi / lead is not positive and below 2^30. */
int pm3r_drive_rad_per_m_q31(double lead, int32_t *rad_per_m_q, uint8_t *fb);

/* The servo setpoints of one q31 step in the Status frame's fixed point (pm3r_servo_cmd's _raw
 * fields): theta = (2 pi / lead) q, omega = (2 pi / lead) qd, each one product rounded to
 * nearest; tau (0 when with_tau is 0) shifted exactly. Clamped to int32 with the saturated
 * bit set. The floats of *cmd are left as they are. */
void pm3r_drive_servo_from_q31(int32_t rad_per_m_q, uint8_t fb, pm3r_q_len q, pm3r_q_vel qd,
                               pm3r_q_torque tau, int with_tau, pm3r_servo_cmd *cmd);
#endif

#endif
