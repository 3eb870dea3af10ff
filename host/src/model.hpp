// model.hpp: the pm3r reference model in C++ (Eigen, double precision).
//
// Written in docs/model.md's terms and in its most direct form: link Jacobians as 3x3 matrices,
// body wrenches, and one linear solve by the principle of virtual work. The firmware computes the
// same quantities by a cheaper route; this one is the yardstick, so it favours plainness.
#pragma once

#include <array>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>

#include "pm3r_ref.h"

namespace pm3r {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

inline Vec3 vec(const double v[3]) { return Vec3(v[0], v[1], v[2]); }
inline void put(const Vec3 &v, double out[3]) {
    for (int k = 0; k < 3; ++k) out[k] = v[k];
}
inline Mat3 skew(const Vec3 &v) {
    Mat3 s;
    s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return s;
}

// The platform's rotation and its spatial angular velocity, acceleration and jerk (base frame).
struct Attitude {
    Mat3 R;
    Vec3 omega, alpha, jerk;
};

// R = Rz(phi_z) Ry(phi_y) Rx(phi_x); map PM3R_REF_MAP_EXACT or PM3R_REF_MAP_PAPER.
Attitude attitude(const double phi[3], const double dphi[3], const double ddphi[3],
                  const double dddphi[3], int map);

// Thrown for a bad parameter file; the message names the key.
struct ParamError : std::runtime_error {
    using std::runtime_error::runtime_error;
};
// Thrown when the model has no value at a pose; code is a PM3R_REF_ERR_*.
struct PoseError : std::runtime_error {
    int code;
    PoseError(int c, const std::string &what) : std::runtime_error(what), code(c) {}
};

pm3r_ref_params load_params_file(const std::string &path);
pm3r_ref_params parse_params(const std::string &json_text);
void check_params(const pm3r_ref_params &p);

// The full model at one instant; throws PoseError where it has no value.
pm3r_ref_output evaluate(const pm3r_ref_params &p, int map, const pm3r_ref_input &in);

// The verdict the firmware guard must give for this input and output (0 or PM3R_REF_ERR_*).
int guard_verdict(const pm3r_ref_params &p, const pm3r_ref_input &in, const pm3r_ref_output &out);

}  // namespace pm3r
