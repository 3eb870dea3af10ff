// plant.cpp: pm3r-plant's portable core (pm3r_plant.h): RK4 on the reference's forward dynamics,
// the torque limit, the encoders, the faults, the plant bus frames and the cycle bookkeeping.
#include "plant.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>

#include <Eigen/Dense>

#include "pm3r_plant_can.h"

namespace {

constexpr double kTwoPi = 6.283185307179586476925286766559;
constexpr uint64_t kNever = UINT64_MAX;

int fail(char *err, size_t err_len, int code, const std::string &what) {
    if (err != nullptr && err_len > 0) std::snprintf(err, err_len, "%s", what.c_str());
    return code;
}

std::string num(double v) {
    char b[64];
    std::snprintf(b, sizeof b, "%.9g", v);
    return b;
}

// The first cycle boundary at or after t_s (s); kNever for INFINITY. A relative allowance of
// 1e-9 cycles so that T = 0.3 s at a 100 us cycle is boundary 3000, not 3001.
int fault_cycle(double t_s, double cycle_s, uint64_t *out) {
    if (std::isinf(t_s) && t_s > 0.0) {
        *out = kNever;
        return 0;
    }
    if (!std::isfinite(t_s) || t_s < 0.0 || t_s / cycle_s > 1e15) return -1;
    *out = static_cast<uint64_t>(std::ceil(t_s / cycle_s - 1e-9));
    return 0;
}

// The forward dynamics of the free mechanism (no jam) at a state.
int free_fd(const pm3r_plant &p, const double phi[3], const double dphi[3], const double tau[3],
            int friction, pm3r_ref_fd_output *out, char *err, size_t err_len) {
    pm3r_ref_fd_input in{};
    for (int k = 0; k < 3; ++k) {
        in.phi[k] = phi[k];
        in.dphi[k] = dphi[k];
        in.tau[k] = tau[k];
    }
    in.friction = friction;
    return pm3r_ref_forward_dynamics(&p.params, PM3R_REF_MAP_EXACT, &in, out, err, err_len);
}

// Motor-angle rates of (phi, dphi, ddphi): dtheta and ddtheta from the reference's kinematics.
int motor_rates(const pm3r_plant &p, const double phi[3], const double dphi[3],
                const double ddphi[3], double dtheta[3], double ddtheta[3], char *err,
                size_t err_len) {
    pm3r_ref_input in{};
    for (int k = 0; k < 3; ++k) {
        in.phi[k] = phi[k];
        in.dphi[k] = dphi[k];
        in.ddphi[k] = ddphi[k];
    }
    pm3r_ref_output out{};
    const int rc = pm3r_ref_evaluate(&p.params, PM3R_REF_MAP_EXACT, &in, &out, err, err_len);
    if (rc != 0) return rc;
    for (int k = 0; k < 3; ++k) {
        if (dtheta != nullptr) dtheta[k] = out.dtheta[k];
        if (ddtheta != nullptr) ddtheta[k] = out.ddtheta[k];
    }
    return 0;
}

// The jammed shafts S and, for each, the response of ddphi to a unit torque on it, G (3 x |S|):
// the forward dynamics is affine in tau, so G's column j is ddphi(e_j) - ddphi(0) at the state
// (velocity and friction terms cancel in the difference). Also H = Jtheta_S G (|S| x |S|), the
// response of the jammed shafts' accelerations (Jtheta: dphi to dtheta, linear at fixed phi).
struct JamResponse {
    int n = 0;
    int idx[3] = {0, 0, 0};
    Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, 3> G;
    Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, 3> GA;  // the same for alpha (base frame)
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 3, 3> H;
};

int jam_response(const pm3r_plant &p, const double phi[3], const double dphi[3], JamResponse *r,
                 char *err, size_t err_len) {
    r->n = 0;
    for (int i = 0; i < 3; ++i)
        if (p.jammed[i]) r->idx[r->n++] = i;
    if (r->n == 0) return 0;
    const double zero[3] = {0, 0, 0};
    pm3r_ref_fd_output base{}, unit{};
    int rc = free_fd(p, phi, dphi, zero, 0, &base, err, err_len);
    if (rc != 0) return rc;
    r->G.resize(3, r->n);
    r->GA.resize(3, r->n);
    r->H.resize(r->n, r->n);
    for (int c = 0; c < r->n; ++c) {
        double e[3] = {0, 0, 0};
        e[r->idx[c]] = 1.0;
        rc = free_fd(p, phi, dphi, e, 0, &unit, err, err_len);
        if (rc != 0) return rc;
        double g[3], dth[3];
        for (int k = 0; k < 3; ++k) g[k] = unit.ddphi[k] - base.ddphi[k];
        // Jtheta g: the motor speeds of the "velocity" g, at the same phi.
        rc = motor_rates(p, phi, g, zero, dth, nullptr, err, err_len);
        if (rc != 0) return rc;
        for (int k = 0; k < 3; ++k) {
            r->G(k, c) = g[k];
            r->GA(k, c) = unit.alpha[k] - base.alpha[k];
        }
        for (int s = 0; s < r->n; ++s) r->H(s, c) = dth[r->idx[s]];
    }
    return 0;
}

// The multipliers c on the held shafts that cancel their rates `rate` (H c = -rate_S): impulses
// for speeds, reaction torques for accelerations.
using Held = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 3, 1>;
int held_multipliers(const JamResponse &r, const double rate[3], Held *c, char *err, size_t err_len) {
    Held rhs(r.n);
    for (int s = 0; s < r.n; ++s) rhs(s) = -rate[r.idx[s]];
    const auto lu = r.H.fullPivLu();
    if (!lu.isInvertible())
        return fail(err, err_len, PM3R_REF_ERR_DIRECT_SINGULAR, "jam: the held sliders' constraint is singular here");
    *c = lu.solve(rhs);
    return 0;
}

// The plastic impact of the jammed sliders at a state: the impulses on their shafts that bring
// their speeds to 0, and the velocity jump they give (dphi += G c, H c = -dtheta_S). Also run at
// every later boundary while jammed, where it only removes rounding drift.
int jam_impact(const pm3r_plant &p, const double phi[3], double dphi[3], char *err,
               size_t err_len) {
    JamResponse r;
    int rc = jam_response(p, phi, dphi, &r, err, err_len);
    if (rc != 0 || r.n == 0) return rc;
    const double zero[3] = {0, 0, 0};
    double dtheta[3];
    rc = motor_rates(p, phi, dphi, zero, dtheta, nullptr, err, err_len);
    if (rc != 0) return rc;
    Held c;
    rc = held_multipliers(r, dtheta, &c, err, err_len);
    if (rc != 0) return rc;
    const Eigen::Vector3d dv = r.G * c;
    for (int k = 0; k < 3; ++k) dphi[k] += dv[k];
    return 0;
}

// The RK4 state: phi, dphi and the work integrals of the applied and the friction torques.
struct Y {
    double phi[3], dphi[3], wt[3], wf[3];
};

struct Eval {
    pm3r_ref_fd_output fd;
    double reaction[3];
};

int deriv(const pm3r_plant &p, const Y &y, const double tau[3], Y *dy, Eval *ev, char *err,
          size_t err_len) {
    const int rc = pm3r_plant_accel(&p, y.phi, y.dphi, tau, &ev->fd, ev->reaction, err, err_len);
    if (rc != 0) return rc;
    for (int k = 0; k < 3; ++k) {
        dy->phi[k] = y.dphi[k];
        dy->dphi[k] = ev->fd.ddphi[k];
        dy->wt[k] = tau[k] * ev->fd.dtheta[k];              // W, applied torque on shaft k
        dy->wf[k] = ev->fd.tau_friction[k] * ev->fd.dtheta[k]; // W, friction on shaft k
    }
    return 0;
}

Y axpy(const Y &y, double h, const Y &d) {
    Y r;
    for (int k = 0; k < 3; ++k) {
        r.phi[k] = y.phi[k] + h * d.phi[k];
        r.dphi[k] = y.dphi[k] + h * d.dphi[k];
        r.wt[k] = y.wt[k] + h * d.wt[k];
        r.wf[k] = y.wf[k] + h * d.wf[k];
    }
    return r;
}

// Faults due at the current boundary: latch frozen encoders, stop newly jammed sliders, and
// re-project the held ones.
int apply_faults(pm3r_plant *p, char *err, size_t err_len) {
    for (int i = 0; i < 3; ++i)
        if (!p->jammed[i] && p->cycles >= p->jam_cycle[i]) p->jammed[i] = 1;
    int rc = jam_impact(*p, p->phi, p->dphi, err, err_len);
    if (rc != 0) return rc;
    int32_t count[3];
    bool latch = false;
    for (int i = 0; i < 3; ++i) latch = latch || (!p->frozen[i] && p->cycles >= p->frozen_cycle[i]);
    if (!latch) return 0;
    rc = pm3r_plant_encoder(p, count, err, err_len);
    if (rc != 0) return rc;
    for (int i = 0; i < 3; ++i) {
        if (!p->frozen[i] && p->cycles >= p->frozen_cycle[i]) {
            p->frozen[i] = 1;
            p->frozen_count[i] = count[i];
        }
    }
    return 0;
}

// A slider beyond its stroke has hit its end stop, which the plant does not model: the state is
// refused (at the start) or the run ends (later) with the slider, its travel and its stroke.
int stroke_check(const pm3r_plant &p, const double phi[3], char *err, size_t err_len) {
    pm3r_ref_input in{};
    for (int k = 0; k < 3; ++k) in.phi[k] = phi[k];
    pm3r_ref_output out{};
    const int rc = pm3r_ref_evaluate(&p.params, PM3R_REF_MAP_EXACT, &in, &out, err, err_len);
    if (rc != 0) return rc;
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.params.chain[i];
        if (out.q[i] < ch.stroke_min || out.q[i] > ch.stroke_max)
            return fail(err, err_len, PM3R_REF_ERR_STROKE,
                        "slider " + std::to_string(i + 1) + " at q = " + num(out.q[i]) + " m, beyond its stroke [" +
                            num(ch.stroke_min) + ", " + num(ch.stroke_max) + "] m (an end stop the plant does not model)");
    }
    return 0;
}

int pack_check(int n) { return n < 0 ? -1 : n; }

}  // namespace

extern "C" {

void pm3r_plant_config_default(const pm3r_ref_params *params, pm3r_plant_config *out) {
    *out = pm3r_plant_config{};
    out->cycle_s = 100e-6;
    out->substeps = 4;
    out->encoder_cpr = 1L << 20;
    out->friction = 1;
    for (int i = 0; i < 3; ++i) {
        out->torque_limit[i] = params->chain[i].torque_peak;
        out->phi0[i] = params->home[i];
        out->dphi0[i] = 0.0;
        out->frozen_at[i] = INFINITY;
        out->jam_at[i] = INFINITY;
    }
}

int pm3r_plant_init(pm3r_plant *plant, const pm3r_ref_params *params,
                    const pm3r_plant_config *config, char *err, size_t err_len) {
    if (plant == nullptr || params == nullptr || config == nullptr)
        return fail(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    const pm3r_plant_config &c = *config;
    if (!(c.cycle_s >= PM3R_PLANT_CYCLE_MIN_S * (1 - 1e-12) && c.cycle_s <= PM3R_PLANT_CYCLE_MAX_S * (1 + 1e-12)))
        return fail(err, err_len, PM3R_REF_ERR_ARG, "cycle " + num(c.cycle_s) + " s: outside 1e-05..0.1 s");
    if (c.substeps < 1 || c.substeps > PM3R_PLANT_SUBSTEPS_MAX)
        return fail(err, err_len, PM3R_REF_ERR_ARG, "substeps " + std::to_string(c.substeps) + ": outside 1..1000");
    if (c.encoder_cpr < PM3R_PLANT_CPR_MIN || c.encoder_cpr > PM3R_PLANT_CPR_MAX)
        return fail(err, err_len, PM3R_REF_ERR_ARG,
                    "encoder " + std::to_string(c.encoder_cpr) + " counts/rev: outside 2..1073741824");
    pm3r_plant p{};
    p.params = *params;
    p.config = c;
    for (int i = 0; i < 3; ++i) {
        const std::string motor = "motor " + std::to_string(i + 1);
        if (!(c.torque_limit[i] > 0.0 && c.torque_limit[i] <= PM3R_PLANT_TORQUE_LIMIT_MAX))
            return fail(err, err_len, PM3R_REF_ERR_ARG,
                        motor + ": torque limit " + num(c.torque_limit[i]) + " N*m: outside (0, 128]");
        if (fault_cycle(c.frozen_at[i], c.cycle_s, &p.frozen_cycle[i]) != 0 ||
            fault_cycle(c.jam_at[i], c.cycle_s, &p.jam_cycle[i]) != 0)
            return fail(err, err_len, PM3R_REF_ERR_ARG, motor + ": a fault time must be >= 0 s");
        if (!std::isfinite(c.phi0[i]) || !std::isfinite(c.dphi0[i]))
            return fail(err, err_len, PM3R_REF_ERR_NOT_FINITE, "start state: not finite");
        // Every count of the stroke must fit the 32-bit count (theta = 2 pi q / lead).
        const pm3r_ref_chain &ch = params->chain[i];
        const double reach = std::max(std::fabs(ch.stroke_min), std::fabs(ch.stroke_max)) / ch.lead *
                             static_cast<double>(c.encoder_cpr);
        if (!(reach < 2147483647.0))
            return fail(err, err_len, PM3R_REF_ERR_ARG,
                        "encoder: chain " + std::to_string(i + 1) + "'s stroke reaches " +
                            num(std::max(std::fabs(ch.stroke_min), std::fabs(ch.stroke_max)) / ch.lead) +
                            " revolutions from q = 0, beyond the 32-bit count at " +
                            std::to_string(c.encoder_cpr) + " counts/rev");
        p.phi[i] = c.phi0[i];
        p.dphi[i] = c.dphi0[i];
    }
    // The start state must have a forward dynamics.
    pm3r_ref_fd_output out{};
    char why[256] = "";
    const double zero[3] = {0, 0, 0};
    int rc = free_fd(p, p.phi, p.dphi, zero, c.friction, &out, why, sizeof why);
    if (rc == 0) rc = stroke_check(p, p.phi, why, sizeof why);
    if (rc != 0) return fail(err, err_len, rc, std::string("start state: ") + why);
    rc = apply_faults(&p, why, sizeof why);
    if (rc != 0) return fail(err, err_len, rc, std::string("start state: ") + why);
    *plant = p;
    return 0;
}

int pm3r_plant_accel(const pm3r_plant *plant, const double phi[3], const double dphi[3],
                     const double tau[3], pm3r_ref_fd_output *out, double tau_reaction[3],
                     char *err, size_t err_len) {
    if (plant == nullptr || phi == nullptr || dphi == nullptr || tau == nullptr || out == nullptr)
        return fail(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    pm3r_ref_fd_output fd{};
    int rc = free_fd(*plant, phi, dphi, tau, plant->config.friction, &fd, err, err_len);
    if (rc != 0) return rc;
    double reaction[3] = {0, 0, 0};
    JamResponse r;
    rc = jam_response(*plant, phi, dphi, &r, err, err_len);
    if (rc != 0) return rc;
    if (r.n > 0) {
        // The reactions lambda on the held shafts keep their accelerations at 0:
        // ddtheta_S(free) + H lambda = 0, then ddphi += G lambda.
        double ddtheta[3];
        rc = motor_rates(*plant, phi, dphi, fd.ddphi, nullptr, ddtheta, err, err_len);
        if (rc != 0) return rc;
        Held lambda;
        rc = held_multipliers(r, ddtheta, &lambda, err, err_len);
        if (rc != 0) return rc;
        const Eigen::Vector3d dv = r.G * lambda;
        for (int k = 0; k < 3; ++k) fd.ddphi[k] += dv[k];
        for (int s = 0; s < r.n; ++s) reaction[r.idx[s]] = lambda(s);
        const Eigen::Vector3d da = r.GA * lambda;
        for (int k = 0; k < 3; ++k) fd.alpha[k] += da[k];
    }
    *out = fd;
    if (tau_reaction != nullptr)
        for (int k = 0; k < 3; ++k) tau_reaction[k] = reaction[k];
    return 0;
}

int pm3r_plant_step(pm3r_plant *plant, const double tau[3], pm3r_plant_row *row, char *err,
                    size_t err_len) {
    if (plant == nullptr || tau == nullptr) return fail(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    for (int k = 0; k < 3; ++k)
        if (!std::isfinite(tau[k])) return fail(err, err_len, PM3R_REF_ERR_NOT_FINITE, "torque not finite");
    pm3r_plant p = *plant;
    const double h = p.config.cycle_s / p.config.substeps;
    Y y;
    for (int k = 0; k < 3; ++k) {
        y.phi[k] = p.phi[k];
        y.dphi[k] = p.dphi[k];
        y.wt[k] = p.work_tau[k];
        y.wf[k] = p.work_friction[k];
    }
    char why[256] = "";
    for (int s = 0; s < p.config.substeps; ++s) {
        Y k1, k2, k3, k4;
        Eval e1, e;
        int rc = deriv(p, y, tau, &k1, &e1, why, sizeof why);
        if (rc == 0) rc = deriv(p, axpy(y, 0.5 * h, k1), tau, &k2, &e, why, sizeof why);
        if (rc == 0) rc = deriv(p, axpy(y, 0.5 * h, k2), tau, &k3, &e, why, sizeof why);
        if (rc == 0) rc = deriv(p, axpy(y, h, k3), tau, &k4, &e, why, sizeof why);
        if (rc != 0) {
            const double ts = p.t + s * h;
            return fail(err, err_len, rc, "t = " + num(ts) + " s: " + why);
        }
        if (s == 0 && row != nullptr) {
            pm3r_plant_row r{};
            r.t = p.t;
            for (int k = 0; k < 3; ++k) {
                r.phi[k] = p.phi[k];
                r.dphi[k] = p.dphi[k];
                r.ddphi[k] = e1.fd.ddphi[k];
                r.theta[k] = e1.fd.theta[k];
                r.omega[k] = e1.fd.dtheta[k];
                r.tau[k] = tau[k];
                r.tau_friction[k] = e1.fd.tau_friction[k];
                r.tau_reaction[k] = e1.reaction[k];
            }
            r.kinetic_energy = e1.fd.kinetic_energy;
            r.potential_energy = e1.fd.potential_energy;
            *row = r;
        }
        for (int k = 0; k < 3; ++k) {
            y.phi[k] += h / 6.0 * (k1.phi[k] + 2.0 * k2.phi[k] + 2.0 * k3.phi[k] + k4.phi[k]);
            y.dphi[k] += h / 6.0 * (k1.dphi[k] + 2.0 * k2.dphi[k] + 2.0 * k3.dphi[k] + k4.dphi[k]);
            y.wt[k] += h / 6.0 * (k1.wt[k] + 2.0 * k2.wt[k] + 2.0 * k3.wt[k] + k4.wt[k]);
            y.wf[k] += h / 6.0 * (k1.wf[k] + 2.0 * k2.wf[k] + 2.0 * k3.wf[k] + k4.wf[k]);
        }
    }
    for (int k = 0; k < 3; ++k) {
        p.phi[k] = y.phi[k];
        p.dphi[k] = y.dphi[k];
        p.work_tau[k] = y.wt[k];
        p.work_friction[k] = y.wf[k];
    }
    p.cycles += 1;
    p.t = static_cast<double>(p.cycles) * p.config.cycle_s;
    int rc = stroke_check(p, p.phi, why, sizeof why);
    if (rc == 0) rc = apply_faults(&p, why, sizeof why);
    if (rc != 0) return fail(err, err_len, rc, "t = " + num(p.t) + " s: " + why);
    *plant = p;
    return 0;
}

double pm3r_plant_limit(const pm3r_plant *plant, int node, double tau_cmd, int active, int *limited) {
    if (limited != nullptr) *limited = 0;
    if (plant == nullptr || node < 1 || node > 3 || !active || !std::isfinite(tau_cmd)) return 0.0;
    const double lim = plant->config.torque_limit[node - 1];
    if (tau_cmd > lim || tau_cmd < -lim) {
        if (limited != nullptr) *limited = 1;
        return tau_cmd > 0.0 ? lim : -lim;
    }
    return tau_cmd;
}

int pm3r_plant_quantise(double theta, long cpr, int32_t *count) {
    if (count == nullptr || cpr < PM3R_PLANT_CPR_MIN || cpr > PM3R_PLANT_CPR_MAX) return PM3R_REF_ERR_ARG;
    const double x = theta / kTwoPi * static_cast<double>(cpr);
    if (!std::isfinite(x)) return PM3R_REF_ERR_INPUT_LIMIT;
    const double r = std::round(x);  // halves away from zero
    if (r > 2147483647.0 || r < -2147483648.0) return PM3R_REF_ERR_INPUT_LIMIT;
    *count = static_cast<int32_t>(r);
    return 0;
}

int pm3r_plant_encoder(const pm3r_plant *plant, int32_t count[3], char *err, size_t err_len) {
    if (plant == nullptr || count == nullptr) return fail(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    double theta[3];
    pm3r_ref_input in{};
    for (int k = 0; k < 3; ++k) in.phi[k] = plant->phi[k];
    pm3r_ref_output out{};
    const int rc = pm3r_ref_evaluate(&plant->params, PM3R_REF_MAP_EXACT, &in, &out, err, err_len);
    if (rc != 0) return rc;
    for (int k = 0; k < 3; ++k) theta[k] = out.theta[k];
    int32_t c[3];
    for (int k = 0; k < 3; ++k) {
        if (plant->frozen[k]) {
            c[k] = plant->frozen_count[k];
            continue;
        }
        if (pm3r_plant_quantise(theta[k], plant->config.encoder_cpr, &c[k]) != 0)
            return fail(err, err_len, PM3R_REF_ERR_INPUT_LIMIT,
                        "encoder " + std::to_string(k + 1) + ": theta = " + num(theta[k]) +
                            " rad is beyond the 32-bit count");
    }
    for (int k = 0; k < 3; ++k) count[k] = c[k];
    return 0;
}

const char *pm3r_plant_refusal_name(int reason) {
    static const char *names[PM3R_PLANT_REFUSALS] = {"id", "length", "value", "cycle", "duplicate"};
    return reason >= 0 && reason < PM3R_PLANT_REFUSALS ? names[reason] : "unknown";
}

int pm3r_plant_frame_parse(const pm3r_plant_frame *frame, pm3r_plant_msg *msg, int *reason) {
    int why = PM3R_PLANT_REFUSED_ID;
    if (reason == nullptr) reason = &why;
    if (frame == nullptr || msg == nullptr) {
        *reason = PM3R_PLANT_REFUSED_ID;
        return -1;
    }
    *msg = pm3r_plant_msg{};
    const uint8_t bad = PM3R_PLANT_FRAME_EXT | PM3R_PLANT_FRAME_RTR | PM3R_PLANT_FRAME_ERR;
    if ((frame->flags & bad) != 0u) {
        *reason = PM3R_PLANT_REFUSED_ID;
        return -1;
    }
    const uint32_t id = frame->id;
    if (id > PM3R_PLANT_ID_TORQUE_BASE && id <= PM3R_PLANT_ID_TORQUE_BASE + 3u) {
        if (frame->len != PM3R_PLANT_LEN_TORQUE) {
            *reason = PM3R_PLANT_REFUSED_LENGTH;
            return -1;
        }
        // Every node's torque has node 1's layout (the generator checks it).
        pm3r_plant_can_plant_torque_1_t v;
        if (pm3r_plant_can_plant_torque_1_unpack(&v, frame->data, frame->len) != 0) {
            *reason = PM3R_PLANT_REFUSED_LENGTH;
            return -1;
        }
        msg->kind = PM3R_PLANT_MSG_TORQUE;
        msg->node = static_cast<int>(id - PM3R_PLANT_ID_TORQUE_BASE);
        msg->cycle = v.cycle;
        msg->tau = pm3r_plant_can_plant_torque_1_tau_decode(v.tau);
        msg->active = v.active != 0;
        msg->hold = v.hold != 0;
        return PM3R_PLANT_MSG_TORQUE;
    }
    if (id == PM3R_PLANT_ID_QUERY) {
        if (frame->len != PM3R_PLANT_LEN_QUERY) {
            *reason = PM3R_PLANT_REFUSED_LENGTH;
            return -1;
        }
        pm3r_plant_can_plant_query_t v;
        if (pm3r_plant_can_plant_query_unpack(&v, frame->data, frame->len) != 0 || v.node < 1 || v.node > 3) {
            *reason = PM3R_PLANT_REFUSED_VALUE;
            return -1;
        }
        msg->kind = PM3R_PLANT_MSG_QUERY;
        msg->node = v.node;
        return PM3R_PLANT_MSG_QUERY;
    }
    *reason = PM3R_PLANT_REFUSED_ID;
    return -1;
}

void pm3r_plant_encoder_frame(uint32_t cycle, const int32_t count[3], uint32_t time_us,
                              pm3r_plant_frame *out) {
    *out = pm3r_plant_frame{};
    pm3r_plant_can_plant_encoder_t v{};
    v.cycle = cycle;
    v.count_1 = count[0];
    v.count_2 = count[1];
    v.count_3 = count[2];
    v.time_us = time_us;
    out->id = PM3R_PLANT_ID_ENCODER;
    out->flags = PM3R_PLANT_FRAME_FD;
    out->len = static_cast<uint8_t>(pack_check(pm3r_plant_can_plant_encoder_pack(out->data, &v, sizeof out->data)));
}

int pm3r_plant_torque_frame(int node, uint32_t cycle, double tau, int active, int hold,
                            pm3r_plant_frame *out) {
    // The range first: encoding a torque that rounds past the frame's int32_t (128 N*m in 2^31
    // steps, so from 128 N*m less half a step up) would convert a double beyond int32_t, which is
    // undefined behaviour.
    const double half_step = 0.5 * PM3R_PLANT_TORQUE_LIMIT_MAX / 2147483648.0;  // N*m
    if (out == nullptr || node < 1 || node > 3 ||
        !(tau >= -PM3R_PLANT_TORQUE_LIMIT_MAX && tau < PM3R_PLANT_TORQUE_LIMIT_MAX - half_step) ||
        !pm3r_plant_can_plant_torque_1_tau_is_in_range(pm3r_plant_can_plant_torque_1_tau_encode(tau)))
        return PM3R_REF_ERR_ARG;
    *out = pm3r_plant_frame{};
    pm3r_plant_can_plant_torque_1_t v{};
    v.cycle = cycle;
    v.tau = pm3r_plant_can_plant_torque_1_tau_encode(tau);
    v.active = active ? 1u : 0u;
    v.hold = hold ? 1u : 0u;
    out->id = PM3R_PLANT_ID_TORQUE_BASE + static_cast<uint32_t>(node);
    out->flags = PM3R_PLANT_FRAME_FD;
    out->len = static_cast<uint8_t>(pack_check(pm3r_plant_can_plant_torque_1_pack(out->data, &v, sizeof out->data)));
    return 0;
}

void pm3r_plant_query_frame(int node, pm3r_plant_frame *out) {
    *out = pm3r_plant_frame{};
    pm3r_plant_can_plant_query_t v{};
    v.node = static_cast<uint8_t>(node);
    out->id = PM3R_PLANT_ID_QUERY;
    out->flags = PM3R_PLANT_FRAME_FD;
    out->len = static_cast<uint8_t>(pack_check(pm3r_plant_can_plant_query_pack(out->data, &v, sizeof out->data)));
}

int pm3r_plant_encoder_parse(const pm3r_plant_frame *frame, uint32_t *cycle, int32_t count[3],
                             uint32_t *time_us) {
    if (frame == nullptr || frame->id != PM3R_PLANT_ID_ENCODER || frame->len != PM3R_PLANT_LEN_ENCODER)
        return -1;
    pm3r_plant_can_plant_encoder_t v;
    if (pm3r_plant_can_plant_encoder_unpack(&v, frame->data, frame->len) != 0) return -1;
    if (cycle != nullptr) *cycle = v.cycle;
    if (count != nullptr) {
        count[0] = v.count_1;
        count[1] = v.count_2;
        count[2] = v.count_3;
    }
    if (time_us != nullptr) *time_us = v.time_us;
    return 0;
}

void pm3r_plant_lockstep_start(pm3r_plant_lockstep *ls, uint32_t cycle) {
    *ls = pm3r_plant_lockstep{};
    ls->cycle = cycle;
}

int pm3r_plant_lockstep_offer(pm3r_plant_lockstep *ls, const pm3r_plant_msg *msg, int *reason) {
    int why = 0;
    if (reason == nullptr) reason = &why;
    if (ls == nullptr || msg == nullptr || msg->kind != PM3R_PLANT_MSG_TORQUE || msg->node < 1 || msg->node > 3) {
        *reason = PM3R_PLANT_REFUSED_ID;
        return -1;
    }
    if (msg->cycle != ls->cycle) {
        *reason = PM3R_PLANT_REFUSED_CYCLE;
        return -1;
    }
    const int i = msg->node - 1;
    if (ls->have[i]) {
        *reason = PM3R_PLANT_REFUSED_DUPLICATE;
        return -1;
    }
    ls->have[i] = 1;
    ls->tau[i] = msg->tau;
    ls->active[i] = msg->active;
    ls->hold[i] = msg->hold;
    return 0;
}

int pm3r_plant_lockstep_ready(const pm3r_plant_lockstep *ls) {
    return ls != nullptr && ls->have[0] && ls->have[1] && ls->have[2];
}

int pm3r_plant_lockstep_missing(const pm3r_plant_lockstep *ls, int missing[3]) {
    int n = 0;
    for (int i = 0; i < 3; ++i) {
        const int m = ls->have[i] ? 0 : 1;
        if (missing != nullptr) missing[i] = m;
        n += m;
    }
    return n;
}

void pm3r_plant_realtime_start(pm3r_plant_realtime *rt) { *rt = pm3r_plant_realtime{}; }

int pm3r_plant_realtime_offer(pm3r_plant_realtime *rt, const pm3r_plant_msg *msg, uint32_t cycle,
                              int *reason) {
    int why = 0;
    if (reason == nullptr) reason = &why;
    if (rt == nullptr || msg == nullptr || msg->kind != PM3R_PLANT_MSG_TORQUE || msg->node < 1 || msg->node > 3) {
        *reason = PM3R_PLANT_REFUSED_ID;
        return -1;
    }
    const int i = msg->node - 1;
    // Cycle differences modulo 2^32: ahead of the plant is from the future.
    if (static_cast<int32_t>(msg->cycle - cycle) > 0) {
        *reason = PM3R_PLANT_REFUSED_CYCLE;
        return -1;
    }
    if (rt->seen[i]) {
        const int32_t d = static_cast<int32_t>(msg->cycle - rt->last_cycle[i]);
        if (d == 0) {
            *reason = PM3R_PLANT_REFUSED_DUPLICATE;
            return -1;
        }
        if (d < 0) {
            *reason = PM3R_PLANT_REFUSED_CYCLE;
            return -1;
        }
    }
    rt->seen[i] = 1;
    rt->fresh[i] = 1;
    rt->last_cycle[i] = msg->cycle;
    rt->tau[i] = msg->tau;
    rt->active[i] = msg->active;
    rt->hold[i] = msg->hold;
    return 0;
}

int pm3r_plant_realtime_take(pm3r_plant_realtime *rt, int missing[3]) {
    int n = 0;
    for (int i = 0; i < 3; ++i) {
        const int m = rt->fresh[i] ? 0 : 1;
        if (missing != nullptr) missing[i] = m;
        n += m;
        rt->fresh[i] = 0;
    }
    return n;
}

}  // extern "C"
