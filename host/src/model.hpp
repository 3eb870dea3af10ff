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
    Mat3 E;  // omega = E dphi (rad/s per rad/s): columns Rz Ry x, Rz y, z; I for the paper's map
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

// What one orientation fixes: everything the velocity-level quantities are linear in.
struct Pose {
    Mat3 R;
    std::array<Vec3, 3> r;   // m, R a_i (base frame, from O')
    std::array<Vec3, 3> u;   // m, strut vector C_i -> A_i
    std::array<Vec3, 3> c;   // m, joint C_i
    std::array<double, 3> q; // m
    Mat3 jq;                 // m/rad: qd = jq omega
    double inverse_index;    // min_i w_i.e_i
    double direct_index;     // |det M| / prod |r_ai| l_i
};

// 2-norm condition number (largest over smallest singular value).
double condition(const Mat3 &m);

// The chains assembled at R (the root with w.e > 0); throws PoseError where they cannot be
// (_UNREACHABLE, _INVERSE_SINGULAR) or at a direct singularity (_DIRECT_SINGULAR).
Pose pose_at(const pm3r_ref_params &p, const Mat3 &R);

// The rigid-body model at a state in omega-space. Virtual work over all bodies gives
// sum_b J_b^T W_b = -M alpha + f, and the shafts' balance Jtheta^T tau + sum_b J_b^T W_b = 0
// (the inverse dynamics, tau = -Jtheta^-T sum_b J_b^T W_b) reads M alpha = Jtheta^T tau + f.
struct Dynamics {
    Mat3 mass;    // kg*m^2, M: the mechanism's inertia about O' in omega-space (K = omega.M omega / 2)
    Vec3 f;       // N*m, omega-space: the generalised force at alpha = 0 (velocity terms, gravity,
                  // the external wrench if given)
    Mat3 jtheta;  // rad/rad: dtheta = jtheta omega, diag(2 pi / lead) jq
};
Dynamics dynamics_at(const pm3r_ref_params &p, const Pose &pose, const Vec3 &omega,
                     const pm3r_ref_input *wrench);

// J, gravity, zero at z = 0 of the base (as pm3r_ref_output.potential_energy).
double potential_energy(const pm3r_ref_params &p, const Pose &pose);

pm3r_ref_params load_params_file(const std::string &path);
pm3r_ref_params parse_params(const std::string &json_text);
void check_params(const pm3r_ref_params &p);

// The full model at one instant; throws PoseError where it has no value.
pm3r_ref_output evaluate(const pm3r_ref_params &p, int map, const pm3r_ref_input &in);

// Friction torque acting on each motor shaft at motor speeds dtheta (rad/s), N*m.
Vec3 friction(const pm3r_ref_params &p, const Vec3 &dtheta);

// Forward dynamics and kinematics (pm3r_ref.h); throw PoseError where they have no value.
pm3r_ref_fd_output forward_dynamics(const pm3r_ref_params &p, int map, const pm3r_ref_fd_input &in);
struct ForwardKinematics {
    Vec3 phi;  // rad
    int iterations;
};
ForwardKinematics forward_kinematics(const pm3r_ref_params &p, const Vec3 &q, const Vec3 &phi_start,
                                     double tol, int max_iter);

// The verdict the firmware guard must give for this input and output (0 or PM3R_REF_ERR_*).
int guard_verdict(const pm3r_ref_params &p, const pm3r_ref_input &in, const pm3r_ref_output &out);

}  // namespace pm3r
