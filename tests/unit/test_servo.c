/* test_servo.c: the servo loops (pm3r_servo.h) on a rigid single axis, J theta'' = tau, with
 * the torque held over each cycle and the motion integrated exactly (theta'' is constant over
 * a cycle), the angle quantised to the encoder's counts.
 *
 * Oracle for the step and the ramp: the closed loop's z-transfer function, derived by hand
 * (docs/servo.md "Closed loop on a pure inertia"): with the held torque the plant is
 *   P(z) = T^2 (z + 1) / (2 J (z - 1)^2),
 * the PI (integral updated before use) C(z) = ((Kv + Ki T) z - Kv) / (z - 1), the speed
 * estimate (z - 1) / (T z) theta, so that with the input u = Kp theta_cmd + omega_ff
 *   Theta / U = N / D,  N = T^3 z (z + 1) ((Kv + Ki T) z - Kv),
 *   D = 2 J T z (z - 1)^3 + T^2 (z + 1) ((Kv + Ki T) z - Kv) ((Kp T + 1) z - 1),
 * run here as its difference equation in double. It is independent of the code under test
 * (polynomials built below), and the two differ by the encoder's quantisation (half a count)
 * and the servo's float or fixed-point rounding only. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r/pm3r_servo.h"
#include "test_main.h"

#define TWO_PI 6.283185307179586
#define N_STEPS 3000

/* ---- The rigid axis ------------------------------------------------------------------------ */

typedef struct {
    double J, T, theta, omega, load; /* kg*m^2, s, rad, rad/s, N*m */
    uint32_t cpr;
} axis;

static int32_t axis_count(const axis *a)
{
    return (int32_t)(int64_t)nearbyint(a->theta * (double)a->cpr / TWO_PI);
}

static void axis_hold(axis *a, double tau)
{
    const double acc = (tau + a->load) / a->J;
    a->theta += a->omega * a->T + 0.5 * acc * a->T * a->T;
    a->omega += acc * a->T;
}

static pm3r_servo_params params(double J, uint32_t cpr)
{
    pm3r_servo_params p;
    pm3r_servo_params_default(&p);
    p.inertia = J;
    p.lead = 0.005;
    p.stroke_max_abs = 0.12;
    p.encoder_cpr = cpr;
    p.torque_peak = 100.0;
    return p;
}

/* p with friction: Coulomb 0.04 N*m (its speed scale 0.5 rad/s) and viscous 2e-4 N*m*s/rad. */
static pm3r_servo_params with_friction(pm3r_servo_params p)
{
    p.friction_coulomb = 0.04;
    p.friction_viscous = 2e-4;
    p.friction_omega_s = 0.5;
    return p;
}

/* ---- The hand-derived closed loop ---------------------------------------------------------- */

/* c = a * b, polynomials highest power first. */
static size_t poly_mul(const double *a, size_t na, const double *b, size_t nb, double *c)
{
    for (size_t k = 0; k < na + nb - 1u; ++k) {
        c[k] = 0.0;
    }
    for (size_t i = 0; i < na; ++i) {
        for (size_t j = 0; j < nb; ++j) {
            c[i + j] += a[i] * b[j];
        }
    }
    return na + nb - 1u;
}

/* theta[k] of the closed loop for the input u[k] (k = 0..n-1), from rest. */
static void tf_response(const pm3r_servo_params *p, const double *u, double *theta, size_t n)
{
    const double T = p->period, J = p->inertia;
    const double kv = J * TWO_PI * p->fv, kit = kv * TWO_PI * p->fi * T;
    const double zp1[2] = {1.0, 1.0}, c[2] = {kv + kit, -kv}, h[2] = {p->kp * T + 1.0, -1.0};
    const double zm1[2] = {1.0, -1.0}, z[2] = {1.0, 0.0};
    double t1[8], t2[8], num[8], den[8], loop[8];
    /* N = T^3 z (z + 1) (c1 z + c0): degree 3. */
    size_t nn = poly_mul(zp1, 2, c, 2, t1);
    nn = poly_mul(t1, nn, z, 2, num);
    for (size_t k = 0; k < nn; ++k) {
        num[k] *= T * T * T;
    }
    /* D = 2 J T z (z - 1)^3 + T^2 (z + 1)(c1 z + c0)(h1 z + h0): degree 4. */
    size_t nd = poly_mul(zm1, 2, zm1, 2, t1);
    nd = poly_mul(t1, nd, zm1, 2, t2);
    nd = poly_mul(t2, nd, z, 2, den);
    for (size_t k = 0; k < nd; ++k) {
        den[k] *= 2.0 * J * T;
    }
    size_t nl = poly_mul(zp1, 2, c, 2, t1);
    nl = poly_mul(t1, nl, h, 2, loop);
    assert_int_equal(nd, 5u);
    assert_int_equal(nl, 4u);
    for (size_t k = 0; k < nl; ++k) {
        den[k + 1u] += T * T * loop[k];
    }
    /* num is degree 3 (4 coefficients) against den's 4: num[k] multiplies z^(3-k), i.e.
     * u[n - 1 - k] in the recurrence den[0] theta[n] + ... = sum num[k] u[n - 1 - k]. */
    for (size_t i = 0; i < n; ++i) {
        double acc = 0.0;
        for (size_t k = 1; k < 5u; ++k) {
            if (i >= k) {
                acc -= den[k] * theta[i - k];
            }
        }
        for (size_t k = 0; k < 4u; ++k) {
            if (i >= k + 1u) {
                acc += num[k] * u[i - 1u - k];
            }
        }
        theta[i] = acc / den[0];
    }
}

/* ---- Runs of the servo on the axis -------------------------------------------------------- */

typedef struct {
    double theta[N_STEPS];
    double tau[N_STEPS];
    int limited[N_STEPS];
} run;

/* theta_cmd[k], omega_ff[k] with FF off, f32 or q31, from rest at 0. */
static void servo_run(const pm3r_servo_params *p, int q31, const double *theta_cmd,
                      const double *omega_ff, const double *tau_core, double load, run *r)
{
    axis a = {p->inertia, p->period, 0.0, 0.0, load, p->encoder_cpr};
    pm3r_servo_instance_f32 sf;
    pm3r_servo_instance_q31 sq;
    if (q31) {
        assert_int_equal(pm3r_servo_init_q31(&sq, p), PM3R_SERVO_OK);
        pm3r_servo_set_ff_q31(&sq, tau_core != NULL, 0u);
        pm3r_servo_reset_q31(&sq, axis_count(&a));
    } else {
        assert_int_equal(pm3r_servo_init_f32(&sf, p), PM3R_SERVO_OK);
        pm3r_servo_set_ff_f32(&sf, tau_core != NULL, 0u);
        pm3r_servo_reset_f32(&sf, axis_count(&a));
    }
    for (size_t k = 0; k < N_STEPS; ++k) {
        r->theta[k] = a.theta;
        const double tc = tau_core != NULL ? tau_core[k] : 0.0;
        double tau;
        if (q31) {
            const pm3r_servo_ref_q31 ref = {(int32_t)nearbyint(ldexp(theta_cmd[k], PM3R_SQF_ANGLE)),
                                            (int32_t)nearbyint(ldexp(omega_ff[k], PM3R_SQF_SPEED)),
                                            (int32_t)nearbyint(ldexp(omega_ff[k], PM3R_SQF_SPEED)),
                                            (int32_t)nearbyint(ldexp(tc, PM3R_SQF_TORQUE))};
            pm3r_servo_out_q31 out;
            pm3r_servo_step_q31(&sq, &ref, axis_count(&a), &out);
            tau = ldexp((double)out.tau, -PM3R_SQF_TORQUE);
            r->limited[k] = out.limited;
        } else {
            const pm3r_servo_ref_f32 ref = {(float)theta_cmd[k], (float)omega_ff[k], (float)omega_ff[k],
                                            (float)tc};
            pm3r_servo_out_f32 out;
            pm3r_servo_step_f32(&sf, &ref, axis_count(&a), &out);
            tau = (double)out.tau;
            r->limited[k] = out.limited;
        }
        r->tau[k] = tau;
        axis_hold(&a, tau);
    }
}

static run run_a, run_b;
static double cmd[N_STEPS], ff[N_STEPS], u_in[N_STEPS], expect[N_STEPS];

static double max_dev(const double *a, const double *b, size_t n)
{
    double m = 0.0;
    for (size_t k = 0; k < n; ++k) {
        m = fmax(m, fabs(a[k] - b[k]));
    }
    return m;
}

/* A step of the angle command, on two inertias (the default machine's axis, about 5e-5
 * kg*m^2, and six times it), against the transfer function. Bound: the encoder's half count
 * (2^24 counts: 1.9e-7 rad) enters the loop as measurement noise, which the loop passes at
 * most with its complementary sensitivity's peak (below 2 at these gains); float rounds at
 * 1e-9 of the 0.01 rad step; q31's gains round at 2e-5 relative. 1e-6 rad (1e-4 of the step)
 * covers these with a factor of 2 or more. */
static void step_case(int q31, double J)
{
    const pm3r_servo_params p = params(J, PM3R_SERVO_CPR_MAX);
    for (size_t k = 0; k < N_STEPS; ++k) {
        cmd[k] = 0.01;
        ff[k] = 0.0;
        u_in[k] = p.kp * cmd[k] + ff[k];
    }
    tf_response(&p, u_in, expect, N_STEPS);
    /* The oracle settles to the step (the loop has an integrator). */
    assert_true(fabs(expect[N_STEPS - 1] - 0.01) < 1e-6);
    servo_run(&p, q31, cmd, ff, NULL, 0.0, &run_a);
    const double dev = max_dev(run_a.theta, expect, N_STEPS);
    if (!(dev <= 1e-6)) {
        fail_msg("%s J %g: step response off the transfer function by %.3g rad", q31 ? "q31" : "f32", J, dev);
    }
}

static void test_step_f32(void **s)
{
    (void)s;
    step_case(0, 5.25e-5);
    step_case(0, 3.2e-4);
}

static void test_step_q31(void **s)
{
    (void)s;
    step_case(1, 5.25e-5);
    step_case(1, 3.2e-4);
}

/* A ramp of 20 rad/s with the speed feedforward, from rest: the transient against the transfer
 * function (the same bound: the quantisation is unchanged, float's rounding of the angle, up to
 * 6 rad here, stays below 5e-7 rad), and no following error left at the end beyond it. */
static void ramp_case(int q31)
{
    const pm3r_servo_params p = params(5.25e-5, PM3R_SERVO_CPR_MAX);
    const double v = 20.0;
    for (size_t k = 0; k < N_STEPS; ++k) {
        cmd[k] = v * (double)k * p.period;
        ff[k] = v;
        u_in[k] = p.kp * cmd[k] + ff[k];
    }
    tf_response(&p, u_in, expect, N_STEPS);
    servo_run(&p, q31, cmd, ff, NULL, 0.0, &run_a);
    const double dev = max_dev(run_a.theta, expect, N_STEPS);
    if (!(dev <= 1e-6)) {
        fail_msg("%s: ramp response off the transfer function by %.3g rad", q31 ? "q31" : "f32", dev);
    }
    const double e_end = cmd[N_STEPS - 1] - run_a.theta[N_STEPS - 1];
    assert_true(fabs(e_end) < 1e-6);
}

static void test_ramp(void **s)
{
    (void)s;
    ramp_case(0);
    ramp_case(1);
}

/* With the torque feedforward J theta_cmd'' (a parabola, alpha 2000 rad/s^2, the servo taking
 * the torque at the cycle's mid-point, where the held torque is exact for a constant
 * acceleration) the axis follows from rest with no error beyond the encoder's quantisation;
 * without it, the error is the loop's. */
static void test_torque_ff_removes_the_error(void **s)
{
    (void)s;
    const pm3r_servo_params p = params(5.25e-5, PM3R_SERVO_CPR_MAX);
    const double alpha = 2000.0, T = p.period;
    static double tau_core[N_STEPS];
    for (int q31 = 0; q31 < 2; ++q31) {
        for (size_t k = 0; k < N_STEPS; ++k) {
            const double t = (double)k * T;
            cmd[k] = 0.5 * alpha * t * t;
            ff[k] = alpha * (t - 0.5 * T); /* at t_k - T/2, the speed estimate's time */
            tau_core[k] = p.inertia * alpha;
        }
        /* From rest at t = 0 the parabola starts with zero speed: ff[0] is -alpha T / 2,
         * the mean speed of the half cycle before 0 on the parabola's mirror; start at 0. */
        ff[0] = 0.0;
        servo_run(&p, q31, cmd, ff, tau_core, 0.0, &run_a);
        servo_run(&p, q31, cmd, ff, NULL, 0.0, &run_b);
        double with = 0.0, without = 0.0;
        for (size_t k = 0; k < N_STEPS; ++k) {
            with = fmax(with, fabs(cmd[k] - run_a.theta[k]));
            without = fmax(without, fabs(cmd[k] - run_b.theta[k]));
        }
        if (!(with < 2e-6 && without > 100.0 * with)) {
            fail_msg("%s: max following error %.3g rad with torque FF, %.3g without", q31 ? "q31" : "f32",
                     with, without);
        }
    }
}

/* The held torque's timing: on a 20 Hz sine of 1 rad (torque amplitude J A w^2 = 0.83 N*m),
 * the torque FF taken at the middle of each held cycle leaves a following error more than ten
 * times smaller than the same FF taken at the cycle's start (whose torque error, J A w^3 T / 2
 * = 5e-3 N*m, is first order in T against the mid-point's second order). */
static void test_mid_point_feedforward(void **s)
{
    (void)s;
    const pm3r_servo_params p = params(5.25e-5, PM3R_SERVO_CPR_MAX);
    const double A = 1.0, w = TWO_PI * 20.0, T = p.period;
    static double tau_mid[N_STEPS], tau_start[N_STEPS];
    for (size_t k = 0; k < N_STEPS; ++k) {
        const double t = (double)k * T;
        cmd[k] = A * sin(w * t);
        ff[k] = A * w * cos(w * (t - 0.5 * T));
        tau_mid[k] = -p.inertia * A * w * w * sin(w * (t + 0.5 * T));
        tau_start[k] = -p.inertia * A * w * w * sin(w * t);
    }
    double rms[2] = {0.0, 0.0};
    for (int q31 = 0; q31 < 2; ++q31) {
        for (int which = 0; which < 2; ++which) {
            servo_run(&p, q31, cmd, ff, which ? tau_start : tau_mid, 0.0, &run_a);
            double sum = 0.0;
            for (size_t k = N_STEPS / 2; k < N_STEPS; ++k) {
                sum += (cmd[k] - run_a.theta[k]) * (cmd[k] - run_a.theta[k]);
            }
            rms[which] = sqrt(sum / (double)(N_STEPS / 2));
        }
        if (!(rms[0] * 10.0 < rms[1])) {
            fail_msg("%s: rms following error %.3g rad with the mid-point FF, %.3g with the start's",
                     q31 ? "q31" : "f32", rms[0], rms[1]);
        }
    }
}

/* Anti-windup: a 0.3 rad step against a 0.05 N*m limit (1000 rad/s^2 on this axis) keeps the
 * torque clamped for more than 100 cycles; the step is small enough that the limited torque
 * can still brake the axis onto the position loop's approach (at the crossing of omega and
 * Kp e, about 0.35 rad before the target by the bang-bang motion, the braking needed, Kp
 * omega = 870 rad/s^2, is within the 1000), so any overshoot is the integral's. With the
 * conditional integration it stays below 1% of the step; a PI without it (the same loop, run
 * here) overshoots by more, so the bound tells the two apart. */
static void test_anti_windup(void **s)
{
    (void)s;
    pm3r_servo_params p = params(5.25e-5, 1048576u);
    p.torque_peak = 0.05;
    const double step = 0.3;
    for (int q31 = 0; q31 < 2; ++q31) {
        for (size_t k = 0; k < N_STEPS; ++k) {
            cmd[k] = step;
            ff[k] = 0.0;
        }
        servo_run(&p, q31, cmd, ff, NULL, 0.0, &run_a);
        size_t clamped = 0;
        double top = 0.0;
        for (size_t k = 0; k < N_STEPS; ++k) {
            clamped += (size_t)run_a.limited[k];
            top = fmax(top, run_a.theta[k]);
            assert_true(fabs(run_a.tau[k]) <= p.torque_peak + 2.4e-7); /* the limit, rounded to float or Q10.21 */
        }
        assert_true(clamped > 100u);
        if (!(top - step < 0.01 * step)) {
            fail_msg("%s: overshoot %.3g rad after saturation", q31 ? "q31" : "f32", top - step);
        }
        assert_true(fabs(run_a.theta[N_STEPS - 1] - step) < 1e-3);
    }
    /* The naive PI: integrates whatever the clamp. */
    axis a = {p.inertia, p.period, 0.0, 0.0, 0.0, p.encoder_cpr};
    const double kv = p.inertia * TWO_PI * p.fv, kit = kv * TWO_PI * p.fi * p.period;
    double integral = 0.0, top = 0.0, prev = 0.0;
    for (size_t k = 0; k < N_STEPS; ++k) {
        const double th = (double)axis_count(&a) * TWO_PI / (double)p.encoder_cpr;
        const double e_v = p.kp * (step - th) - (th - prev) / p.period;
        prev = th;
        integral += kit * e_v;
        const double u = kv * e_v + integral;
        axis_hold(&a, fmax(-p.torque_peak, fmin(p.torque_peak, u)));
        top = fmax(top, a.theta);
    }
    if (!(top - step > 0.01 * step)) {
        fail_msg("the PI without anti-windup overshoots by %.3g rad only", top - step);
    }
}

/* The limit: any demand beyond the peak gives the peak exactly, with the flag. */
static void test_torque_limit(void **s)
{
    (void)s;
    pm3r_servo_params p = params(5.25e-5, 1048576u);
    p.torque_peak = 3.8;
    pm3r_servo_instance_f32 sf;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    const double demand[4] = {10.0, -10.0, 3.7, -500.0};
    for (int i = 0; i < 4; ++i) {
        pm3r_servo_reset_f32(&sf, 0);
        pm3r_servo_reset_q31(&sq, 0);
        const pm3r_servo_ref_f32 rf = {0.0f, 0.0f, 0.0f, (float)demand[i]};
        const pm3r_servo_ref_q31 rq = {0, 0, 0, (int32_t)nearbyint(ldexp(demand[i], PM3R_SQF_TORQUE))};
        pm3r_servo_out_f32 of;
        pm3r_servo_out_q31 oq;
        pm3r_servo_step_f32(&sf, &rf, 0, &of);
        pm3r_servo_step_q31(&sq, &rq, 0, &oq);
        const int over = fabs(demand[i]) > 3.8;
        const double want = over ? copysign(3.8, demand[i]) : demand[i];
        assert_int_equal(of.limited, over);
        assert_int_equal(oq.limited, over);
        assert_true(of.tau == (float)want);
        assert_int_equal(oq.tau, (int32_t)nearbyint(ldexp(want, PM3R_SQF_TORQUE)));
    }
}

/* Bumpless switching: the axis holds still against a 0.5 N*m load that the torque FF carries.
 * Switching the FF off (then on again) moves the torque by at most 2 x 0.5 N*m x T / ff_ramp
 * per cycle (0.01 N*m: the ramp's share, the loop's reaction adding less than it), where an
 * unramped switch would step it by the whole 0.5 N*m; the load is then carried by the integral
 * within 1 mN*m. The axis moves while the integral takes the load over, by less than the load
 * over the loop's stiffness without the integral, 0.5 / (Kv Kp) = 0.3 rad. */
static void test_bumpless_ff(void **s)
{
    (void)s;
    const pm3r_servo_params p = params(5.25e-5, 1048576u);
    const double load = -0.5, bound = 2.0 * 0.5 * p.period / p.ff_ramp;
    for (int q31 = 0; q31 < 2; ++q31) {
        axis a = {p.inertia, p.period, 0.0, 0.0, load, p.encoder_cpr};
        pm3r_servo_instance_f32 sf;
        pm3r_servo_instance_q31 sq;
        assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
        assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
        double prev = 0.5, worst = 0.0, drift = 0.0, tau = 0.0;
        for (int phase = 0; phase < 3; ++phase) {
            const uint8_t on = phase != 1;
            if (q31) {
                pm3r_servo_set_ff_q31(&sq, on, 0u);
            } else {
                pm3r_servo_set_ff_f32(&sf, on, 0u);
            }
            for (int k = 0; k < 2000; ++k) {
                if (q31) {
                    const pm3r_servo_ref_q31 r = {0, 0, 0, (int32_t)nearbyint(ldexp(0.5, PM3R_SQF_TORQUE))};
                    pm3r_servo_out_q31 o;
                    pm3r_servo_step_q31(&sq, &r, axis_count(&a), &o);
                    tau = ldexp((double)o.tau, -PM3R_SQF_TORQUE);
                } else {
                    const pm3r_servo_ref_f32 r = {0.0f, 0.0f, 0.0f, 0.5f};
                    pm3r_servo_out_f32 o;
                    pm3r_servo_step_f32(&sf, &r, axis_count(&a), &o);
                    tau = (double)o.tau;
                }
                worst = fmax(worst, fabs(tau - prev));
                prev = tau;
                axis_hold(&a, tau);
                drift = fmax(drift, fabs(a.theta));
            }
            if (!(fabs(tau - 0.5) < 1e-3)) {
                fail_msg("%s phase %d: torque %.6g at the end, load 0.5", q31 ? "q31" : "f32", phase, tau);
            }
        }
        const double stiffness = p.inertia * TWO_PI * p.fv * p.kp;
        if (!(worst <= bound && drift < 0.5 / stiffness)) {
            fail_msg("%s: torque step %.3g N*m per cycle (bound %.3g), drift %.3g rad", q31 ? "q31" : "f32",
                     worst, bound, drift);
        }
    }
}

/* The hold: after following a ramp, hold() brings the axis back to the angle of the last count
 * and keeps it there, FF off at once (tau_ff 0 from the first cycle). A following error over
 * the maximum enters the hold in that same cycle on the angle just read. */
static void test_hold(void **s)
{
    (void)s;
    pm3r_servo_params p = with_friction(params(5.25e-5, 1048576u));
    pm3r_servo_instance_f32 sf;
    assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
    axis a = {p.inertia, p.period, 0.0, 0.0, 0.0, p.encoder_cpr};
    pm3r_servo_reset_f32(&sf, 0);
    pm3r_servo_out_f32 o;
    int32_t last = 0;
    for (int k = 0; k < 1000; ++k) {
        const float t = (float)k * (float)p.period;
        const pm3r_servo_ref_f32 r = {10.0f * t, 10.0f, 10.0f, 0.0f};
        last = axis_count(&a);
        pm3r_servo_step_f32(&sf, &r, last, &o);
        axis_hold(&a, (double)o.tau);
    }
    assert_true(fabsf(o.tau_ff) > 0.03f); /* the friction FF was on */
    pm3r_servo_hold_f32(&sf);
    const double held = (double)sf.theta_hold;
    assert_true(fabs(held - (double)last * TWO_PI / 1048576.0) < 1e-5);
    for (int k = 0; k < 5000; ++k) {
        const pm3r_servo_ref_f32 r = {100.0f, 50.0f, 50.0f, 1.0f}; /* ignored in the hold */
        pm3r_servo_step_f32(&sf, &r, axis_count(&a), &o);
        assert_true(o.tau_ff == 0.0f);
        axis_hold(&a, (double)o.tau);
    }
    assert_true(fabs(a.theta - held) < 1e-5);
    assert_true(fabs(a.omega) < 1e-3);

    /* Over the maximum: hold at once. */
    p.following_error_max = 0.01;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_reset_f32(&sf, 1000);
    pm3r_servo_reset_q31(&sq, 1000);
    const pm3r_servo_ref_f32 rf = {0.02f, 0.0f, 0.0f, 0.0f};
    const pm3r_servo_ref_q31 rq = {(int32_t)nearbyint(ldexp(0.02, PM3R_SQF_ANGLE)), 0, 0, 0};
    pm3r_servo_step_f32(&sf, &rf, 0, &o);
    pm3r_servo_out_q31 oq;
    pm3r_servo_step_q31(&sq, &rq, 0, &oq);
    assert_int_equal(o.over, 1);
    assert_int_equal(oq.over, 1);
    assert_int_equal(sf.hold, 1);
    assert_int_equal(sq.hold, 1);
    assert_true(o.following_error == 0.02f);
    assert_int_equal(oq.following_error, rq.theta);
    /* Holding the angle just read (count 0), at rest there apart from the speed estimate of the
     * last step (1000 counts back): the torque brakes that speed only. */
    assert_true(sf.theta_hold == 0.0f);
    assert_int_equal(sq.theta_hold, 0);
    assert_true(o.tau_ff == 0.0f && oq.tau_ff == 0);
}

/* The references at t_k and t_k - T/2 from the core's values at t_k + T/2: exact for a
 * quadratic q(t) = q0 + v t + a t^2 / 2 (hand values: lead 5 mm, T 100 us, the mid-point at
 * t = 0 with q 0.06 m, v 0.1 m/s, a 2 m/s^2). */
static void test_ref_from_core(void **s)
{
    (void)s;
    const pm3r_servo_params p = params(5.25e-5, 1048576u);
    const double q0 = 0.06, v = 0.1, acc = 2.0, T = 1e-4, r = TWO_PI / 0.005;
    const double theta_k = r * (q0 - v * T / 2 + acc * T * T / 8);
    const double omega_e = r * (v - acc * T);
    pm3r_servo_instance_f32 sf;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_ref_f32 rf;
    pm3r_servo_ref_core_f32(&sf, (float)q0, (float)v, (float)acc, 0.7f, &rf);
    /* float at 75 rad: ulp 7.6e-6 rad */
    assert_true(fabs((double)rf.theta - theta_k) < 2e-5);
    assert_true(fabs((double)rf.omega - omega_e) < 1e-4);
    assert_true(fabs((double)rf.omega_mid - r * v) < 1e-4);
    assert_true(rf.tau == 0.7f);
    pm3r_servo_ref_q31 rq;
    pm3r_servo_ref_core_q31(&sq, (int32_t)nearbyint(ldexp(q0, 28)), (int32_t)nearbyint(ldexp(v, 25)),
                            (int32_t)nearbyint(ldexp(acc, 22)), 12345, &rq);
    /* Within 2 LSB of Q9.22 plus the inputs' rounding (q's 3.7e-9 m is 4.7e-6 rad). */
    assert_true(fabs(ldexp((double)rq.theta, -22) - theta_k) < 5e-6);
    assert_true(fabs(ldexp((double)rq.omega, -19) - omega_e) < 1e-4);
    assert_int_equal(rq.tau, 12345);
}

/* The q31 formats at the ends of their ranges: every narrowing saturates at the int32 ends
 * exactly, nothing wraps (UBSan would flag an overflow in the san build). */
static void test_q31_range_ends(void **s)
{
    (void)s;
    pm3r_servo_params p = params(5.25e-5, PM3R_SERVO_CPR_MIN);
    p.torque_peak = 10.0;
    p.friction_coulomb = 2.0;
    p.friction_viscous = 1e-3;
    p.friction_omega_s = 0.5;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_out_q31 o;
    /* 2^31 counts of 256 per rev: 5e7 rad, far past +-512: the angle saturates. */
    pm3r_servo_reset_q31(&sq, INT32_MAX);
    pm3r_servo_step_q31(&sq, NULL, INT32_MAX, &o);
    assert_int_equal(o.theta, INT32_MAX);
    assert_int_equal(o.omega, 0);
    pm3r_servo_reset_q31(&sq, INT32_MIN);
    pm3r_servo_step_q31(&sq, NULL, INT32_MIN, &o);
    assert_int_equal(o.theta, INT32_MIN);
    /* A count jump of 2^31 - 1 in one cycle: the speed saturates, so does the torque (the
     * following error, saturated too, is over the maximum: the hold brakes the speed). */
    pm3r_servo_reset_q31(&sq, 0);
    const pm3r_servo_ref_q31 zero = {0, 0, 0, 0};
    pm3r_servo_step_q31(&sq, &zero, INT32_MAX, &o);
    assert_int_equal(o.omega, INT32_MAX);
    assert_int_equal(o.theta, INT32_MAX);
    assert_int_equal(o.following_error, -INT32_MAX);
    assert_int_equal(o.tau, -sq.torque_peak);
    assert_int_equal(o.limited, 1);
    assert_int_equal(o.over, 1);
    /* The command at the top end against the measured at the bottom: e saturates. */
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_reset_q31(&sq, INT32_MIN);
    const pm3r_servo_ref_q31 top = {INT32_MAX, INT32_MAX, INT32_MAX, INT32_MAX};
    pm3r_servo_step_q31(&sq, &top, INT32_MIN, &o);
    assert_int_equal(o.following_error, INT32_MAX);
    assert_int_equal(o.over, 1);
    /* Friction at the speed format's end: coulomb tanh(8192) + viscous 4096, by hand. */
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_set_ff_q31(&sq, 0u, 1u);
    pm3r_servo_reset_q31(&sq, 0);
    const pm3r_servo_ref_q31 fast = {0, 0, INT32_MAX, 0};
    pm3r_servo_step_q31(&sq, &fast, 0, &o);
    /* The coefficients as the format holds them: viscous 1e-3 rounded to Q4.27. */
    const double viscous = ldexp(nearbyint(ldexp(1e-3, 27)), -27);
    const double want = 2.0 * tanh(8.0) + viscous * ldexp((double)INT32_MAX, -19);
    if (!(fabs(ldexp((double)o.tau_ff, -21) - want) < 4e-6)) {
        fail_msg("friction at the top speed %.9g, by hand %.9g", ldexp((double)o.tau_ff, -21), want);
    }
    const pm3r_servo_ref_q31 slow = {0, 0, INT32_MIN, 0};
    pm3r_servo_reset_q31(&sq, 0);
    pm3r_servo_step_q31(&sq, &slow, 0, &o);
    assert_true(fabs(ldexp((double)o.tau_ff, -21) + 2.0 * tanh(8.0) + viscous * 4096.0) < 4e-6);
    /* The core's slider position at its format's end (8 m): 10,053 rad, saturated. */
    pm3r_servo_ref_q31 r;
    pm3r_servo_ref_core_q31(&sq, INT32_MAX, INT32_MAX, INT32_MAX, 7, &r);
    assert_int_equal(r.theta, INT32_MAX);
    assert_int_equal(r.omega_mid, INT32_MAX);
    pm3r_servo_ref_core_q31(&sq, INT32_MIN, INT32_MIN, INT32_MIN, 7, &r);
    assert_int_equal(r.theta, INT32_MIN);
    assert_int_equal(r.omega_mid, INT32_MIN);
}

/* tanh of the q31 friction against tanh, over the table and past it. */
static void test_q31_tanh(void **s)
{
    (void)s;
    pm3r_servo_params p = params(5.25e-5, 1048576u);
    p.friction_coulomb = 1.0;
    p.friction_omega_s = 1.0;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_set_ff_q31(&sq, 0u, 1u);
    double worst = 0.0;
    for (int i = -1000; i <= 1000; ++i) {
        const double w = (double)i * 0.0123;
        pm3r_servo_reset_q31(&sq, 0);
        const pm3r_servo_ref_q31 r = {0, 0, (int32_t)nearbyint(ldexp(w, 19)), 0};
        pm3r_servo_out_q31 o;
        pm3r_servo_step_q31(&sq, &r, 0, &o);
        worst = fmax(worst, fabs(ldexp((double)o.tau_ff, -21) - tanh(ldexp(nearbyint(ldexp(w, 19)), -19))));
    }
    /* The table's linear interpolation: h^2 / 8 max|tanh''| = 0.77 / 2048 = 3.8e-4 at h = 1/16,
     * rounding a few LSB more. */
    assert_true(worst < 4e-4);
}

/* f32 and q31 on the same motion with both FF terms and friction: they agree to the q31
 * formats' resolution, the angle within 2e-6 rad over the run. Their angles being that close
 * (a sixth of a count), their counts differ by one at times, which moves the speed estimate by
 * a quantum 2 pi / (cpr T) and the torque by Kv times it (2.0e-3 N*m): the torque bound is
 * that plus 1e-4 N*m. */
static void test_f32_q31_agree(void **s)
{
    (void)s;
    const pm3r_servo_params p = with_friction(params(5.25e-5, 1048576u));
    static double tau_core[N_STEPS];
    for (size_t k = 0; k < N_STEPS; ++k) {
        const double t = (double)k * p.period;
        cmd[k] = 3.0 * sin(TWO_PI * 5.0 * t);
        ff[k] = 3.0 * TWO_PI * 5.0 * cos(TWO_PI * 5.0 * (t - 0.5 * p.period));
        tau_core[k] = -p.inertia * 3.0 * 25.0 * TWO_PI * TWO_PI * sin(TWO_PI * 5.0 * (t + 0.5 * p.period));
    }
    servo_run(&p, 0, cmd, ff, tau_core, 0.0, &run_a);
    servo_run(&p, 1, cmd, ff, tau_core, 0.0, &run_b);
    const double dth = max_dev(run_a.theta, run_b.theta, N_STEPS);
    const double dtau = max_dev(run_a.tau, run_b.tau, N_STEPS);
    const double quantum = TWO_PI / ((double)p.encoder_cpr * p.period) * p.inertia * TWO_PI * p.fv;
    if (!(dth < 2e-6 && dtau < quantum + 1e-4)) {
        fail_msg("f32 vs q31: angle %.3g rad, torque %.3g N*m apart", dth, dtau);
    }
}

/* Bad parameters: refused, the instance untouched. */
static void test_init_refusals(void **s)
{
    (void)s;
    pm3r_servo_params good = params(5.25e-5, 1048576u);
    pm3r_servo_instance_f32 sf;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_f32(NULL, &good), PM3R_SERVO_ERR_ARG);
    assert_int_equal(pm3r_servo_init_q31(&sq, NULL), PM3R_SERVO_ERR_ARG);
    pm3r_servo_params bad[10];
    for (int i = 0; i < 10; ++i) {
        bad[i] = good;
    }
    bad[0].inertia = 0.0;
    bad[1].fv = 0.3 / good.period; /* past 1 / (4 T) */
    bad[2].kp = 3.2 * good.fv;     /* past pi fv */
    bad[3].fi = 0.6 * good.fv;
    bad[4].encoder_cpr = 100u;
    bad[5].torque_peak = -1.0;
    bad[6].friction_omega_s = 0.0; /* with a Coulomb term */
    bad[6].friction_coulomb = 0.04;
    bad[7].following_error_max = nan("");
    bad[8].ff_ramp = 0.5 * good.period;
    bad[9].period = 0.5;
    for (int i = 0; i < 10; ++i) {
        memset(&sf, 0x5A, sizeof sf);
        const pm3r_servo_instance_f32 before = sf;
        assert_int_equal(pm3r_servo_init_f32(&sf, &bad[i]), PM3R_SERVO_ERR_PARAM);
        assert_int_equal(pm3r_servo_init_q31(&sq, &bad[i]), PM3R_SERVO_ERR_PARAM);
        assert_memory_equal(&sf, &before, sizeof sf);
    }
    /* In range for the float servo, beyond q31's: Kv = J 2 pi fv above 16 N*m*s/rad, and a
     * stroke of 0.3 m at 5 mm (377 rad, past half the angle format). */
    pm3r_servo_params big = good;
    big.inertia = 0.5;
    assert_int_equal(pm3r_servo_init_f32(&sf, &big), PM3R_SERVO_OK);
    assert_int_equal(pm3r_servo_init_q31(&sq, &big), PM3R_SERVO_ERR_RANGE);
    big = good;
    big.stroke_max_abs = 0.3;
    assert_int_equal(pm3r_servo_init_q31(&sq, &big), PM3R_SERVO_ERR_RANGE);
}

/* Arming on a moving axis (bumpless transfer). One case: arm (1) or plain reset (0), f32 or
 * q31, the axis starting at theta0 = 0 and omega0, the reference of that motion exactly
 * (theta_cmd = omega0 t, omega_cmd = omega0), FF as given with tau_core, a constant load.
 * Returns the first cycle's torque; *worst the largest |following error| over n cycles. */
static double arm_case(int arm, int q31, double omega0, int ff_torque, double tau_core, double load,
                       int n, double *worst)
{
    const pm3r_servo_params p = params(5.25e-5, PM3R_SERVO_CPR_MAX);
    axis a = {p.inertia, p.period, 0.0, omega0, load, p.encoder_cpr};
    pm3r_servo_instance_f32 sf;
    pm3r_servo_instance_q31 sq;
    assert_int_equal(pm3r_servo_init_f32(&sf, &p), PM3R_SERVO_OK);
    assert_int_equal(pm3r_servo_init_q31(&sq, &p), PM3R_SERVO_OK);
    pm3r_servo_set_ff_f32(&sf, (uint8_t)ff_torque, 0u);
    pm3r_servo_set_ff_q31(&sq, (uint8_t)ff_torque, 0u);
    if (arm) {
        pm3r_servo_arm_f32(&sf, axis_count(&a));
        pm3r_servo_arm_q31(&sq, axis_count(&a));
    } else {
        pm3r_servo_reset_f32(&sf, axis_count(&a));
        pm3r_servo_reset_q31(&sq, axis_count(&a));
    }
    double first = 0.0;
    *worst = 0.0;
    for (int k = 0; k < n; ++k) {
        const double t = (double)k * p.period;
        double tau, err;
        if (q31) {
            const pm3r_servo_ref_q31 r = {(int32_t)nearbyint(ldexp(omega0 * t, PM3R_SQF_ANGLE)),
                                          (int32_t)nearbyint(ldexp(omega0, PM3R_SQF_SPEED)),
                                          (int32_t)nearbyint(ldexp(omega0, PM3R_SQF_SPEED)),
                                          (int32_t)nearbyint(ldexp(tau_core, PM3R_SQF_TORQUE))};
            pm3r_servo_out_q31 o;
            pm3r_servo_step_q31(&sq, &r, axis_count(&a), &o);
            tau = ldexp((double)o.tau, -PM3R_SQF_TORQUE);
            err = ldexp((double)o.following_error, -PM3R_SQF_ANGLE);
        } else {
            const pm3r_servo_ref_f32 r = {(float)(omega0 * t), (float)omega0, (float)omega0,
                                          (float)tau_core};
            pm3r_servo_out_f32 o;
            pm3r_servo_step_f32(&sf, &r, axis_count(&a), &o);
            tau = (double)o.tau;
            err = (double)o.following_error;
        }
        if (k == 0) {
            first = tau;
        }
        *worst = fmax(*worst, fabs(err));
        axis_hold(&a, tau);
    }
    return first;
}

/* Armed on an axis already turning at 20 rad/s along its reference (no load, tau_core 0, FF
 * on): the seeded speed estimate is the axis' own, so the loops see no error and the axis goes
 * on as it was; the torque stays at the encoder's noise (a speed quantum of 2 pi / (2^24 T) =
 * 3.7e-3 rad/s times Kv = 0.033 N*m*s/rad is 1.2e-4 N*m) and the error within a few counts
 * (3.7e-7 rad each). With a plain reset the first estimate is 0: the velocity loop sees
 * 20 rad/s of error, a kick of Kv 20 = 0.66 N*m, and the axis is jerked off its path. */
static void test_arm_on_a_moving_axis(void **s)
{
    (void)s;
    for (int q31 = 0; q31 <= 1; ++q31) {
        double worst_arm, worst_reset;
        const double first_arm = arm_case(1, q31, 20.0, 1, 0.0, 0.0, 2000, &worst_arm);
        const double first_reset = arm_case(0, q31, 20.0, 1, 0.0, 0.0, 2000, &worst_reset);
        if (!(fabs(first_arm) < 1e-3 && worst_arm < 2e-6)) {
            fail_msg("%s armed: first torque %.3g N*m, worst error %.3g rad", q31 ? "q31" : "f32",
                     first_arm, worst_arm);
        }
        if (!(fabs(first_reset) > 0.5 && worst_reset > 100.0 * worst_arm)) {
            fail_msg("%s reset: first torque %.3g N*m, worst error %.3g rad", q31 ? "q31" : "f32",
                     first_reset, worst_reset);
        }
    }
}

/* Armed with the torque FF off on an axis at rest under a constant 0.5 N*m load that the core's
 * tau (0.5 N*m) stands for: the integral starts at that tau (the model torque the switched-off
 * FF does not carry), so the first torque holds the load and the axis does not sag (error
 * within a few counts); a plain reset starts the integral at 0 and the load drops the axis
 * until the integral has taken it over. With the FF on, the FF carries it and the seed is 0:
 * the first torque is the FF's 0.5 N*m either way. */
static void test_arm_seeds_the_integral(void **s)
{
    (void)s;
    for (int q31 = 0; q31 <= 1; ++q31) {
        double worst_arm, worst_reset, worst_on;
        const double first_arm = arm_case(1, q31, 0.0, 0, 0.5, -0.5, 2000, &worst_arm);
        (void)arm_case(0, q31, 0.0, 0, 0.5, -0.5, 2000, &worst_reset);
        const double first_on = arm_case(1, q31, 0.0, 1, 0.5, -0.5, 2000, &worst_on);
        if (!(fabs(first_arm - 0.5) < 1e-4 && worst_arm < 2e-6 && worst_reset > 100.0 * worst_arm)) {
            fail_msg("%s FF off: armed first torque %.6g N*m, worst %.3g rad; reset worst %.3g rad",
                     q31 ? "q31" : "f32", first_arm, worst_arm, worst_reset);
        }
        if (!(fabs(first_on - 0.5) < 1e-4 && worst_on < 2e-6)) {
            fail_msg("%s FF on: first torque %.6g N*m, worst %.3g rad", q31 ? "q31" : "f32", first_on,
                     worst_on);
        }
    }
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_step_f32),
               cmocka_unit_test(test_step_q31),
               cmocka_unit_test(test_ramp),
               cmocka_unit_test(test_torque_ff_removes_the_error),
               cmocka_unit_test(test_mid_point_feedforward),
               cmocka_unit_test(test_anti_windup),
               cmocka_unit_test(test_torque_limit),
               cmocka_unit_test(test_bumpless_ff),
               cmocka_unit_test(test_hold),
               cmocka_unit_test(test_ref_from_core),
               cmocka_unit_test(test_q31_range_ends),
               cmocka_unit_test(test_q31_tanh),
               cmocka_unit_test(test_f32_q31_agree),
               cmocka_unit_test(test_init_refusals),
               cmocka_unit_test(test_arm_on_a_moving_axis),
               cmocka_unit_test(test_arm_seeds_the_integral))
