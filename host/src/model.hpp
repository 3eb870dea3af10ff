// model.hpp: the pm3r reference model in C++ (Eigen, double precision).
//
// Written in docs/model.md's terms and in its most direct form: link Jacobians as 3x3 matrices,
// body wrenches, and one linear solve by the principle of virtual work. The firmware computes the
// same quantities by a cheaper route; this one is the yardstick, so it favours plainness.
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "params.hpp"
#include "pm3r_ref.h"

namespace pm3r {

constexpr double kTwoPi = 6.283185307179586476925286766559;

// splitmix64 in [0, 1), as trajectory.cpp's random_sines: the same draws on every platform
// (the identification's random states, the excitation design's starting points).
struct Draw {
    uint64_t state;
    double operator()() {
        uint64_t z = (state += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
        return static_cast<double>(z >> 11) * 0x1.0p-53;
    }
};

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

// The parameter library's parser and rules (params.hpp), then the home pose: it must assemble,
// inside the strokes, and pass the guard (ParamError naming "home"). params_home.cpp.
pm3r_ref_params load_params_file(const std::string &path);
pm3r_ref_params parse_params(const std::string &json_text);
void check_params(const pm3r_ref_params &p);

// The motion-dependent part of one chain, at a pose, for a given omega and alpha.
struct ChainMotion {
    double qd, qdd;  // m/s, m/s^2
    Vec3 ud, udd;    // m/s, m/s^2: rates of the strut vector u
};
ChainMotion chain_motion(const pm3r_ref_chain &ch, const Pose &pose, int i, const Vec3 &omega,
                         const Vec3 &alpha);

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

// Identification: the inverse dynamics in regressor form, tau = Y(phi, dphi, ddphi) p, with p
// the kIdentParams dynamic parameters in the order of pm3r_ref.h's PM3R_REF_ID_* (regressor.cpp,
// docs/identification.md). Exact angular-velocity map.
constexpr int kIdentParams = PM3R_REF_ID_PARAMS;
using IdentVector = Eigen::Matrix<double, kIdentParams, 1>;
using Regressor = Eigen::Matrix<double, 3, kIdentParams>;
using Matrix = Eigen::MatrixXd;
using Vector = Eigen::VectorXd;

// p of a machine, and the names of its entries.
IdentVector ident_vector(const pm3r_ref_params &p);
const char *ident_name(int index);
// Y at one state; throws PoseError where the model has no value (unreachable, singular).
// The friction columns need friction_omega_s > 0 (ParamError otherwise).
Regressor regressor(const pm3r_ref_params &p, const double phi[3], const double dphi[3],
                    const double ddphi[3]);

// The base parameters: base = K p reproduces Y p = Y_base (K p) for every state, with Y_base the
// columns `column` of Y (independent, in the preference order of regressor.cpp).
struct BaseSet {
    std::vector<int> column;  // indices into p, one per base parameter
    Matrix K;                 // rank x kIdentParams
};
BaseSet base_set(const pm3r_ref_params &p, uint64_t seed = 1, int states = 200);
std::string describe_base(const BaseSet &b);

// 2-norm condition number of w with its columns scaled to unit length (inf when rank deficient).
double column_condition(const Matrix &w);

// A weighted least-squares fit of the base parameters (regressor.cpp).
struct Fit {
    BaseSet base;
    Vector estimate, std_dev, nominal;  // base parameters, K p_nominal
    double condition = 0.0;             // of the weighted, column-normalised stacked regressor
    std::vector<int> held;              // 1: held at nominal (std dev > kHeldRatio of its size)
    std::array<double, 3> residual_rms{}, sigma{};  // N*m, per motor; sigma: the OLS pass's
    size_t samples = 0;
};
// A base parameter whose standard deviation exceeds this fraction of |nominal| + |estimate| is
// held at its nominal value and the others fitted again (fit, docs/identification.md).
constexpr double kHeldRatio = PM3R_REF_ID_HELD_RATIO;
// Default bound on the condition number above which a fit is refused.
constexpr double kConditionMax = PM3R_REF_ID_CONDITION_MAX;
// samples: n rows of phi(3), dphi(3), ddphi(3), tau(3) (rad.., N*m). Throws
// std::invalid_argument (refusals: too few samples, condition number above condition_max),
// ParamError (the nominal machine has no friction smoothing speed) or PoseError (a sample the
// model has no value at).
Fit fit(const pm3r_ref_params &nominal, const double *samples, size_t n, double condition_max);
// The physical machine from a fit (the rule of docs/identification.md); identified[j] says which
// entries of p came from the fit. Throws ParamError naming a non-physical value.
pm3r_ref_params physical(const pm3r_ref_params &nominal, const Fit &f, std::array<int, kIdentParams> &identified);
// The nominal machine file with the dynamic parameters of `machine`, as JSON text, checked by the
// parser. Throws ParamError.
std::string machine_json(const std::string &nominal_path, const pm3r_ref_params &machine);

}  // namespace pm3r
