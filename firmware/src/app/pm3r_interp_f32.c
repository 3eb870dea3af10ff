/* pm3r_interp_f32.c: the drive's interpolation between two setpoints (pm3r_drive.h, section
 * "Interpolation").
 *
 * With s = (t - t0) / h in [0, 1] and a quantity y whose first derivatives y', y'' are known at
 * both knots, the quintic Hermite interpolant written as an increment over knot 0 is
 *   y(s) - y0 = c1 s + c2 s^2 + c3 s^3 + c4 s^4 + c5 s^5,
 *   c1 = h y0',  c2 = h^2 y0'' / 2,
 *   P = (y1 - y0) - c1 - c2,  V = h y1' - c1 - 2 c2,  A = h^2 y1'' - 2 c2,
 *   c3 = 10 P - 4 V + A/2,  c4 = -15 P + 7 V - A,  c5 = 6 P - 3 V + A/2,
 * which follows from y(1) - y0 = c1 + ... + c5, y'(1) h = c1 + 2 c2 + ... + 5 c5 and
 * y''(1) h^2 = 2 c2 + 6 c3 + 12 c4 + 20 c5 (the 3x3 system in c3..c5 has that inverse). The
 * cubic from y and y' only: c1 = h y0', A = (y1 - y0) - c1, B = h y1' - c1, c2 = 3 A - B,
 * c3 = B - 2 A. Each is exact for polynomials of its degree.
 *
 * Increments keep the float arithmetic small: y1 - y0 is formed from the raw integers exactly
 * (int64) and only then scaled, and the knot's own value is added by the caller in the core's
 * format, so the knot's resolution is never lost to float's 24 bits. */
#include "pm3r_interp.h"

#include <string.h>

#include "pm3r_wire.h"

static const int kFractionBits[4] = {PM3R_WIRE_FB_PHI, PM3R_WIRE_FB_DPHI, PM3R_WIRE_FB_DDPHI,
                                     PM3R_WIRE_FB_DDDPHI};

/* Knot value of quantity q, axis i, in its physical unit. */
static float knot_value(const pm3r_drive_knot *k, int q, int i)
{
    return pm3r_wire_to_float(k->raw[q][i], kFractionBits[q]);
}

/* (k1 - k0) of quantity q, axis i: the raw difference is exact in int64. */
static float knot_step(const pm3r_drive_knot *k0, const pm3r_drive_knot *k1, int q, int i)
{
    const int64_t step = (int64_t)k1->raw[q][i] - (int64_t)k0->raw[q][i];
    return (float)step * pm3r_wire_pow2f_neg(kFractionBits[q]);
}

static void quintic(float step, float d0h, float d1h, float dd0h2, float dd1h2, float c[5])
{
    const float c1 = d0h;
    const float c2 = 0.5f * dd0h2;
    const float P = step - c1 - c2;
    const float V = d1h - c1 - 2.0f * c2;
    const float A = dd1h2 - 2.0f * c2;
    c[0] = c1;
    c[1] = c2;
    c[2] = 10.0f * P - 4.0f * V + 0.5f * A;
    c[3] = -15.0f * P + 7.0f * V - A;
    c[4] = 6.0f * P - 3.0f * V + 0.5f * A;
}

static void cubic(float step, float d0h, float d1h, float c[3])
{
    const float A = step - d0h;
    const float B = d1h - d0h;
    c[0] = d0h;
    c[1] = 3.0f * A - B;
    c[2] = B - 2.0f * A;
}

/* The knots' raw values are scaled by h^n 2^-F_q in one multiply each: h^n 2^-F_q is exact
 * (a power of two times h^n), so each product is the same float as h^n times the knot's value
 * in its unit, with no call per value (-Os keeps a helper with the quantity as an argument
 * out of line, and 27 such calls are a third of the set-up on the M4F). */
void pm3r_drive_segment_setup_f32(pm3r_drive_segment *seg, const pm3r_drive_knot *k0,
                                  const pm3r_drive_knot *k1)
{
    seg->k0 = *k0;
    seg->k1 = *k1;
    seg->h_us = k1->t_us - k0->t_us;
    seg->h_s = (float)seg->h_us * 1e-6f;
    const float h = seg->h_s;
    const float h2 = h * h;
    const float h_dphi = h * pm3r_wire_pow2f_neg(PM3R_WIRE_FB_DPHI);
    const float h_ddphi = h * pm3r_wire_pow2f_neg(PM3R_WIRE_FB_DDPHI);
    const float h_dddphi = h * pm3r_wire_pow2f_neg(PM3R_WIRE_FB_DDDPHI);
    const float h2_ddphi = h2 * pm3r_wire_pow2f_neg(PM3R_WIRE_FB_DDPHI);
    const float h2_dddphi = h2 * pm3r_wire_pow2f_neg(PM3R_WIRE_FB_DDDPHI);
    const int32_t(*r0)[3] = k0->raw;
    const int32_t(*r1)[3] = k1->raw;
    for (int i = 0; i < 3; ++i) {
        quintic(knot_step(k0, k1, PM3R_DRIVE_PHI, i), h_dphi * (float)r0[PM3R_DRIVE_DPHI][i],
                h_dphi * (float)r1[PM3R_DRIVE_DPHI][i], h2_ddphi * (float)r0[PM3R_DRIVE_DDPHI][i],
                h2_ddphi * (float)r1[PM3R_DRIVE_DDPHI][i], seg->phi[i]);
        quintic(knot_step(k0, k1, PM3R_DRIVE_DPHI, i), h_ddphi * (float)r0[PM3R_DRIVE_DDPHI][i],
                h_ddphi * (float)r1[PM3R_DRIVE_DDPHI][i], h2_dddphi * (float)r0[PM3R_DRIVE_DDDPHI][i],
                h2_dddphi * (float)r1[PM3R_DRIVE_DDDPHI][i], seg->dphi[i]);
        cubic(knot_step(k0, k1, PM3R_DRIVE_DDPHI, i), h_dddphi * (float)r0[PM3R_DRIVE_DDDPHI][i],
              h_dddphi * (float)r1[PM3R_DRIVE_DDDPHI][i], seg->ddphi[i]);
    }
}

void pm3r_drive_point_from_knot_f32(const pm3r_drive_knot *k, pm3r_drive_point *out)
{
    memcpy(out->base, k->raw, sizeof out->base);
    memset(out->delta, 0, sizeof out->delta);
}

void pm3r_drive_knot_extrapolate_f32(const pm3r_drive_knot *k, float dt_s,
                                     pm3r_drive_point *out)
{
    memcpy(out->base, k->raw, sizeof out->base);
    const float dt = dt_s;
    for (int i = 0; i < 3; ++i) {
        const float v = knot_value(k, PM3R_DRIVE_DPHI, i);
        const float a = knot_value(k, PM3R_DRIVE_DDPHI, i);
        const float j = knot_value(k, PM3R_DRIVE_DDDPHI, i);
        out->delta[PM3R_DRIVE_PHI][i] = dt * (v + dt * (0.5f * a + dt * (j / 6.0f)));
        out->delta[PM3R_DRIVE_DPHI][i] = dt * (a + dt * 0.5f * j);
        out->delta[PM3R_DRIVE_DDPHI][i] = dt * j;
        out->delta[PM3R_DRIVE_DDDPHI][i] = 0.0f;
    }
}

void pm3r_drive_segment_eval_f32(const pm3r_drive_segment *seg, uint32_t t_us,
                                 pm3r_drive_point *out)
{
    const uint32_t dt = t_us - seg->k0.t_us;
    if (dt == 0u) {
        pm3r_drive_point_from_knot_f32(&seg->k0, out);
        return;
    }
    /* At t1, or past it (not a caller's use; held at t1 rather than extrapolated). */
    if (dt >= seg->h_us) {
        pm3r_drive_point_from_knot_f32(&seg->k1, out);
        return;
    }
    const float s = (float)dt / (float)seg->h_us;
    memcpy(out->base, seg->k0.raw, sizeof out->base);
    for (int i = 0; i < 3; ++i) {
        const float *p = seg->phi[i];
        const float *v = seg->dphi[i];
        const float *a = seg->ddphi[i];
        out->delta[PM3R_DRIVE_PHI][i] = s * (p[0] + s * (p[1] + s * (p[2] + s * (p[3] + s * p[4]))));
        out->delta[PM3R_DRIVE_DPHI][i] = s * (v[0] + s * (v[1] + s * (v[2] + s * (v[3] + s * v[4]))));
        out->delta[PM3R_DRIVE_DDPHI][i] = s * (a[0] + s * (a[1] + s * a[2]));
        /* d/dt of the cubic minus knot 0's jerk (= a[0] / h): (2 c2 s + 3 c3 s^2) / h. */
        out->delta[PM3R_DRIVE_DDDPHI][i] = s * (2.0f * a[1] + 3.0f * a[2] * s) / seg->h_s;
    }
}

void pm3r_drive_point_to_f32(const pm3r_drive_point *p, pm3r_setpoint_f32 *out)
{
    for (int i = 0; i < 3; ++i) {
        out->phi[i] = pm3r_wire_to_float(p->base[PM3R_DRIVE_PHI][i], PM3R_WIRE_FB_PHI) +
                      p->delta[PM3R_DRIVE_PHI][i];
        out->dphi[i] = pm3r_wire_to_float(p->base[PM3R_DRIVE_DPHI][i], PM3R_WIRE_FB_DPHI) +
                       p->delta[PM3R_DRIVE_DPHI][i];
        out->ddphi[i] = pm3r_wire_to_float(p->base[PM3R_DRIVE_DDPHI][i], PM3R_WIRE_FB_DDPHI) +
                        p->delta[PM3R_DRIVE_DDPHI][i];
        out->dddphi[i] = pm3r_wire_to_float(p->base[PM3R_DRIVE_DDDPHI][i], PM3R_WIRE_FB_DDDPHI) +
                         p->delta[PM3R_DRIVE_DDDPHI][i];
    }
}
