// excitation.cpp: a finite Fourier series per axis (Swevers, Ganseman, Tukel, De Schutter and
// Van Brussel, "Optimal robot excitation and identification", IEEE T-RA 13(5), 1997), its
// coefficients chosen by Nelder-Mead to minimise the condition number of the stacked base
// regressor, within the machine's limits, strokes, guard thresholds and motor peak torques.
// GCC 12's false "may be used uninitialized" inside Eigen 3.4's dynamic-size products, as in
// regressor.cpp.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "excitation.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace pm3r {
namespace {

// Margins the design keeps from each limit, so that the trajectory between the design samples
// and after the final check's rescaling stays inside: 90% of phi/dphi/ddphi/dddphi_max, 80% of
// the motors' peak torque (the plant clamps there, and a clamped torque is not the model's),
// 5% of each stroke at either end, 1.1 times each guard index threshold.
constexpr double kLimitMargin = 0.9, kTorqueMargin = 0.8, kStrokeMargin = 0.05, kIndexMargin = 1.1;
constexpr int kDesignSamples = 100;  // per period, for the objective
constexpr double kCheckRate = 1000.0; // Hz, the final check with the reference's evaluate

// An orthonormal basis of the null space of c (rows: constraints on one axis's coefficients).
Matrix null_basis(const Matrix &c) {
    const Eigen::JacobiSVD<Matrix> svd(c, Eigen::ComputeFullV);
    const Eigen::Index rank = c.rows();
    return svd.matrixV().rightCols(c.cols() - rank);
}

class Design {
public:
    Design(const pm3r_ref_params &p, const ExcitationOptions &o)
        : p_(p), o_(o), base_(base_set(p)), pn_(ident_vector(p)) {
        const int L = o.harmonics;
        Matrix ca(2, L), cb(1, L);
        for (int l = 0; l < L; ++l) {
            const double w = kTwoPi * (l + 1) / o.period;
            ca(0, l) = 1.0;
            ca(1, l) = w * w / (kTwoPi * kTwoPi);  // scaled to order 1; the null space is the same
            cb(0, l) = w / kTwoPi;
        }
        na_ = null_basis(ca);
        nb_ = null_basis(cb);
    }
    int dimension() const { return static_cast<int>(3 * (na_.cols() + nb_.cols())); }

    std::unique_ptr<FourierTrajectory> trajectory(const Vector &x) const {
        const int L = o_.harmonics;
        std::vector<double> a(3 * static_cast<size_t>(L)), b(a.size());
        Eigen::Index at = 0;
        for (int k = 0; k < 3; ++k) {
            const Vector ak = na_ * x.segment(at, na_.cols());
            at += na_.cols();
            const Vector bk = nb_ * x.segment(at, nb_.cols());
            at += nb_.cols();
            for (int l = 0; l < L; ++l) {
                a[static_cast<size_t>(k * L + l)] = ak[l];
                b[static_cast<size_t>(k * L + l)] = bk[l];
            }
        }
        return std::make_unique<FourierTrajectory>(p_.home, o_.period, a, b);
    }

    // How far the design samples of x are beyond the margins (0: inside all of them).
    double violation(const Trajectory &traj, Matrix *stack) const {
        const pm3r_ref_limits &lim = p_.limits;
        const double over[4] = {lim.phi_max, lim.dphi_max, lim.ddphi_max, lim.dddphi_max};
        const int r = static_cast<int>(base_.column.size());
        if (stack != nullptr) stack->resize(3 * kDesignSamples, r);
        double v = 0.0;
        for (int s = 0; s < kDesignSamples; ++s) {
            double d[4][3] = {};
            traj.sample(o_.period * s / kDesignSamples, d);
            for (int n = 0; n < 4; ++n)
                for (int k = 0; k < 3; ++k) v += std::max(0.0, std::fabs(d[n][k]) / (kLimitMargin * over[n]) - 1.0);
            Regressor y;
            try {
                const double zero[3] = {0.0, 0.0, 0.0};
                const Pose pose = pose_at(p_, attitude(d[0], zero, zero, zero, PM3R_REF_MAP_EXACT).R);
                for (int i = 0; i < 3; ++i) {
                    const pm3r_ref_chain &ch = p_.chain[i];
                    const double span = ch.stroke_max - ch.stroke_min;
                    const double lo = ch.stroke_min + kStrokeMargin * span, hi = ch.stroke_max - kStrokeMargin * span;
                    v += std::max(0.0, lo - pose.q[i]) / span + std::max(0.0, pose.q[i] - hi) / span;
                }
                v += std::max(0.0, kIndexMargin * lim.inverse_index_min - pose.inverse_index);
                v += std::max(0.0, kIndexMargin * lim.direct_index_min - pose.direct_index);
                y = regressor(p_, d[0], d[1], d[2]);
            } catch (const PoseError &) {
                v += 10.0;  // no value there: far outside
                continue;
            }
            const Vec3 tau = y * pn_;
            for (int i = 0; i < 3; ++i)
                v += std::max(0.0, std::fabs(tau[i]) / (kTorqueMargin * p_.chain[i].torque_peak) - 1.0);
            if (stack != nullptr)
                for (int k = 0; k < r; ++k) stack->block(3 * s, k, 3, 1) = y.col(base_.column[static_cast<size_t>(k)]);
        }
        return v;
    }

    // The objective: the condition number inside the margins, a penalty growing with the
    // violation outside (always above any condition number worth having).
    double objective(const Vector &x) {
        ++evaluations_;
        const auto traj = trajectory(x);
        Matrix stack;
        const double v = violation(*traj, &stack);
        if (v > 0.0) return 1e9 * (1.0 + v);
        const double c = column_condition(stack);
        return std::isfinite(c) ? c : 1e9;
    }

    const BaseSet &base() const { return base_; }
    int evaluations() const { return evaluations_; }

private:
    const pm3r_ref_params &p_;
    ExcitationOptions o_;
    BaseSet base_;
    IdentVector pn_;
    Matrix na_, nb_;
    int evaluations_ = 0;
};

// Nelder-Mead (standard coefficients 1, 2, 1/2, 1/2) from x0 with initial steps `step`, within
// `budget` evaluations; restarts around the best point while the budget lasts.
Vector nelder_mead(Design &d, Vector x0, double step, int budget) {
    const Eigen::Index n = x0.size();
    Vector best = x0;
    double fbest = d.objective(best);
    while (d.evaluations() < budget) {
        std::vector<Vector> pts(static_cast<size_t>(n + 1), best);
        std::vector<double> f(static_cast<size_t>(n + 1), fbest);
        for (Eigen::Index k = 0; k < n; ++k) {
            pts[static_cast<size_t>(k + 1)][k] += step;
            f[static_cast<size_t>(k + 1)] = d.objective(pts[static_cast<size_t>(k + 1)]);
        }
        const double start = fbest;
        while (d.evaluations() < budget) {
            std::vector<size_t> idx(pts.size());
            for (size_t k = 0; k < idx.size(); ++k) idx[k] = k;
            std::sort(idx.begin(), idx.end(), [&](size_t i, size_t j) { return f[i] < f[j]; });
            const size_t lo = idx.front(), hi = idx.back(), second = idx[idx.size() - 2];
            if (f[hi] - f[lo] <= 1e-6 * f[lo]) break;  // collapsed
            Vector centre = Vector::Zero(n);
            for (size_t k = 0; k < pts.size(); ++k)
                if (k != hi) centre += pts[k];
            centre /= static_cast<double>(n);
            const Vector xr = centre + (centre - pts[hi]);
            const double fr = d.objective(xr);
            if (fr < f[lo]) {
                const Vector xe = centre + 2.0 * (centre - pts[hi]);
                const double fe = d.objective(xe);
                if (fe < fr) { pts[hi] = xe; f[hi] = fe; } else { pts[hi] = xr; f[hi] = fr; }
            } else if (fr < f[second]) {
                pts[hi] = xr;
                f[hi] = fr;
            } else {
                const Vector xc = fr < f[hi] ? Vector(centre + 0.5 * (xr - centre)) : Vector(centre + 0.5 * (pts[hi] - centre));
                const double fc = d.objective(xc);
                if (fc < std::min(fr, f[hi])) {
                    pts[hi] = xc;
                    f[hi] = fc;
                } else {
                    for (size_t k = 0; k < pts.size(); ++k) {
                        if (k == lo) continue;
                        pts[k] = pts[lo] + 0.5 * (pts[k] - pts[lo]);
                        f[k] = d.objective(pts[k]);
                    }
                }
            }
        }
        for (size_t k = 0; k < pts.size(); ++k)
            if (f[k] < fbest) { fbest = f[k]; best = pts[k]; }
        if (fbest > start * (1.0 - 1e-4)) step *= 0.5;  // a restart that gained nothing: look closer
        if (step < 1e-6) break;
    }
    return best;
}

}  // namespace

FourierTrajectory::FourierTrajectory(const double home[3], double period, const std::vector<double> &a,
                                     const std::vector<double> &b)
    : period_(period), harmonics_(static_cast<int>(a.size() / 3)), a_(a), b_(b) {
    for (int k = 0; k < 3; ++k) {
        home_[k] = home[k];
        c_[k] = 0.0;
        for (int l = 0; l < harmonics_; ++l)
            c_[k] += b_[static_cast<size_t>(k * harmonics_ + l)] / (kTwoPi * (l + 1) / period_);
    }
}

void FourierTrajectory::sample(double t, double d[4][3]) const {
    for (int k = 0; k < 3; ++k) d[0][k] += home_[k];
    if (!(t > 0.0 && t < period_)) return;  // at home, at rest
    for (int k = 0; k < 3; ++k) {
        d[0][k] += c_[k];
        for (int l = 0; l < harmonics_; ++l) {
            const double w = kTwoPi * (l + 1) / period_;
            const double a = a_[static_cast<size_t>(k * harmonics_ + l)], b = b_[static_cast<size_t>(k * harmonics_ + l)];
            const double s = std::sin(w * t), c = std::cos(w * t);
            d[0][k] += (a * s - b * c) / w;
            d[1][k] += a * c + b * s;
            d[2][k] += w * (-a * s + b * c);
            d[3][k] += w * w * (-a * c - b * s);
        }
    }
}

double excitation_condition(const pm3r_ref_params &p, const BaseSet &base, const Trajectory &traj, int n) {
    const int r = static_cast<int>(base.column.size());
    Matrix stack(3 * (n + 1), r);
    for (int s = 0; s <= n; ++s) {
        double phi[3], dphi[3], ddphi[3], dddphi[3];
        traj.at(traj.duration() * s / n, phi, dphi, ddphi, dddphi);
        const Regressor y = regressor(p, phi, dphi, ddphi);
        for (int k = 0; k < r; ++k) stack.block(3 * s, k, 3, 1) = y.col(base.column[static_cast<size_t>(k)]);
    }
    return column_condition(stack);
}

Excitation design_excitation(const pm3r_ref_params &p, const ExcitationOptions &o) {
    if (!(o.period > 0.0) || !std::isfinite(o.period)) throw ParamError("excitation: the period must be positive");
    if (o.harmonics < 3 || o.harmonics > 20) throw ParamError("excitation: harmonics must lie in 3..20");
    if (o.evaluations < 1) throw ParamError("excitation: evaluations must be positive");
    Design d(p, o);
    // A seeded random direction, scaled to the largest motion (by doubling, then bisection) that
    // keeps the margins: the search starts from a large feasible motion.
    Draw draw{o.seed};
    Vector dir(d.dimension());
    for (Eigen::Index k = 0; k < dir.size(); ++k) dir[k] = 2.0 * draw() - 1.0;
    dir /= dir.norm();
    const auto feasible = [&](double s) { return d.violation(*d.trajectory(s * dir), nullptr) == 0.0; };
    double lo = 0.0, hi = 1e-3;  // rad/s
    for (int k = 0; k < 60 && feasible(hi); ++k) {
        lo = hi;
        hi *= 2.0;
    }
    if (!(lo > 0.0)) throw ParamError("excitation: no motion of this period keeps the limits' margins");
    for (int k = 0; k < 20; ++k) {
        const double mid = 0.5 * (lo + hi);
        (feasible(mid) ? lo : hi) = mid;
    }
    Vector x = nelder_mead(d, lo * dir, 0.2 * lo, o.evaluations);

    // The final check with the reference's own evaluate at 1 kHz: the guard must accept every
    // sample and the torques must stay within the motors' peak; shrink the motion until so.
    Excitation e;
    const long n = static_cast<long>(std::ceil(o.period * kCheckRate));
    for (int attempt = 0;; ++attempt) {
        auto traj = d.trajectory(x);
        bool ok = true;
        for (long s = 0; s <= n && ok; ++s) {
            pm3r_ref_input in{};
            traj->at(o.period * static_cast<double>(s) / static_cast<double>(n), in.phi, in.dphi, in.ddphi, in.dddphi);
            try {
                const pm3r_ref_output out = evaluate(p, PM3R_REF_MAP_EXACT, in);
                ok = out.guard == PM3R_REF_OK;
                for (int i = 0; i < 3 && ok; ++i) {
                    const pm3r_ref_chain &ch = p.chain[i];
                    const double tf = ch.friction_coulomb * std::tanh(out.dtheta[i] / ch.friction_omega_s) +
                                      ch.friction_viscous * out.dtheta[i];
                    ok = std::fabs(out.tau[i] + tf) <= ch.torque_peak;
                }
            } catch (const PoseError &) {
                ok = false;
            }
        }
        if (ok) {
            e.trajectory = std::move(traj);
            break;
        }
        if (attempt == 40) throw ParamError("excitation: the designed motion fails the final check at any scale tried");
        x *= 0.95;
    }
    e.condition = excitation_condition(p, d.base(), *e.trajectory, static_cast<int>(n));
    e.evaluations = d.evaluations();
    return e;
}

}  // namespace pm3r
