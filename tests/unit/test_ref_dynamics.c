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
    /* K = omega.M omega / 2 from forward's mass matrix, against the inverse model's K from each
     * body's velocity; U from the same heights */
    if (fabs(fo.kinetic_energy - o.kinetic_energy) > 1e-13 * o.kinetic_energy ||
        fabs(fo.potential_energy - o.potential_energy) > 1e-13 * fabs(o.potential_energy))
        fail_msg("forward's K %.17g or U %.17g differ from the inverse model's %.17g, %.17g", fo.kinetic_energy,
                 fo.potential_energy, o.kinetic_energy, o.potential_energy);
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
    /* N, m, N*m */
    const pm3r_ref_input w = {.force = {40.0, -25.0, -300.0}, .point = {0.05, -0.02, 0.08},
                              .moment = {1.5, -0.5, 2.0}};
    for (size_t m = 0; m < N_MACHINES; ++m) roundtrip_along_trajectories(kMachines[m], &w, 1);
}

/* ---- energy: free motion, gravity, friction -------------------------------------------- */

/* The integrator of these tests: classical RK4 on (phi, dphi) with the work of the friction,
 * W = integral of sum_i tau_friction_i dtheta_i dt, and of the motor torques, integrated as two
 * more states so that they get the same fourth order. Fixed step h (s). */
typedef struct {
    double phi[3], dphi[3];
    double w_friction, w_motor; /* J */
} fd_state;

typedef struct {
    const pm3r_ref_params *p;
    double tau[3]; /* N*m, held */
    int friction;
} fd_setup;

static fd_state deriv(const fd_setup *su, const fd_state *x) {
    pm3r_ref_fd_input in = {0};
    memcpy(in.phi, x->phi, sizeof in.phi);
    memcpy(in.dphi, x->dphi, sizeof in.dphi);
    memcpy(in.tau, su->tau, sizeof in.tau);
    in.friction = su->friction;
    const pm3r_ref_fd_output o = forward(su->p, PM3R_REF_MAP_EXACT, &in);
    fd_state d = {0};
    for (int k = 0; k < 3; ++k) {
        d.phi[k] = x->dphi[k];
        d.dphi[k] = o.ddphi[k];
        d.w_friction += o.tau_friction[k] * o.dtheta[k];
        d.w_motor += su->tau[k] * o.dtheta[k];
    }
    return d;
}

static fd_state axpy(const fd_state *x, double a, const fd_state *d) {
    fd_state y = *x;
    for (int k = 0; k < 3; ++k) {
        y.phi[k] += a * d->phi[k];
        y.dphi[k] += a * d->dphi[k];
    }
    y.w_friction += a * d->w_friction;
    y.w_motor += a * d->w_motor;
    return y;
}

static void rk4_step(const fd_setup *su, fd_state *x, double h) {
    const fd_state k1 = deriv(su, x);
    const fd_state x2 = axpy(x, h / 2, &k1);
    const fd_state k2 = deriv(su, &x2);
    const fd_state x3 = axpy(x, h / 2, &k2);
    const fd_state k3 = deriv(su, &x3);
    const fd_state x4 = axpy(x, h, &k3);
    const fd_state k4 = deriv(su, &x4);
    for (int k = 0; k < 3; ++k) {
        x->phi[k] += h / 6 * (k1.phi[k] + 2 * k2.phi[k] + 2 * k3.phi[k] + k4.phi[k]);
        x->dphi[k] += h / 6 * (k1.dphi[k] + 2 * k2.dphi[k] + 2 * k3.dphi[k] + k4.dphi[k]);
    }
    x->w_friction += h / 6 * (k1.w_friction + 2 * k2.w_friction + 2 * k3.w_friction + k4.w_friction);
    x->w_motor += h / 6 * (k1.w_motor + 2 * k2.w_motor + 2 * k3.w_motor + k4.w_motor);
}

/* K and U from the inverse model's own energies (body velocities and heights, not the
 * forward dynamics' mass matrix). */
static void energies(const pm3r_ref_params *p, const fd_state *x, double *kin, double *pot) {
    pm3r_ref_input in = {0};
    memcpy(in.phi, x->phi, sizeof in.phi);
    memcpy(in.dphi, x->dphi, sizeof in.dphi);
    const pm3r_ref_output o = eval(p, PM3R_REF_MAP_EXACT, &in);
    *kin = o.kinetic_energy;
    *pot = o.potential_energy;
}

typedef struct {
    double drift;   /* J, max |E(t) - E(0) - W_friction(t) - W_motor(t)| over the run */
    double k0, k_max, u_range, w_friction, w_motor; /* J */
    double travel;  /* rad, largest |phi(t) - phi(0)| component */
} energy_run;

/* 2 s from (phi0, dphi0) with held torques tau, friction on or off, step h. E = K + U. */
static energy_run run_energy(const pm3r_ref_params *p, const double phi0[3], const double dphi0[3],
                             const double tau[3], int friction, double h) {
    const fd_setup su = {p, {tau[0], tau[1], tau[2]}, friction};
    fd_state x = {{phi0[0], phi0[1], phi0[2]}, {dphi0[0], dphi0[1], dphi0[2]}, 0.0, 0.0};
    energy_run r = {0};
    double k, u;
    energies(p, &x, &k, &u);
    const double e0 = k + u, u0 = u;
    r.k0 = r.k_max = k;
    const int n = (int)lround(2.0 / h);
    for (int s = 0; s < n; ++s) {
        rk4_step(&su, &x, h);
        energies(p, &x, &k, &u);
        r.drift = fmax(r.drift, fabs(k + u - e0 - x.w_friction - x.w_motor));
        r.k_max = fmax(r.k_max, k);
        r.u_range = fmax(r.u_range, fabs(u - u0));
        for (int c = 0; c < 3; ++c) r.travel = fmax(r.travel, fabs(x.phi[c] - phi0[c]));
    }
    r.w_friction = x.w_friction;
    r.w_motor = x.w_motor;
    return r;
}

static const double kPhi0[3] = {0.04, -0.03, 0.05};  /* rad */
static const double kDphi0[3] = {0.12, -0.1, 0.15}; /* rad/s */
static const double kStep = 1e-3;                   /* s, RK4 step without friction */
static const double kStepFriction = 1e-4;           /* s: the tanh's slope makes it stiffer */

/* No gravity, torque or friction: K is conserved. */
static void test_free_motion_conserves_kinetic_energy(void **state) {
    (void)state;
    const double zero[3] = {0, 0, 0};
    for (size_t m = 0; m < N_MACHINES; ++m) {
        pm3r_ref_params p = load(kMachines[m]);
        memset(p.gravity, 0, sizeof p.gravity);
        const energy_run r = run_energy(&p, kPhi0, kDphi0, zero, 0, kStep);
        printf("  %-16s free motion: K0 %.4g J, travel %.3f rad, |K(t) - K0| / K0 <= %.1e\n",
               strrchr(kMachines[m], '/') + 1, r.k0, r.travel, r.drift / r.k0);
        assert_true(r.travel > 0.05); /* it did move */
        assert_true(r.drift <= 1e-9 * r.k0);
    }
}

/* Gravity, no torque or friction: K + U is conserved while both change. */
static void test_gravity_conserves_total_energy(void **state) {
    (void)state;
    const double zero[3] = {0, 0, 0};
    for (size_t m = 0; m < N_MACHINES; ++m) {
        const pm3r_ref_params p = load(kMachines[m]);
        const energy_run r = run_energy(&p, kPhi0, kDphi0, zero, 0, kStep);
        printf("  %-16s gravity: K0 %.4g J, K max %.4g J, U range %.4g J, travel %.3f rad, "
               "|E(t) - E0| / K max <= %.1e\n",
               strrchr(kMachines[m], '/') + 1, r.k0, r.k_max, r.u_range, r.travel, r.drift / r.k_max);
        assert_true(r.u_range > 0.1 * r.k0); /* gravity did work */
        assert_true(r.drift <= 1e-9 * r.k_max);
    }
}

/* Friction, gravity and held motor torques: E(t) - E(0) = W_friction + W_motor, the friction
 * having taken a good part of the energy. */
static void test_friction_work(void **state) {
    (void)state;
    for (size_t m = 0; m < N_MACHINES; ++m) {
        const pm3r_ref_params p = load(kMachines[m]);
        const double tau[3] = {0.02, -0.01, 0.015}; /* N*m */
        const energy_run r = run_energy(&p, kPhi0, kDphi0, tau, 1, kStepFriction);
        printf("  %-16s friction: K0 %.4g J, friction work %.4g J, motor work %.4g J, "
               "|E(t) - E0 - W| / |W_friction| <= %.1e\n",
               strrchr(kMachines[m], '/') + 1, r.k0, r.w_friction, r.w_motor, r.drift / fabs(r.w_friction));
        assert_true(r.w_friction < -0.1 * r.k0); /* friction dissipates, and much */
        assert_true(r.drift <= 1e-9 * fabs(r.w_friction));
    }
}

/* ---- friction and bad input to the forward dynamics ------------------------------------- */

/* The default machine's friction (0.04 N*m, 2e-4 N*m*s/rad, 0.5 rad/s) at hand-picked speeds:
 * tau_f = -(0.04 tanh(omega / 0.5) + 2e-4 omega). */
static void test_friction_torque(void **state) {
    (void)state;
    const pm3r_ref_params p = load(kMachines[0]);
    const double dtheta[3] = {0.0, 0.5, -100.0};
    double tf[3];
    assert_int_equal(pm3r_ref_friction(&p, dtheta, tf), 0);
    assert_true(tf[0] == 0.0);
    assert_true(fabs(tf[1] - -(0.04 * tanh(1.0) + 1e-4)) <= 1e-17);
    assert_true(fabs(tf[2] - (0.04 * tanh(200.0) + 0.02)) <= 1e-17);
    const double bad[3] = {0.0, nan(""), 0.0};
    assert_int_equal(pm3r_ref_friction(&p, bad, tf), PM3R_REF_ERR_NOT_FINITE);
    assert_int_equal(pm3r_ref_friction(NULL, dtheta, tf), PM3R_REF_ERR_ARG);
}

/* Refused with the code and a message, out untouched. */
static void assert_fd_refused(const pm3r_ref_params *p, int map, const pm3r_ref_fd_input *in, int code,
                              const char *why) {
    pm3r_ref_fd_output out, before;
    memset(&out, 0x5a, sizeof out);
    before = out;
    char err[256] = "";
    const int rc = pm3r_ref_forward_dynamics(p, map, in, &out, err, sizeof err);
    if (rc != code || strstr(err, why) == NULL) fail_msg("expected %d '%s', got %d '%s'", code, why, rc, err);
    assert_memory_equal(&out, &before, sizeof out);
}

static void test_forward_dynamics_refusals(void **state) {
    (void)state;
    const pm3r_ref_params p = load(kMachines[0]);
    pm3r_ref_fd_input in = {0};
    assert_fd_refused(&p, 9, &in, PM3R_REF_ERR_ARG, "map");
    in.friction = 2;
    assert_fd_refused(&p, PM3R_REF_MAP_EXACT, &in, PM3R_REF_ERR_ARG, "friction");
    in.friction = 0;
    in.tau[1] = HUGE_VAL;
    assert_fd_refused(&p, PM3R_REF_MAP_EXACT, &in, PM3R_REF_ERR_NOT_FINITE, "not finite");
    in.tau[1] = 0.0;
    in.phi[1] = 1.5707963267948966; /* pi/2: E singular */
    assert_fd_refused(&p, PM3R_REF_MAP_EXACT, &in, PM3R_REF_ERR_ARG, "pi/2");
    in.phi[1] = 0.0;
    /* chain 1's strut shorter than its joint's 0.05 m distance from the screw axis at home */
    pm3r_ref_params short_strut = p;
    short_strut.chain[0].strut_length = 0.04;
    assert_fd_refused(&short_strut, PM3R_REF_MAP_EXACT, &in, PM3R_REF_ERR_UNREACHABLE, "cannot be assembled");
    pm3r_ref_fd_output out;
    assert_int_equal(pm3r_ref_forward_dynamics(NULL, 0, &in, &out, NULL, 0), PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_ref_sizeof_fd_input(), sizeof(pm3r_ref_fd_input));
    assert_int_equal(pm3r_ref_sizeof_fd_output(), sizeof(pm3r_ref_fd_output));
}

/* Towards the direct singularity of pure yaw (test_ref_model: where d|s_xy|^2/dpsi = 0.0288 sin psi -
 * 0.012 cos psi = 0, psi = atan(5/12) = 0.3948 rad, dq/dpsi = 0 for all three) the forward dynamics
 * keeps its value (M alpha = Jtheta^T tau + f has no Jtheta^-1) but the torques lose authority:
 * cond(A) grows without bound, and the acceleration a fixed torque gives stays bounded. */
static void test_condition_towards_direct_singularity(void **state) {
    (void)state;
    const pm3r_ref_params p = load(kMachines[0]);
    double last = 0.0;
    for (int k = 0; k <= 6; ++k) {
        const double gap = 0.3 * pow(10.0, -k); /* rad from the singularity */
        pm3r_ref_fd_input in = {0};
        in.phi[2] = atan(5.0 / 12.0) - gap;
        in.tau[0] = 0.1;
        const pm3r_ref_fd_output o = forward(&p, PM3R_REF_MAP_EXACT, &in);
        assert_true(o.a_condition > last);
        assert_true(fabs(o.ddphi[0]) + fabs(o.ddphi[1]) + fabs(o.ddphi[2]) < 1e3);
        last = o.a_condition;
    }
    printf("  cond(A) at 3e-7 rad from the yaw singularity: %.3g\n", last);
    assert_true(last > 1e5);
}

/* ---- forward kinematics ---------------------------------------------------------------- */

/* FK of the inverse model's q at the states along every trajectory up to the first one the
 * guard refuses (as pm3r-ref simulate runs them) gives phi back to 1e-12 rad, each from the
 * previous state's answer (the first from home), as a plant or a drive tracks its orientation.
 * Past a direct singularity the same q belongs to another orientation too (pure yaw has the same
 * q on both sides of the one at 0.395 rad): Newton-Raphson finds the one near its start, so no
 * FK can follow a trajectory through it from q alone. The tolerance, 1e-15 m on q (some 70 ulp of
 * 0.1 m), bounds the error in phi by |(Jq E)^-1| 1e-15 m, which grows near a direct singularity. */
static void test_fk_after_ik(void **state) {
    (void)state;
    for (size_t m = 0; m < N_MACHINES; ++m) {
        const pm3r_ref_params p = load(kMachines[m]);
        for (int k = 0; k < pm3r_ref_trajectory_count(); ++k) {
            pm3r_ref_trajectory *t = NULL;
            if (pm3r_ref_trajectory_new(pm3r_ref_trajectory_name(k), &t, NULL, 0) != 0) fail_msg("trajectory");
            const double tmax = pm3r_ref_trajectory_duration(t);
            double worst = 0.0;
            int used = 0, most_iter = 0;
            double start[3] = {p.home[0], p.home[1], p.home[2]};
            for (int s = 0; s <= 200; ++s) {
                pm3r_ref_input in = {0};
                pm3r_ref_trajectory_sample(t, tmax * s / 200, in.phi, in.dphi, in.ddphi, in.dddphi);
                pm3r_ref_output o;
                if (pm3r_ref_evaluate(&p, PM3R_REF_MAP_EXACT, &in, &o, NULL, 0) != 0 || o.guard != 0) break;
                double phi[3];
                int iter = -1;
                char err[256];
                const int rc = pm3r_ref_forward_kinematics(&p, o.q, start, 1e-15, 50, phi, &iter, err, sizeof err);
                memcpy(start, phi, sizeof start);
                if (rc != 0) fail_msg("%s t = %g: %s", pm3r_ref_trajectory_name(k), tmax * s / 200, err);
                for (int c = 0; c < 3; ++c) worst = fmax(worst, fabs(phi[c] - in.phi[c]));
                most_iter = iter > most_iter ? iter : most_iter;
                ++used;
            }
            pm3r_ref_trajectory_free(t);
            printf("  %-16s %-22s %3d states, FK(IK(phi)) err %.1e rad, at most %d iterations\n",
                   strrchr(kMachines[m], '/') + 1, pm3r_ref_trajectory_name(k), used, worst, most_iter);
            assert_true(used >= 40);
            assert_true(worst <= 1e-12);
        }
    }
}

/* Refused with one of the codes, a message, and phi and iterations untouched. */
static int fk_refused(const pm3r_ref_params *p, const double q[3], const double start[3], int max_iter,
                      char *err, size_t err_len) {
    double phi[3] = {7, 7, 7};
    int iter = 77;
    err[0] = '\0';
    const int rc = pm3r_ref_forward_kinematics(p, q, start, 1e-14, max_iter, phi, &iter, err, err_len);
    assert_true(rc < 0);
    assert_true(phi[0] == 7 && phi[1] == 7 && phi[2] == 7 && iter == 77);
    assert_true(strlen(err) > 0);
    return rc;
}

static void test_fk_failures(void **state) {
    (void)state;
    const pm3r_ref_params p = load(kMachines[0]);
    char err[256];
    /* the answer as the start: no iteration needed */
    pm3r_ref_input in = {0};
    in.phi[0] = 0.1;
    in.phi[1] = -0.05;
    const pm3r_ref_output o = eval(&p, PM3R_REF_MAP_EXACT, &in);
    double phi[3];
    int iter = -1;
    assert_int_equal(pm3r_ref_forward_kinematics(&p, o.q, in.phi, 1e-14, 0, phi, &iter, err, sizeof err), 0);
    assert_int_equal(iter, 0);
    /* from far away with one iteration allowed */
    assert_int_equal(fk_refused(&p, o.q, p.home, 1, err, sizeof err), PM3R_REF_ERR_NO_CONVERGENCE);
    assert_non_null(strstr(err, "no convergence"));
    /* a q outside a stroke [0, 0.12] m */
    const double out_of_stroke[3] = {0.06, 0.125, 0.06};
    assert_int_equal(fk_refused(&p, out_of_stroke, p.home, 50, err, sizeof err), PM3R_REF_ERR_UNREACHABLE);
    assert_non_null(strstr(err, "stroke"));
    /* inside the strokes but no orientation has it: one slider 0.12 m above the others
     * (the struts are 0.25 m long, the joints 0.12 m from the centre) */
    const double unreachable[3] = {0.0, 0.12, 0.0};
    const int rc = fk_refused(&p, unreachable, p.home, 50, err, sizeof err);
    assert_true(rc == PM3R_REF_ERR_UNREACHABLE || rc == PM3R_REF_ERR_DIRECT_SINGULAR ||
                rc == PM3R_REF_ERR_NO_CONVERGENCE);
    /* near the direct singularity of pure yaw at 0.395 rad (test_ref_model): its q, all three
     * alike, where the guard's direct index is below its threshold */
    in = (pm3r_ref_input){0};
    in.phi[2] = 0.39;
    const pm3r_ref_output near = eval(&p, PM3R_REF_MAP_EXACT, &in);
    assert_true(near.direct_index < p.limits.direct_index_min);
    assert_int_equal(fk_refused(&p, near.q, p.home, 50, err, sizeof err), PM3R_REF_ERR_DIRECT_SINGULAR);
    assert_non_null(strstr(err, "direct singularity"));
    /* bad arguments */
    assert_int_equal(pm3r_ref_forward_kinematics(&p, o.q, p.home, 0.0, 50, phi, &iter, err, sizeof err),
                     PM3R_REF_ERR_ARG);
    assert_int_equal(pm3r_ref_forward_kinematics(&p, o.q, p.home, 1e-14, -1, phi, &iter, err, sizeof err),
                     PM3R_REF_ERR_ARG);
    const double nan_q[3] = {0.05, nan(""), 0.05};
    assert_int_equal(pm3r_ref_forward_kinematics(&p, nan_q, p.home, 1e-14, 50, phi, &iter, err, sizeof err),
                     PM3R_REF_ERR_NOT_FINITE);
    assert_int_equal(pm3r_ref_forward_kinematics(&p, o.q, p.home, 1e-14, 50, NULL, &iter, err, sizeof err),
                     PM3R_REF_ERR_ARG);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_inverse_of_forward),
        cmocka_unit_test(test_inverse_of_forward_with_friction_and_wrench),
        cmocka_unit_test(test_free_motion_conserves_kinetic_energy),
        cmocka_unit_test(test_gravity_conserves_total_energy),
        cmocka_unit_test(test_friction_work),
        cmocka_unit_test(test_friction_torque),
        cmocka_unit_test(test_forward_dynamics_refusals),
        cmocka_unit_test(test_condition_towards_direct_singularity),
        cmocka_unit_test(test_fk_after_ik),
        cmocka_unit_test(test_fk_failures),
    };
    return cmocka_run_group_tests_name("reference forward dynamics and kinematics", tests, NULL, NULL);
}
