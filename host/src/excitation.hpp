// excitation.hpp: excitation trajectories for identification (excitation.cpp).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "model.hpp"
#include "trajectory.hpp"

namespace pm3r {

// phi_k(t) = home_k + c_k + sum_l (a_kl sin(w_l t) - b_kl cos(w_l t)) / w_l, w_l = 2 pi l / T
// (l = 1..L), for 0 <= t <= T, at home at rest outside. The coefficients satisfy
// sum_l a_kl = sum_l a_kl w_l^2 = sum_l b_kl w_l = 0 and c_k = sum_l b_kl / w_l: rate,
// acceleration, jerk zero and phi = home at t = 0, hence at t = T (a period).
class FourierTrajectory final : public Trajectory {
public:
    FourierTrajectory(const double home[3], double period, const std::vector<double> &a,
                      const std::vector<double> &b);  // a, b: 3 x L, row-major, rad/s
    double duration() const override { return period_; }
    void sample(double t, double d[4][3]) const override;
    int harmonics() const { return harmonics_; }

private:
    double home_[3], c_[3];
    double period_;
    int harmonics_;
    std::vector<double> a_, b_;
};

struct ExcitationOptions {
    double period = 5.0;   // s: 1 / base frequency
    int harmonics = 5;
    uint64_t seed = 1;
    int evaluations = 3000;  // bound on the objective's evaluations
};

struct Excitation {
    std::unique_ptr<FourierTrajectory> trajectory;
    double condition;      // of the base regressor stacked at 1 kHz along the whole period
    int evaluations;       // used
};

// Throws ParamError when no feasible start exists (limits too tight for any motion).
Excitation design_excitation(const pm3r_ref_params &p, const ExcitationOptions &o);

// The condition number of the column-normalised base regressor stacked at n + 1 evenly spaced
// samples of traj (0 .. duration), the measure the excitation minimises.
double excitation_condition(const pm3r_ref_params &p, const BaseSet &base, const Trajectory &traj, int n);

}  // namespace pm3r
