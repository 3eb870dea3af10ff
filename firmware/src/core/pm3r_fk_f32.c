/* pm3r_fk_f32.c: forward kinematics of the float core (pm3r_core_f32.h, pm3r_fk_f32).
 * Newton's method on the core's own inverse kinematics, so the answer is the orientation the
 * core itself maps to q, within the same guard and limits; a controller reading the three
 * motor angles gets the platform orientation without a second model of the machine. */
#include <stddef.h>

#include "pm3r/pm3r_core_f32.h"

/* q(phi) and, for each k, the column dq/dphi_k: the inverse kinematics at phi with the unit
 * rate dphi = rate e_k gives qd = J (rate e_k). rate is half of dphi_max, at most 1 rad/s, so
 * the call is within the machine's limits; dividing by it is exact when it is a power of two,
 * and any rounding is far below the Newton tolerance's effect. */
static pm3r_status eval(const pm3r_instance_f32 *S, const float phi[3], float rate, float qphi[3],
                        float J[3][3])
{
    pm3r_setpoint_f32 sp = {{phi[0], phi[1], phi[2]}, {0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f},
                            {0.0f, 0.0f, 0.0f}};
    pm3r_kin_f32 kin;
    for (int k = 0; k < 3; ++k) {
        sp.dphi[0] = sp.dphi[1] = sp.dphi[2] = 0.0f;
        sp.dphi[k] = rate;
        const pm3r_status st = pm3r_ik_step_f32(S, &sp, &kin);
        if (st != PM3R_OK) {
            return st;
        }
        for (int i = 0; i < 3; ++i) {
            J[i][k] = kin.qd[i] / rate; /* m/rad */
        }
    }
    qphi[0] = kin.q[0];
    qphi[1] = kin.q[1];
    qphi[2] = kin.q[2];
    return PM3R_OK;
}

static int finite3(const float v[3])
{
    return __builtin_isfinite(v[0]) && __builtin_isfinite(v[1]) && __builtin_isfinite(v[2]);
}

pm3r_fk_status pm3r_fk_f32(const pm3r_instance_f32 *S, const float q[3], const float phi_start[3],
                           float tol, float phi[3], int *iterations, pm3r_status *core_status)
{
    if (core_status != NULL) {
        *core_status = PM3R_OK;
    }
    if (S == NULL || q == NULL || phi_start == NULL || phi == NULL || !finite3(q) ||
        !finite3(phi_start) || !__builtin_isfinite(tol) || !(tol > 0.0f)) {
        return PM3R_FK_BAD_INPUT;
    }
    float rate = 0.5f * S->limits.dphi_max;
    if (rate > 1.0f) {
        rate = 1.0f;
    }
    float x[3] = {phi_start[0], phi_start[1], phi_start[2]}; /* rad, the iterate */
    for (int it = 0; it <= PM3R_FK_MAX_ITER; ++it) {
        float qx[3], J[3][3];
        const pm3r_status st = eval(S, x, rate, qx, J);
        if (st != PM3R_OK) {
            if (core_status != NULL) {
                *core_status = st;
            }
            return PM3R_FK_REFUSED;
        }
        const float r[3] = {q[0] - qx[0], q[1] - qx[1], q[2] - qx[2]}; /* m */
        float rmax = __builtin_fabsf(r[0]);
        rmax = __builtin_fabsf(r[1]) > rmax ? __builtin_fabsf(r[1]) : rmax;
        rmax = __builtin_fabsf(r[2]) > rmax ? __builtin_fabsf(r[2]) : rmax;
        if (rmax <= tol) {
            phi[0] = x[0];
            phi[1] = x[1];
            phi[2] = x[2];
            if (iterations != NULL) {
                *iterations = it;
            }
            return PM3R_FK_OK;
        }
        if (it == PM3R_FK_MAX_ITER) {
            break;
        }
        /* Cramer's rule on J d = r: the cofactors of J's columns */
        const float c0[3] = {J[1][1] * J[2][2] - J[2][1] * J[1][2],
                             J[2][1] * J[0][2] - J[0][1] * J[2][2],
                             J[0][1] * J[1][2] - J[1][1] * J[0][2]};
        const float det = J[0][0] * c0[0] + J[1][0] * c0[1] + J[2][0] * c0[2]; /* m^3/rad^3 */
        if (!__builtin_isnormal(det)) {
            return PM3R_FK_SINGULAR;
        }
        float d[3];
        for (int k = 0; k < 3; ++k) {
            /* det of J with column k replaced by r */
            float M[3][3];
            for (int i = 0; i < 3; ++i) {
                for (int j = 0; j < 3; ++j) {
                    M[i][j] = j == k ? r[i] : J[i][j];
                }
            }
            const float dk = M[0][0] * (M[1][1] * M[2][2] - M[2][1] * M[1][2]) -
                             M[0][1] * (M[1][0] * M[2][2] - M[2][0] * M[1][2]) +
                             M[0][2] * (M[1][0] * M[2][1] - M[2][0] * M[1][1]);
            d[k] = dk / det; /* rad */
        }
        float dmax = __builtin_fabsf(d[0]);
        dmax = __builtin_fabsf(d[1]) > dmax ? __builtin_fabsf(d[1]) : dmax;
        dmax = __builtin_fabsf(d[2]) > dmax ? __builtin_fabsf(d[2]) : dmax;
        const float cut = dmax > PM3R_FK_STEP_MAX_F32 ? PM3R_FK_STEP_MAX_F32 / dmax : 1.0f;
        x[0] += cut * d[0];
        x[1] += cut * d[1];
        x[2] += cut * d[2];
        if (!finite3(x)) {
            return PM3R_FK_SINGULAR;
        }
    }
    return PM3R_FK_NO_CONVERGENCE;
}

const char *pm3r_fk_status_str(pm3r_fk_status status)
{
    switch (status) {
    case PM3R_FK_OK: return "ok";
    case PM3R_FK_BAD_INPUT: return "forward kinematics: input not finite or tolerance not positive";
    case PM3R_FK_REFUSED: return "forward kinematics: an iterate the inverse kinematics refuses";
    case PM3R_FK_SINGULAR: return "forward kinematics: singular Jacobian";
    case PM3R_FK_NO_CONVERGENCE: return "forward kinematics: no convergence within the iteration cap";
    }
    return "unknown forward-kinematics status";
}
