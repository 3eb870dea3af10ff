/* pm3r_point_q31.c: a point of the float interpolation (pm3r_interp_f32.c) as the fixed-point
 * core's setpoint (pm3r_drive.h, pm3r_drive_point_to_q31): the one place where the float
 * interpolant meets the q31 core, kept apart from both twins (pm3r_interp_q31.c holds no float
 * at all). The q31 drive itself interpolates in integers and does not call it. */
#include "pm3r/pm3r_drive.h"
#include "pm3r_interp.h"

#include "pm3r_wire.h"

#if PM3R_DRIVE_HAVE_Q31
/* base in the Q format plus the rounded increment, clamped (the core refuses a clamped value
 * as beyond its limits). */
static int32_t q_value(int32_t base, int wire_fb, float delta, int q_fb)
{
    const int64_t sum = (int64_t)pm3r_wire_to_q(base, wire_fb, q_fb) +
                        (int64_t)pm3r_wire_float_to_q(delta, q_fb);
    return sum > INT32_MAX ? INT32_MAX : sum < INT32_MIN ? INT32_MIN : (int32_t)sum;
}

void pm3r_drive_point_to_q31(const pm3r_drive_point *p, pm3r_setpoint_q31 *out)
{
    for (int i = 0; i < 3; ++i) {
        out->phi[i] = q_value(p->base[PM3R_DRIVE_PHI][i], PM3R_WIRE_FB_PHI,
                              p->delta[PM3R_DRIVE_PHI][i], PM3R_QF_ANGLE);
        out->dphi[i] = q_value(p->base[PM3R_DRIVE_DPHI][i], PM3R_WIRE_FB_DPHI,
                               p->delta[PM3R_DRIVE_DPHI][i], PM3R_QF_RATE);
        out->ddphi[i] = q_value(p->base[PM3R_DRIVE_DDPHI][i], PM3R_WIRE_FB_DDPHI,
                                p->delta[PM3R_DRIVE_DDPHI][i], PM3R_QF_ANGACC);
        out->dddphi[i] = q_value(p->base[PM3R_DRIVE_DDDPHI][i], PM3R_WIRE_FB_DDDPHI,
                                 p->delta[PM3R_DRIVE_DDDPHI][i], PM3R_QF_ANGJERK);
    }
}
#endif
