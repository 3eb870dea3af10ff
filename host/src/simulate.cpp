// simulate.cpp: fixed-rate simulation along a trajectory, and energy by the trapezoid rule.
#include "simulate.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace pm3r {

std::string verdict_text(const pm3r_ref_params &p, const pm3r_ref_output &out, int verdict) {
    std::ostringstream s;
    switch (verdict) {
    case PM3R_REF_ERR_INPUT_LIMIT: s << "an input is beyond the configured limits"; break;
    case PM3R_REF_ERR_STROKE:
        s << "a slider is beyond its stroke (q = " << out.q[0] << ", " << out.q[1] << ", " << out.q[2] << " m)";
        break;
    case PM3R_REF_ERR_INVERSE_SINGULAR:
        s << "inverse index " << out.inverse_index << " below its threshold " << p.limits.inverse_index_min;
        break;
    case PM3R_REF_ERR_DIRECT_SINGULAR:
        s << "direct index " << out.direct_index << " below its threshold " << p.limits.direct_index_min;
        break;
    case PM3R_REF_ERR_NOT_FINITE: s << "an input is not finite"; break;
    default: s << "refused (" << verdict << ")";
    }
    return s.str();
}

Simulation simulate(const pm3r_ref_params &p, const Trajectory &traj, int map, double duration,
                    double rate, const pm3r_ref_input &wrench) {
    if (!(rate > 0.0) || !std::isfinite(rate)) throw PoseError(PM3R_REF_ERR_ARG, "rate must be positive");
    if (!(duration > 0.0) || !std::isfinite(duration)) throw PoseError(PM3R_REF_ERR_ARG, "duration must be positive");
    // A small allowance so that duration * rate = 2000.0000000001 still gives 2001 samples.
    const long n = static_cast<long>(std::floor(duration * rate + 1e-9)) + 1;
    Simulation sim;
    sim.rows.reserve(static_cast<size_t>(n));
    for (long k = 0; k < n; ++k) {
        Sample s;
        s.t = static_cast<double>(k) / rate;
        s.in = wrench;
        traj.at(s.t, s.in.phi, s.in.dphi, s.in.ddphi, s.in.dddphi);
        try {
            s.out = evaluate(p, map, s.in);
        } catch (const PoseError &e) {
            sim.stop = {true, s.t, e.code, e.what()};
            break;
        }
        if (s.out.guard != PM3R_REF_OK) {
            sim.stop = {true, s.t, s.out.guard, verdict_text(p, s.out, s.out.guard)};
            break;
        }
        sim.rows.push_back(s);
    }
    return sim;
}

pm3r_ref_energy energy(const std::vector<double> &t, const std::vector<double> &power,
                       const std::vector<double> &tau) {
    pm3r_ref_energy e{};
    const size_t n = t.size();
    for (int i = 0; i < 3; ++i) {
        double sq = 0.0;
        for (size_t k = 0; k < n; ++k) {
            const double pk = power[3 * k + i], tk = tau[3 * k + i];
            e.tau_peak[i] = std::max(e.tau_peak[i], std::fabs(tk));
            e.power_peak[i] = std::max(e.power_peak[i], std::fabs(pk));
            if (k == 0) continue;
            const double h = t[k] - t[k - 1];
            const double p0 = power[3 * (k - 1) + i], t0 = tau[3 * (k - 1) + i];
            e.work[i] += 0.5 * h * (p0 + pk);
            e.work_no_regen[i] += 0.5 * h * (std::max(p0, 0.0) + std::max(pk, 0.0));
            sq += 0.5 * h * (t0 * t0 + tk * tk);
        }
        const double span = n > 1 ? t[n - 1] - t[0] : 0.0;
        e.tau_rms[i] = span > 0.0 ? std::sqrt(sq / span) : std::fabs(n ? tau[i] : 0.0);
    }
    return e;
}

}  // namespace pm3r
