// model.cpp: orientation, inverse kinematics and virtual-work inverse dynamics (docs/model.md).
#include "model.hpp"

#include <cmath>
#include <sstream>

namespace pm3r {

namespace {

Mat3 rot_x(double t) {
    Mat3 m;
    m << 1, 0, 0, 0, std::cos(t), -std::sin(t), 0, std::sin(t), std::cos(t);
    return m;
}
Mat3 rot_y(double t) {
    Mat3 m;
    m << std::cos(t), 0, std::sin(t), 0, 1, 0, -std::sin(t), 0, std::cos(t);
    return m;
}
Mat3 rot_z(double t) {
    Mat3 m;
    m << std::cos(t), -std::sin(t), 0, std::sin(t), std::cos(t), 0, 0, 0, 1;
    return m;
}

// Platform inertia in base axes, R I_body R^T (kg m^2).
Mat3 platform_inertia(const pm3r_ref_params &p, const Mat3 &R) {
    return R * Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(&p.platform_inertia[0][0]) *
           R.transpose();
}

// An axisymmetric strut's inertia about its centre in base axes, w its unit axis (kg m^2).
Mat3 strut_inertia(const pm3r_ref_chain &ch, const Vec3 &w) {
    return ch.strut_inertia_t * (Mat3::Identity() - w * w.transpose()) + ch.strut_inertia_a * w * w.transpose();
}

// Sum over each body of J_b^T W_b (the generalised force in omega-space), docs/model.md
// "Rigid-body dynamics by virtual work" and "Link Jacobians", for the given omega, alpha, gravity
// and external wrench at a fixed pose. Columns: pm3r_body order.
Eigen::Matrix<double, 3, PM3R_REF_BODIES> generalised_forces(const pm3r_ref_params &p,
                                                             const Pose &pose, const Vec3 &omega,
                                                             const Vec3 &alpha, const Vec3 &g,
                                                             const pm3r_ref_input *ext) {
    Eigen::Matrix<double, 3, PM3R_REF_BODIES> gen = Eigen::Matrix<double, 3, PM3R_REF_BODIES>::Zero();
    const Mat3 ip = platform_inertia(p, pose.R);
    gen.col(0) = -(ip * alpha + omega.cross(ip * omega));
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        const Vec3 e = vec(ch.e);
        const Vec3 &r = pose.r[i], &u = pose.u[i];
        const double l = ch.strut_length, k = ch.strut_com / l;
        const Eigen::RowVector3d jqi = pose.jq.row(i);
        const Mat3 ju = -skew(r) - e * jqi;
        const ChainMotion m = chain_motion(ch, pose, i, omega, alpha);

        // strut: angular velocity ([u]x Ju / l^2) omega; centre velocity (e Jq_i + k Ju) omega
        const Mat3 jw = skew(u) * ju / (l * l);
        const Mat3 jv = e * jqi + k * ju;
        const Mat3 is = strut_inertia(ch, u / l);
        const Vec3 omega_s = u.cross(m.ud) / (l * l);
        const Vec3 alpha_s = u.cross(m.udd) / (l * l);
        const Vec3 a_c = m.qdd * e + k * m.udd;
        const Vec3 f_s = ch.strut_mass * (g - a_c);
        const Vec3 n_s = -(is * alpha_s + omega_s.cross(is * omega_s));
        gen.col(1) += jv.transpose() * f_s + jw.transpose() * n_s;

        // slider: velocity (e Jq_i) omega
        const Vec3 f_sl = ch.slider_mass * (g - m.qdd * e);
        gen.col(2) += (e * jqi).transpose() * f_sl;

        // lead screw and rotor: spin (2 pi/p) qd about e, moment -I thetadd about e
        const double ratio = kTwoPi / ch.lead;
        const double thetadd = ratio * m.qdd;
        gen.col(3) += ratio * jqi.transpose() * (-ch.screw_inertia * thetadd);
        gen.col(4) += ratio * jqi.transpose() * (-ch.rotor_inertia * thetadd);
    }
    if (ext != nullptr) {
        const Vec3 rf = pose.R * vec(ext->point);
        gen.col(5) = rf.cross(vec(ext->force)) + vec(ext->moment);
    }
    return gen;
}

bool finite_input(const pm3r_ref_input &in) {
    const double *v = &in.phi[0];
    for (size_t k = 0; k < sizeof in / sizeof(double); ++k)
        if (!std::isfinite(v[k])) return false;
    return true;
}

}  // namespace

ChainMotion chain_motion(const pm3r_ref_chain &ch, const Pose &pose, int i, const Vec3 &omega,
                         const Vec3 &alpha) {
    const Vec3 e = vec(ch.e);
    const Vec3 &r = pose.r[i], &u = pose.u[i];
    const double ue = u.dot(e);
    ChainMotion m;
    const Vec3 sd = omega.cross(r);
    m.qd = u.dot(sd) / ue;
    m.ud = sd - m.qd * e;
    const Vec3 sdd = alpha.cross(r) + omega.cross(omega.cross(r));
    m.qdd = (m.ud.dot(m.ud) + u.dot(sdd)) / ue;
    m.udd = sdd - m.qdd * e;
    return m;
}

Attitude attitude(const double phi[3], const double dphi[3], const double ddphi[3],
                  const double dddphi[3], int map) {
    Attitude a;
    const Mat3 rz = rot_z(phi[2]), ry = rot_y(phi[1]);
    a.R = rz * ry * rot_x(phi[0]);
    if (map == PM3R_REF_MAP_PAPER) {
        a.E = Mat3::Identity();
        a.omega = vec(dphi);
        a.alpha = vec(ddphi);
        a.jerk = vec(dddphi);
        return a;
    }
    // omega = dphi_x c1 + dphi_y c2 + dphi_z c3 with c1 = Rz Ry x, c2 = Rz y, c3 = z; the c's turn
    // with the partial frames: c1 with Rz Ry (angular velocity w12), c2 with Rz.
    const Vec3 c1 = rz * ry * Vec3::UnitX(), c2 = rz * Vec3::UnitY(), c3 = Vec3::UnitZ();
    a.E.col(0) = c1;
    a.E.col(1) = c2;
    a.E.col(2) = c3;
    const Vec3 w12 = dphi[2] * c3 + dphi[1] * c2;
    const Vec3 dc1 = w12.cross(c1), dc2 = (dphi[2] * c3).cross(c2);
    const Vec3 dw12 = ddphi[2] * c3 + ddphi[1] * c2 + dphi[1] * dc2;
    const Vec3 ddc1 = dw12.cross(c1) + w12.cross(dc1);
    const Vec3 ddc2 = (ddphi[2] * c3).cross(c2) + (dphi[2] * c3).cross(dc2);
    a.omega = dphi[0] * c1 + dphi[1] * c2 + dphi[2] * c3;
    a.alpha = ddphi[0] * c1 + ddphi[1] * c2 + ddphi[2] * c3 + dphi[0] * dc1 + dphi[1] * dc2;
    a.jerk = dddphi[0] * c1 + dddphi[1] * c2 + dddphi[2] * c3 +
             2.0 * (ddphi[0] * dc1 + ddphi[1] * dc2) + dphi[0] * ddc1 + dphi[1] * ddc2;
    return a;
}

double condition(const Mat3 &m) {
    const Vec3 sv = Eigen::JacobiSVD<Mat3>(m).singularValues();
    return sv[0] / sv[2];
}

Pose pose_at(const pm3r_ref_params &p, const Mat3 &R) {
    Pose pose;
    pose.R = R;
    Mat3 mrows;
    double norm_prod = 1.0;
    pose.inverse_index = 1.0;
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        const Vec3 e = vec(ch.e);
        const double l = ch.strut_length;
        const Vec3 r = R * vec(ch.a);
        const Vec3 s = vec(p.h) + r - vec(ch.b) - vec(ch.d);
        const double es = e.dot(s);
        const double disc = es * es - s.dot(s) + l * l;
        if (disc < 0.0) {
            std::ostringstream msg;
            msg << "chain " << i + 1 << " cannot be assembled (discriminant " << disc << " m^2)";
            throw PoseError(PM3R_REF_ERR_UNREACHABLE, msg.str());
        }
        // The root with w.e > 0: the strut points away from the slider along e.
        const double q = es - std::sqrt(disc);
        const Vec3 u = s - q * e;
        const double ue = u.dot(e);
        if (!(ue > 0.0)) {
            std::ostringstream msg;
            msg << "chain " << i + 1 << " is at an inverse singularity (w.e = 0)";
            throw PoseError(PM3R_REF_ERR_INVERSE_SINGULAR, msg.str());
        }
        pose.r[i] = r;
        pose.u[i] = u;
        pose.q[i] = q;
        pose.c[i] = vec(ch.b) + vec(ch.d) + q * e;
        const Vec3 m = r.cross(u);
        mrows.row(i) = m.transpose();
        pose.jq.row(i) = m.transpose() / ue;
        norm_prod *= vec(ch.a).norm() * l;
        pose.inverse_index = std::min(pose.inverse_index, (u / l).dot(e));
    }
    pose.direct_index = std::fabs(mrows.determinant()) / norm_prod;
    if (!(pose.direct_index > 1e-14)) {
        throw PoseError(PM3R_REF_ERR_DIRECT_SINGULAR,
                        "the pose is at a direct singularity (det of the strut moments is 0)");
    }
    return pose;
}

Dynamics dynamics_at(const pm3r_ref_params &p, const Pose &pose, const Vec3 &omega,
                     const pm3r_ref_input *wrench) {
    Dynamics d;
    const Vec3 zero = Vec3::Zero();
    // The generalised force is affine in alpha with no cross term with omega, g or the wrench:
    // its alpha part, from unit alphas with everything else off, is -M.
    for (int k = 0; k < 3; ++k)
        d.mass.col(k) = -generalised_forces(p, pose, zero, Vec3::Unit(k), zero, nullptr).rowwise().sum();
    d.f = generalised_forces(p, pose, omega, zero, vec(p.gravity), wrench).rowwise().sum();
    d.jtheta = pose.jq;
    for (int i = 0; i < 3; ++i) d.jtheta.row(i) *= kTwoPi / p.chain[i].lead;
    return d;
}

double potential_energy(const pm3r_ref_params &p, const Pose &pose) {
    const Vec3 g = vec(p.gravity);
    double pot = -p.platform_mass * g.dot(vec(p.h));
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        const Vec3 w = pose.u[i] / ch.strut_length;
        pot -= ch.strut_mass * g.dot(pose.c[i] + ch.strut_com * w) + ch.slider_mass * g.dot(pose.c[i]);
    }
    return pot;
}

pm3r_ref_output evaluate(const pm3r_ref_params &p, int map, const pm3r_ref_input &in) {
    if (!finite_input(in)) throw PoseError(PM3R_REF_ERR_NOT_FINITE, "input is not finite");
    if (map != PM3R_REF_MAP_EXACT && map != PM3R_REF_MAP_PAPER)
        throw PoseError(PM3R_REF_ERR_ARG, "unknown angular-velocity map");
    pm3r_ref_output out{};
    const Attitude att = attitude(in.phi, in.dphi, in.ddphi, in.dddphi, map);
    const Vec3 &omega = att.omega, &alpha = att.alpha, &jerk = att.jerk;
    put(omega, out.omega);
    put(alpha, out.alpha);
    put(jerk, out.jerk);

    const Pose pose = pose_at(p, att.R);
    out.inverse_index = pose.inverse_index;
    out.direct_index = pose.direct_index;
    const Vec3 g = vec(p.gravity), zero = Vec3::Zero();
    double kin = 0.5 * omega.dot(platform_inertia(p, att.R) * omega);  // J
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        const Vec3 e = vec(ch.e);
        const double l = ch.strut_length;
        const Vec3 &r = pose.r[i], &u = pose.u[i];
        const double ue = u.dot(e);

        // kinematics up to jerk (docs/model.md "Inverse kinematics": the paper's Eq. 6 and on)
        const ChainMotion cm = chain_motion(ch, pose, i, omega, alpha);
        const double qd = cm.qd, qdd = cm.qdd;
        const Vec3 &ud = cm.ud, &udd = cm.udd;
        const Vec3 sddd = jerk.cross(r) + 2.0 * alpha.cross(omega.cross(r)) +
                          omega.cross(alpha.cross(r)) + omega.cross(omega.cross(omega.cross(r)));
        const double qddd = (3.0 * ud.dot(udd) + u.dot(sddd)) / ue;
        const double ratio = kTwoPi / ch.lead;
        out.q[i] = pose.q[i];
        out.qd[i] = qd;
        out.qdd[i] = qdd;
        out.qddd[i] = qddd;
        out.theta[i] = ratio * pose.q[i];
        out.dtheta[i] = ratio * qd;
        out.ddtheta[i] = ratio * qdd;
        const Vec3 w = u / l;
        const Vec3 omega_s = u.cross(ud) / (l * l);
        put(w, out.w[i]);
        put(omega_s, out.strut_omega[i]);
        put(u.cross(udd) / (l * l), out.strut_alpha[i]);
        // Kinetic energy straight from this chain's bodies' velocities (no virtual work), for the
        // energy-rate invariant: sum tau_i dtheta_i = dK/dt + dU/dt - P_ext.
        const Vec3 v_c = qd * e + (ch.strut_com / l) * ud; // strut centre
        kin += 0.5 * ch.strut_mass * v_c.squaredNorm() + 0.5 * omega_s.dot(strut_inertia(ch, w) * omega_s) +
               0.5 * ch.slider_mass * qd * qd +
               0.5 * (ch.screw_inertia + ch.rotor_inertia) * out.dtheta[i] * out.dtheta[i];
        // Eq. 5: varphi from w_z, phi from the horizontal part (0 when the strut is along z)
        const double sv = std::hypot(w.x(), w.y());
        out.strut_euler[i][0] = sv > 0.0 ? std::atan2(w.y(), w.x()) : 0.0;
        out.strut_euler[i][1] = std::atan2(sv, w.z());
    }
    out.jq_condition = condition(pose.jq);
    for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) out.jq[i][k] = pose.jq(i, k);

    // tau = -Jtheta^{-T} sum_b J_b^T W_b, Jtheta = diag(2 pi/p) Jq
    Mat3 jtheta = pose.jq;
    for (int i = 0; i < 3; ++i) jtheta.row(i) *= kTwoPi / p.chain[i].lead;
    const Eigen::PartialPivLU<Mat3> lu(jtheta.transpose());
    const auto torques = [&](const Eigen::Matrix<double, 3, PM3R_REF_BODIES> &gen) {
        return Eigen::Matrix<double, 3, PM3R_REF_BODIES>(-lu.solve(gen));
    };
    const auto by_body = torques(generalised_forces(p, pose, omega, alpha, g, &in));
    const Vec3 total = by_body.rowwise().sum();
    // By cause: the model is linear in alpha, g and the wrench and quadratic in omega with no
    // cross term, so each part is the model with the other causes switched off.
    const Vec3 by_cause[PM3R_REF_CAUSES] = {
        torques(generalised_forces(p, pose, zero, alpha, zero, nullptr)).rowwise().sum(),
        torques(generalised_forces(p, pose, omega, zero, zero, nullptr)).rowwise().sum(),
        torques(generalised_forces(p, pose, zero, zero, g, nullptr)).rowwise().sum(),
        by_body.col(5),
    };
    for (int i = 0; i < 3; ++i) {
        const double dth = out.dtheta[i];
        out.tau[i] = total[i];
        out.power[i] = total[i] * dth;
        for (int c = 0; c < PM3R_REF_CAUSES; ++c) {
            out.tau_cause[c][i] = by_cause[c][i];
            out.power_cause[c][i] = by_cause[c][i] * dth;
        }
        for (int b = 0; b < PM3R_REF_BODIES; ++b) {
            out.tau_body[b][i] = by_body(i, b);
            out.power_body[b][i] = by_body(i, b) * dth;
        }
    }

    out.kinetic_energy = kin;
    out.potential_energy = potential_energy(p, pose);
    out.external_power = omega.dot((att.R * vec(in.point)).cross(vec(in.force)) + vec(in.moment));
    out.guard = guard_verdict(p, in, out);
    return out;
}

int guard_verdict(const pm3r_ref_params &p, const pm3r_ref_input &in, const pm3r_ref_output &out) {
    if (!finite_input(in)) return PM3R_REF_ERR_NOT_FINITE;
    const pm3r_ref_limits &lim = p.limits;
    for (int k = 0; k < 3; ++k) {
        if (std::fabs(in.phi[k]) > lim.phi_max || std::fabs(in.dphi[k]) > lim.dphi_max ||
            std::fabs(in.ddphi[k]) > lim.ddphi_max || std::fabs(in.dddphi[k]) > lim.dddphi_max ||
            std::fabs(in.force[k]) > lim.force_max || std::fabs(in.moment[k]) > lim.moment_max ||
            std::fabs(in.point[k]) > lim.point_max)
            return PM3R_REF_ERR_INPUT_LIMIT;
    }
    for (int i = 0; i < 3; ++i)
        if (out.q[i] < p.chain[i].stroke_min || out.q[i] > p.chain[i].stroke_max)
            return PM3R_REF_ERR_STROKE;
    if (out.inverse_index < lim.inverse_index_min) return PM3R_REF_ERR_INVERSE_SINGULAR;
    if (out.direct_index < lim.direct_index_min) return PM3R_REF_ERR_DIRECT_SINGULAR;
    return PM3R_REF_OK;
}

}  // namespace pm3r
