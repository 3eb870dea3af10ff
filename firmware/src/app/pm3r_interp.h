/* pm3r_interp.h: the interpolation between two setpoints, float (pm3r_interp_f32.c) and fixed
 * point (pm3r_interp_q31.c), on the types of pm3r/pm3r_drive.h (pm3r_drive_knot,
 * pm3r_drive_segment, pm3r_drive_segment_q31, pm3r_drive_point). Private to the drive
 * application (and its tests); the formats are documented beside the types. */
#ifndef PM3R_INTERP_H
#define PM3R_INTERP_H

#include <stdint.h>

#include "pm3r/pm3r_drive.h"

/* Sets up the interpolant between k0 and k1 (k1 later than k0). */
void pm3r_drive_segment_setup_f32(pm3r_drive_segment *seg, const pm3r_drive_knot *k0,
                                  const pm3r_drive_knot *k1);

/* The interpolated setpoint at t_us, which must lie in [t0, t1] (modulo 2^32). At t0 and t1
 * exactly it is that knot itself (delta 0). */
void pm3r_drive_segment_eval_f32(const pm3r_drive_segment *seg, uint32_t t_us,
                                 pm3r_drive_point *out);

/* The point dt_s seconds after knot k (0 <= dt_s, a fraction of a cycle) by the knot's own
 * Taylor series: phi + dphi dt + ddphi dt^2 / 2 + dddphi dt^3 / 6 and so on (exact for a
 * cubic; the closed loop's mid-cycle step past the newest setpoint in lockstep). */
void pm3r_drive_knot_extrapolate_f32(const pm3r_drive_knot *k, float dt_s,
                                     pm3r_drive_point *out);

/* A knot as a point (delta 0). */
void pm3r_drive_point_from_knot_f32(const pm3r_drive_knot *k, pm3r_drive_point *out);

/* A point as the float core's setpoint: base * LSB + delta, in float. */
void pm3r_drive_point_to_f32(const pm3r_drive_point *p, pm3r_setpoint_f32 *out);

#if PM3R_DRIVE_HAVE_Q31
/* A point as the fixed-point core's setpoint: the base shifted to the Q format (rounded) plus
 * the rounded increment. */
void pm3r_drive_point_to_q31(const pm3r_drive_point *p, pm3r_setpoint_q31 *out);
#endif

/* Sets up the q31 interpolant between k0 and k1 (k1 later than k0, by at most 2^32 - 1 us). */
void pm3r_drive_segment_setup_q31(pm3r_drive_segment_q31 *seg, const pm3r_drive_knot *k0,
                                  const pm3r_drive_knot *k1);

/* The interpolated setpoint at t_us in [t0, t1] (modulo 2^32; held at t1 past it), in the q31
 * core's formats: knot 0's raw value plus the increment, rounded once to nearest from the
 * wire's resolution and saturated to int32 (a saturated value is beyond every limit the core
 * accepts, so the core refuses it). At t0 and t1 exactly: that knot's own values. */
void pm3r_drive_segment_eval_q31(const pm3r_drive_segment_q31 *seg, uint32_t t_us,
                                 pm3r_setpoint_q31 *out);

/* A knot as the q31 core's setpoint: each raw value rounded to nearest into the core's Q
 * format (the twin of pm3r_drive_point_from_knot_f32 then pm3r_drive_point_to_f32). */
void pm3r_drive_knot_to_q31(const pm3r_drive_knot *k, pm3r_setpoint_q31 *out);

/* The q31 twin of pm3r_drive_knot_extrapolate_f32 (dt_us, 0..2^24 us, a fraction of a cycle in
 * use): the knot's Taylor series in integers, each quantity knot value plus increment rounded
 * once into the core's format and saturated to int32; dddphi is the knot's. */
void pm3r_drive_knot_extrapolate_q31(const pm3r_drive_knot *k, uint32_t dt_us,
                                     pm3r_setpoint_q31 *out);

#endif
