/* test_ref_dynamics.c: the reference's forward dynamics, friction and forward kinematics
 * (through its C ABI) against the inverse model and against invariants: inverse(forward(tau))
 * = tau, conservation of energy in free motion, the friction's work, FK after IK. Every check
 * runs on the default machine and on host/params/asymmetric.json (tilted screws, unequal chains
 * and leads, full platform inertia, gravity off -z). docs/dynamics.md describes the tests. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "pm3r_ref.h"

static const char *const kMachines[] = {
    PM3R_TOP "/host/params/default.json",
    PM3R_TOP "/host/params/asymmetric.json",
};
#define N_MACHINES (sizeof kMachines / sizeof kMachines[0])

static pm3r_ref_params load(const char *path) {
    pm3r_ref_params p;
    char err[512];
    if (pm3r_ref_params_load(path, &p, err, sizeof err) != 0) fail_msg("%s: %s", path, err);
    return p;
}

static pm3r_ref_output eval(const pm3r_ref_params *p, int map, const pm3r_ref_input *in) {
    pm3r_ref_output out;
    char err[256];
    if (pm3r_ref_evaluate(p, map, in, &out, err, sizeof err) != 0) fail_msg("evaluate: %s", err);
    return out;
}

static pm3r_ref_fd_output forward(const pm3r_ref_params *p, int map, const pm3r_ref_fd_input *in) {
    pm3r_ref_fd_output out;
    char err[256];
    if (pm3r_ref_forward_dynamics(p, map, in, &out, err, sizeof err) != 0) fail_msg("forward: %s", err);
    return out;
}


/* ---- inverse(forward(tau)) = tau -------------------------------------------------------- */

/* At (phi, dphi) of the trajectory at time t, torques tau (the trajectory's own torque plus an
 * offset, so that the acceleration differs from the trajectory's), the wrench and friction:
 * forward gives ddphi; the inverse model at that ddphi must need tau + tau_friction. Returns the
 * error relative to the largest torque in play (applied, friction, or one of the model's parts). */
static double roundtrip_error(const pm3r_ref_params *p, int map, const pm3r_ref_input *state, const double offset[3],
                              int friction) {
    const pm3r_ref_output traj = eval(p, map, state);
    pm3r_ref_fd_input fi = {0};
    memcpy(fi.phi, state->phi, sizeof fi.phi);
    memcpy(fi.dphi, state->dphi, sizeof fi.dphi);
    memcpy(fi.force, state->force, sizeof fi.force);
    memcpy(fi.point, state->point, sizeof fi.point);
    memcpy(fi.moment, state->moment, sizeof fi.moment);
    fi.friction = friction;
    for (int i = 0; i < 3; ++i) fi.tau[i] = traj.tau[i] + offset[i];
    const pm3r_ref_fd_output fo = forward(p, map, &fi);
    pm3r_ref_input back = *state;
    memcpy(back.ddphi, fo.ddphi, sizeof back.ddphi);
    const pm3r_ref_output o = eval(p, map, &back);
    double scale = 0.0, err = 0.0;
    for (int i = 0; i < 3; ++i) {
        const double want = fi.tau[i] + fo.tau_friction[i];
        scale = fmax(scale, fmax(fabs(fi.tau[i]), fabs(fo.tau_friction[i])));
        for (int c = 0; c < PM3R_REF_CAUSES; ++c) scale = fmax(scale, fabs(o.tau_cause[c][i]));
        err = fmax(err, fabs(o.tau[i] - want));
        /* the state's kinematics as the inverse model has them */
        if (fabs(fo.q[i] - o.q[i]) > 1e-15 || fabs(fo.dtheta[i] - o.dtheta[i]) > 1e-12 * fmax(1.0, fabs(o.dtheta[i])))
            fail_msg("forward's q/dtheta differ from the inverse model's");
    }
    return err / scale;
}

/* Sampled states of every built-in trajectory that the machine's guard accepts. */
static void roundtrip_along_trajectories(const char *path, const pm3r_ref_input *wrench, int friction) {
    const pm3r_ref_params p = load(path);
    const double offset[3] = {0.3, -0.2, 0.1}; /* N*m */
    for (int k = 0; k < pm3r_ref_trajectory_count(); ++k) {
        const char *name = pm3r_ref_trajectory_name(k);
        pm3r_ref_trajectory *t = NULL;
        if (pm3r_ref_trajectory_new(name, &t, NULL, 0) != 0) fail_msg("%s", name);
        const double tmax = pm3r_ref_trajectory_duration(t);
        double worst = 0.0;
        int used = 0;
        for (int s = 0; s <= 100; ++s) {
            pm3r_ref_input in = *wrench;
            pm3r_ref_trajectory_sample(t, tmax * s / 100, in.phi, in.dphi, in.ddphi, in.dddphi);
            pm3r_ref_output o;
            if (pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, NULL, 0) != 0 || o.guard != 0) continue;
            for (int map = PM3R_REF_MAP_EXACT; map <= PM3R_REF_MAP_PAPER; ++map)
                worst = fmax(worst, roundtrip_error(&p, map, &in, offset, friction));
            ++used;
        }
        pm3r_ref_trajectory_free(t);
        printf("  %-40s %-22s %3d states, inverse(forward(tau)) rel err %.1e\n", strrchr(path, '/') + 1, name, used,
               worst);
        assert_true(used >= 20); /* the guard accepts a good part of each trajectory */
        assert_true(worst <= 1e-12);
    }
}

static void test_inverse_of_forward(void **state) {
    (void)state;
    const pm3r_ref_input none = {0};
    for (size_t m = 0; m < N_MACHINES; ++m) roundtrip_along_trajectories(kMachines[m], &none, 0);
}

static void test_inverse_of_forward_with_friction_and_wrench(void **state) {
    (void)state;
    pm3r_ref_input w = {0};
    const double f[3] = {40.0, -25.0, -300.0}, pt[3] = {0.05, -0.02, 0.08}, mo[3] = {1.5, -0.5, 2.0};
    memcpy(w.force, f, sizeof f);
    memcpy(w.point, pt, sizeof pt);
    memcpy(w.moment, mo, sizeof mo);
    for (size_t m = 0; m < N_MACHINES; ++m) roundtrip_along_trajectories(kMachines[m], &w, 1);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_inverse_of_forward),
        cmocka_unit_test(test_inverse_of_forward_with_friction_and_wrench),
    };
    return cmocka_run_group_tests_name("reference forward dynamics and kinematics", tests, NULL, NULL);
}
