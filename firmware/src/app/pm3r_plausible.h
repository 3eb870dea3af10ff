/* pm3r_plausible.h: the plausibility check of a setpoint against the one before it, on the
 * decoded wire values (both setpoint frames, both core variants alike; integers only).
 *
 * A trajectory whose jerk stays within J on each axis cannot get from one setpoint to the next
 * (dt later) any other way than Taylor's theorem allows: per component, with the values of the
 * earlier setpoint,
 *   |phi1 - phi0 - dphi0 dt - ddphi0 dt^2 / 2| <= J dt^3 / 6
 *   |dphi1 - dphi0 - ddphi0 dt|                <= J dt^2 / 2
 *   |ddphi1 - ddphi0|                          <= J dt
 * The check allows twice these (a trajectory that keeps the machine's jerk limit at its
 * samples may exceed it a little between them) plus rounding: each value is taken as precise to
 * one LSB of the coarser setpoint frame, SetpointCompact (phi 2^-23 rad, dphi 2^-11 rad/s,
 * ddphi 2^-7 rad/s^2), whichever frame it came in, counted twice. J is the machine's dddphi
 * limit.
 * What it catches: a value altered on the way (a bit flip that the CAN CRC passes) or a stream
 * that jumps, wherever the change is more than twice that allowance: at 1 kHz and
 * J = 1e4 rad/s^3 (the default machine's limit) a change of phi above 9.6e-6 rad (bit 15 of
 * Setpoint's 2^-31 rad LSB and up), of dphi above 2.4e-2 rad/s (bit 22 of 2^-27 and up), of
 * ddphi above 40 rad/s^2 (bit 29 of 2^-23 and up). It cannot check dddphi (no derivative of it
 * is sent) nor the first setpoint after ENABLE (none before it). */
#ifndef PM3R_PLAUSIBLE_H
#define PM3R_PLAUSIBLE_H

#include <stdint.h>

#include "pm3r/pm3r_drive.h"

/* Steps up to this long are checked exactly (the drive's watchdog is at most 10 s, and a longer
 * step is a watchdog fault before it gets here); a longer one is never plausible. */
#define PM3R_PLAUSIBLE_DT_MAX_US 16000000u

/* 1 when next (dt_us after prev, 0 < dt_us) can follow prev on a trajectory within the jerk
 * limit jerk_raw (wire units, 2^-17 rad/s^3, >= 0), else 0. Bounded time: no loop but the three
 * components. */
int pm3r_setpoint_plausible(const pm3r_drive_knot *prev, const pm3r_drive_knot *next,
                            uint32_t dt_us, int32_t jerk_raw);

#endif
