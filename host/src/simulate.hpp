// simulate.hpp: a trajectory sampled at a fixed rate through the model, and motor energy.
#pragma once

#include <string>
#include <vector>

#include "model.hpp"
#include "trajectory.hpp"

namespace pm3r {

struct Sample {
    double t;  // s
    pm3r_ref_input in;
    pm3r_ref_output out;
};

// Where a run stopped before its end: the first sample the guard refused (or where the model
// has no value), its time and the reason in words.
struct Stop {
    bool stopped = false;
    double t = 0.0;  // s
    int code = PM3R_REF_OK;
    std::string reason;
};

struct Simulation {
    std::vector<Sample> rows;  // every sample before the stop (all of them if none)
    Stop stop;
};

// Samples t = k / rate for k = 0 .. floor(duration * rate) (both ends included). Stops at the
// first sample the guard refuses, keeping the rows before it (the approach to the limit is what
// a user needs to see) and no row past a limit. Throws PoseError for a bad rate or duration.
// wrench: force, point, moment as in pm3r_ref_input.
Simulation simulate(const pm3r_ref_params &p, const Trajectory &traj, int map, double duration,
                    double rate, const pm3r_ref_input &wrench);

// What the guard's verdict means, in words, for messages.
std::string verdict_text(const pm3r_ref_params &p, const pm3r_ref_output &out, int verdict);

pm3r_ref_energy energy(const std::vector<double> &t, const std::vector<double> &power,
                       const std::vector<double> &tau);

}  // namespace pm3r
