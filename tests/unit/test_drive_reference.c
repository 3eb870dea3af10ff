/* test_drive_reference.c: the drive end to end against the reference model. Three drives
 * (nodes 1..3) in lockstep take the built-in trajectories as 1 kHz setpoint frames (each value
 * rounded to its wire LSB) and answer with their status frames; each status, decoded from the
 * wire, must match the reference evaluated at the setpoint's time on the exact trajectory
 * (pm3r_vec_build: pm3r_ref_evaluate at t_k) within the tolerances the core variant itself is
 * held to (tests/support/vectors.c: float q 1e-7 m, qd and qdd 1e-5 of their peak, tau and every
 * part 1e-4 of the peak torque; fixed point 5e-7 m, 1e-4, 1e-3). So the wire's quantisation,
 * the drive's conversions and the status frame together stay inside the core's budget. Also:
 * the servo setpoints theta = 2 pi q / lead and omega = 2 pi qd / lead, the torque handed to
 * the servo, the decomposition frames, and a constant external wrench sent as a Wrench frame.
 * The three share one fake bus with group stop on (fake_group): each hears the others'
 * statuses, and none may stop the group on a clean run. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "fake_port.h"
#include "pm3r/pm3r_drive.h"
#include "pm3r_can.h"
#include "pm3r_ref.h"
#include "pm3r_wire.h"
#include "test_main.h"
#include "vectors.h"

static const double kPi = 3.14159265358979323846;

static fake_group group;

typedef struct worst {
    double q, qd, qdd, tau, power, theta, omega, parts; /* worst error / bound */
} worst;

static void track(double *w, double err, double bound, const char *what, const char *traj, size_t k,
                  unsigned node)
{
    const double r = err / bound;
    if (r > *w) {
        *w = r;
    }
    if (!(err <= bound)) {
        fail_msg("%s: %s at step %zu, node %u: error %.3g > bound %.3g", traj, what, k, node, err, bound);
    }
}

static const pm3r_can_frame *last_frame(const fake_port *f, uint32_t id)
{
    const size_t n = fake_port_count_id(f, id);
    return n > 0u ? fake_port_find_id(f, id, n - 1u) : NULL;
}

static void run(const char *traj, pm3r_drive_variant variant, const pm3r_vec_tol *tol,
                const pm3r_vec_wrench *wrench)
{
    pm3r_ref_params params;
    assert_int_equal(pm3r_vec_load_params(PM3R_TOP, PM3R_VEC_DEFAULT_PARAMS, &params), 0);
    pm3r_vec_set set;
    assert_int_equal(pm3r_vec_build(&params, traj, 1000.0, wrench, &set), 0);

    /* Peaks over the trajectory, from the reference. */
    double peak_qd = 0, peak_qdd = 0, peak_tau = 0, peak_dtheta = 0;
    for (size_t k = 0; k < set.n; ++k) {
        assert_int_equal(set.expect[k], 0); /* these trajectories stay clear of the guard */
        for (int i = 0; i < 3; ++i) {
            peak_qd = fmax(peak_qd, fabs(set.ref[k].qd[i]));
            peak_qdd = fmax(peak_qdd, fabs(set.ref[k].qdd[i]));
            peak_tau = fmax(peak_tau, fabs(set.ref[k].tau[i]));
            peak_dtheta = fmax(peak_dtheta, fabs(set.ref[k].dtheta[i]));
        }
    }
    const double b_q = tol->q_abs;
    const double b_qd = tol->kin_rel * peak_qd;
    const double b_qdd = tol->kin_rel * peak_qdd;
    const double b_tau = tol->tau_rel * peak_tau;
    const double b_power = (tol->tau_rel + tol->kin_rel) * peak_tau * peak_dtheta;

    pm3r_can_frame f;
    assert_int_equal(fake_group_init(&group, variant, PM3R_DRIVE_LOCKSTEP, 3u), 0);
    for (unsigned n = 1; n <= 3; ++n) {
        /* Node 2 streams the decomposition. */
        fake_command(&f, n, PM3R_DRIVE_CMD_SET_MODE, PM3R_DRIVE_MODE_FEEDFORWARD, n == 2u, 1u);
        fake_group_send(&group, &f);
    }
    if (wrench != NULL) {
        assert_int_equal(fake_wrench(&f, wrench->force, wrench->point, wrench->moment), 0);
        fake_group_send(&group, &f);
    }
    for (unsigned n = 1; n <= 3; ++n) {
        fake_group_command(&group, n, PM3R_DRIVE_CMD_ENABLE, 2u);
        assert_int_equal(group.drive[n - 1].state, PM3R_DRIVE_ENABLED);
    }

    worst w;
    memset(&w, 0, sizeof w);
    for (size_t k = 0; k < set.n; ++k) {
        const pm3r_ref_input *in = &set.in[k];
        const pm3r_ref_output *r = &set.ref[k];
        const uint32_t t_us = (uint32_t)(k * 1000u);
        assert_int_equal(fake_setpoint(&f, (uint16_t)k, t_us, in->phi, in->dphi, in->ddphi, in->dddphi), 0);
        fake_group_clear_tx(&group);
        fake_group_send(&group, &f);
        for (unsigned n = 1; n <= 3; ++n) {
            pm3r_drive *d = &group.drive[n - 1];
            fake_port *p = &group.port[n - 1];
            const pm3r_can_frame *sf = last_frame(p, PM3R_CAN_STATUS_1_FRAME_ID - 1u + n);
            assert_non_null(sf);
            struct pm3r_can_status_1_t st;
            assert_int_equal(pm3r_can_status_1_unpack(&st, sf->data, sf->len), 0);
            if (st.state != PM3R_DRIVE_ENABLED) {
                fail_msg("%s step %zu node %u: state %u fault %u core status %d", traj, k, n, st.state, st.fault,
                         d->core_status);
            }
            assert_int_equal(st.seq, (uint16_t)k);
            assert_int_equal(st.time_us, t_us);
            assert_int_equal(st.flag_saturated, 0);
            const int i = (int)n - 1;
            const double q = ldexp((double)st.q, -PM3R_WIRE_FB_Q);
            const double qd = ldexp((double)st.qd, -PM3R_WIRE_FB_QD);
            track(&w.q, fabs(q - r->q[i]), b_q, "q", traj, k, n);
            track(&w.qd, fabs(qd - r->qd[i]), b_qd, "qd", traj, k, n);
            track(&w.qdd, fabs(ldexp((double)st.qdd, -PM3R_WIRE_FB_QDD) - r->qdd[i]), b_qdd, "qdd", traj, k, n);
            track(&w.tau, fabs(ldexp((double)st.tau, -PM3R_WIRE_FB_TAU) - r->tau[i]), b_tau, "tau", traj, k, n);
            track(&w.power, fabs(ldexp((double)st.power, -PM3R_WIRE_FB_POWER) - r->power[i]), b_power, "power",
                  traj, k, n);
            /* The servo setpoints: 2 pi / lead times q and qd, within that factor times their
             * bounds, plus float's rounding of theta (|theta| < 256 rad: 2^-16) and the wire's
             * LSBs. */
            const double rev = 2.0 * kPi / params.chain[i].lead;
            track(&w.theta, fabs(ldexp((double)st.theta_cmd, -PM3R_WIRE_FB_THETA) - rev * r->q[i]),
                  rev * b_q + ldexp(1.0, -16) + ldexp(1.0, -PM3R_WIRE_FB_THETA), "theta_cmd", traj, k, n);
            track(&w.omega, fabs(ldexp((double)st.omega_cmd, -PM3R_WIRE_FB_OMEGA) - rev * r->qd[i]),
                  rev * b_qd + ldexp(1.0, -PM3R_WIRE_FB_OMEGA), "omega_cmd", traj, k, n);
            assert_int_equal(st.tau_cmd, st.tau); /* FEEDFORWARD mode: the core's torque */
            if (n == 2u) {
                const pm3r_can_frame *df = last_frame(p, PM3R_CAN_DECOMP_2_FRAME_ID);
                assert_non_null(df);
                struct pm3r_can_decomp_1_t dc;
                assert_int_equal(pm3r_can_decomp_1_unpack(&dc, df->data, df->len), 0);
                assert_int_equal(dc.seq, (uint16_t)k);
                const int32_t got[9] = {dc.tau_acc, dc.tau_vel, dc.tau_grav, dc.tau_ext, dc.tau_platform,
                                        dc.tau_strut, dc.tau_slider, dc.tau_screw, dc.tau_rotor};
                const double want[9] = {r->tau_cause[0][i], r->tau_cause[1][i], r->tau_cause[2][i],
                                        r->tau_cause[3][i], r->tau_body[0][i], r->tau_body[1][i],
                                        r->tau_body[2][i], r->tau_body[3][i], r->tau_body[4][i]};
                for (int c = 0; c < 9; ++c) {
                    track(&w.parts, fabs(ldexp((double)got[c], -PM3R_WIRE_FB_TAU) - want[c]), b_tau, "tau part",
                          traj, k, n);
                }
            }
        }
    }
    print_message("%-4s %-15s%s worst error / bound: q %.3f qd %.3f qdd %.3f tau %.3f power %.3f "
                  "theta %.3f omega %.3f parts %.3f (%zu setpoints x 3 drives)\n",
                  variant == PM3R_DRIVE_F32 ? "f32" : "q31", traj, wrench != NULL ? "+wrench" : "", w.q, w.qd,
                  w.qdd, w.tau, w.power, w.theta, w.omega, w.parts, set.n);
    pm3r_vec_free(&set);
}

static const char *const kTrajectories[] = {"coning", "yaw_sweep", "point_to_point", "random_sines"};

static void test_f32_builtin_trajectories(void **s)
{
    (void)s;
    for (size_t t = 0; t < sizeof kTrajectories / sizeof kTrajectories[0]; ++t) {
        run(kTrajectories[t], PM3R_DRIVE_F32, &pm3r_vec_tol_f32, NULL);
    }
}

/* A constant wrench: 50 N down at 0.1 m off centre along x, plus a moment. */
static const pm3r_vec_wrench kWrench = {
    .force = {0.0, 0.0, -50.0}, .point = {0.1, 0.0, 0.0}, .moment = {1.0, 0.0, 0.5}};

static void test_f32_with_wrench(void **s)
{
    (void)s;
    run("coning", PM3R_DRIVE_F32, &pm3r_vec_tol_f32, &kWrench);
}

static void test_q31_builtin_trajectories(void **s)
{
    (void)s;
    if (!pm3r_drive_variant_built(PM3R_DRIVE_Q31)) {
        /* Not built: the drive must refuse the variant (test_drive_state checks the code). */
        skip();
    }
    for (size_t t = 0; t < sizeof kTrajectories / sizeof kTrajectories[0]; ++t) {
        run(kTrajectories[t], PM3R_DRIVE_Q31, &pm3r_vec_tol_q31, NULL);
    }
    run("coning", PM3R_DRIVE_Q31, &pm3r_vec_tol_q31, &kWrench);
}

PM3R_TEST_MAIN(NULL, NULL,
               cmocka_unit_test(test_f32_builtin_trajectories),
               cmocka_unit_test(test_f32_with_wrench),
               cmocka_unit_test(test_q31_builtin_trajectories))
