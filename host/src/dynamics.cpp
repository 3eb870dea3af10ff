// dynamics.cpp: friction, forward dynamics and forward kinematics (docs/dynamics.md), on the
// inverse model's own pieces (pose_at, dynamics_at, attitude in model.cpp).
#include <cmath>
#include <sstream>

#include "model.hpp"

namespace pm3r {

namespace {

bool finite(const double *v, size_t n) {
    for (size_t k = 0; k < n; ++k)
        if (!std::isfinite(v[k])) return false;
    return true;
}

// |det E| = |cos phi_y| below which the Euler-angle rates are not computed: E is singular at
// phi_y = +-pi/2 (the x and z axes of the Rz Ry Rx sequence align).
constexpr double kEulerDetMin = 1e-12;

}  // namespace

Vec3 friction(const pm3r_ref_params &p, const Vec3 &dtheta) {
    Vec3 t;
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &c = p.chain[i];
        t[i] = -(c.friction_coulomb * std::tanh(dtheta[i] / c.friction_omega_s) + c.friction_viscous * dtheta[i]);
    }
    return t;
}

pm3r_ref_fd_output forward_dynamics(const pm3r_ref_params &p, int map, const pm3r_ref_fd_input &in) {
    if (map != PM3R_REF_MAP_EXACT && map != PM3R_REF_MAP_PAPER)
        throw PoseError(PM3R_REF_ERR_ARG, "unknown angular-velocity map");
    if (in.friction != 0 && in.friction != 1) throw PoseError(PM3R_REF_ERR_ARG, "friction must be 0 or 1");
    if (!finite(in.phi, 3) || !finite(in.dphi, 3) || !finite(in.tau, 3) || !finite(in.force, 3) ||
        !finite(in.point, 3) || !finite(in.moment, 3))
        throw PoseError(PM3R_REF_ERR_NOT_FINITE, "input is not finite");
    // At ddphi = 0 the attitude's alpha is the velocity part of the map, Edot dphi.
    const double zero3[3] = {0.0, 0.0, 0.0};
    const Attitude att = attitude(in.phi, in.dphi, zero3, zero3, map);
    if (map == PM3R_REF_MAP_EXACT && !(std::fabs(att.E.determinant()) > kEulerDetMin))
        throw PoseError(PM3R_REF_ERR_ARG, "phi_y is at +-pi/2, where the Euler-angle rates are undefined");
    const Pose pose = pose_at(p, att.R);
    pm3r_ref_input wrench{};
    for (int k = 0; k < 3; ++k) {
        wrench.force[k] = in.force[k];
        wrench.point[k] = in.point[k];
        wrench.moment[k] = in.moment[k];
    }
    const Dynamics d = dynamics_at(p, pose, att.omega, &wrench);
    const Vec3 dtheta = d.jtheta * att.omega;
    const Vec3 tau_f = in.friction ? friction(p, dtheta) : Vec3::Zero();
    // M alpha = Jtheta^T (tau + tau_f) + f: the same balance as tau_model = A alpha + b with
    // A = Jtheta^-T M, b = -Jtheta^-T f, solved without Jtheta^-T (M is positive definite).
    const Vec3 alpha = d.mass.ldlt().solve(d.jtheta.transpose() * (vec(in.tau) + tau_f) + d.f);
    const Vec3 ddphi = att.E.partialPivLu().solve(alpha - att.alpha);
    if (!finite(alpha.data(), 3) || !finite(ddphi.data(), 3))
        throw PoseError(PM3R_REF_ERR_NOT_FINITE, "the accelerations are not finite");

    pm3r_ref_fd_output out{};
    put(ddphi, out.ddphi);
    put(att.omega, out.omega);
    put(alpha, out.alpha);
    const Vec3 qd = pose.jq * att.omega;
    for (int i = 0; i < 3; ++i) {
        out.q[i] = pose.q[i];
        out.qd[i] = qd[i];
        out.theta[i] = (kTwoPi / p.chain[i].lead) * pose.q[i]; // as pm3r_ref_output.theta
        out.dtheta[i] = dtheta[i];
        out.tau_friction[i] = tau_f[i];
    }
    out.kinetic_energy = 0.5 * att.omega.dot(d.mass * att.omega);
    out.potential_energy = potential_energy(p, pose);
    out.inverse_index = pose.inverse_index;
    out.direct_index = pose.direct_index;
    // cond(A) from the eigenvalues of A^T A in closed form: a diagnostic, cheaper than an SVD
    // (relative accuracy about eps cond^2, ample below cond 1e6).
    const Mat3 a = d.jtheta.transpose().partialPivLu().solve(d.mass);
    Eigen::SelfAdjointEigenSolver<Mat3> eig;
    eig.computeDirect(a.transpose() * a, Eigen::EigenvaluesOnly);
    out.a_condition = std::sqrt(eig.eigenvalues()[2] / eig.eigenvalues()[0]);
    return out;
}

ForwardKinematics forward_kinematics(const pm3r_ref_params &p, const Vec3 &q, const Vec3 &phi_start,
                                     double tol, int max_iter) {
    if (!finite(q.data(), 3) || !finite(phi_start.data(), 3) || !std::isfinite(tol))
        throw PoseError(PM3R_REF_ERR_NOT_FINITE, "input is not finite");
    if (!(tol > 0.0)) throw PoseError(PM3R_REF_ERR_ARG, "tol must be positive");
    if (max_iter < 0) throw PoseError(PM3R_REF_ERR_ARG, "max_iter must not be negative");
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &c = p.chain[i];
        if (q[i] < c.stroke_min || q[i] > c.stroke_max) {
            std::ostringstream msg;
            msg << "q_" << i + 1 << " = " << q[i] << " m is outside the stroke [" << c.stroke_min << ", "
                << c.stroke_max << "] m";
            throw PoseError(PM3R_REF_ERR_UNREACHABLE, msg.str());
        }
    }
    // Newton-Raphson on q(phi) - q = 0, dq/dphi = Jq E; a step is cut to kStepMax (rad, largest
    // component) so that an iterate far from the answer does not jump out of the workspace.
    constexpr double kStepMax = 0.2;
    const double zero3[3] = {0.0, 0.0, 0.0};
    Vec3 phi = phi_start;
    for (int k = 0;; ++k) {
        const Attitude att = attitude(phi.data(), zero3, zero3, zero3, PM3R_REF_MAP_EXACT);
        Pose pose;
        try {
            pose = pose_at(p, att.R);
        } catch (const PoseError &e) {
            std::ostringstream msg;
            msg << "iteration " << k << " left the workspace: " << e.what();
            throw PoseError(e.code == PM3R_REF_ERR_DIRECT_SINGULAR ? e.code : PM3R_REF_ERR_UNREACHABLE, msg.str());
        }
        if (pose.direct_index < p.limits.direct_index_min) {
            std::ostringstream msg;
            msg << "iteration " << k << " is near a direct singularity (direct index " << pose.direct_index
                << " < limits.direct_index_min " << p.limits.direct_index_min << ")";
            throw PoseError(PM3R_REF_ERR_DIRECT_SINGULAR, msg.str());
        }
        const Vec3 residual = Vec3(pose.q[0], pose.q[1], pose.q[2]) - q;
        if (residual.cwiseAbs().maxCoeff() <= tol) return ForwardKinematics{phi, k};
        if (k >= max_iter) {
            std::ostringstream msg;
            msg << "no convergence in " << max_iter << " iterations (residual " << residual.cwiseAbs().maxCoeff()
                << " m > tol " << tol << " m)";
            throw PoseError(PM3R_REF_ERR_NO_CONVERGENCE, msg.str());
        }
        if (!(std::fabs(att.E.determinant()) > kEulerDetMin))
            throw PoseError(PM3R_REF_ERR_NO_CONVERGENCE, "an iterate reached phi_y = +-pi/2");
        Vec3 step = (pose.jq * att.E).partialPivLu().solve(-residual);
        const double big = step.cwiseAbs().maxCoeff();
        if (!std::isfinite(big)) throw PoseError(PM3R_REF_ERR_DIRECT_SINGULAR, "the Jacobian is singular");
        if (big > kStepMax) step *= kStepMax / big;
        phi += step;
    }
}

}  // namespace pm3r
