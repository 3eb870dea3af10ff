// regressor.cpp: the inverse dynamics in regressor form, its base parameters and their weighted
// least-squares fit (docs/identification.md).
//
// Each body's generalised force in omega-space, sum_b J_b^T W_b (model.cpp), is linear in that
// body's inertial parameters; the columns of G below are those forces per unit parameter, built
// from the same link Jacobians as model.cpp's generalised_forces, and Y = -Jtheta^-T G as there.
// GCC 12 reports "may be used uninitialized" inside Eigen 3.4's dynamic-size triangular and
// self-adjoint products (a known false positive of its inliner); the file's own code is clean.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "model.hpp"

namespace pm3r {
namespace {

const char *const kNames[kIdentParams] = {
    "platform.Ixx", "platform.Ixy", "platform.Ixz", "platform.Iyy", "platform.Iyz", "platform.Izz",
    "chain1.strut_mass", "chain1.strut_first_moment", "chain1.strut_inertia_c", "chain1.slider_mass",
    "chain1.screw_inertia", "chain1.rotor_inertia",
    "chain2.strut_mass", "chain2.strut_first_moment", "chain2.strut_inertia_c", "chain2.slider_mass",
    "chain2.screw_inertia", "chain2.rotor_inertia",
    "chain3.strut_mass", "chain3.strut_first_moment", "chain3.strut_inertia_c", "chain3.slider_mass",
    "chain3.screw_inertia", "chain3.rotor_inertia",
    "chain1.friction_coulomb", "chain1.friction_viscous", "chain2.friction_coulomb",
    "chain2.friction_viscous", "chain3.friction_coulomb", "chain3.friction_viscous",
};

int chain_col(int i, int k) { return PM3R_REF_ID_CHAIN + 6 * i + k; }

// The order in which base_set tries the columns: a column joins the base set when it is not a
// combination of those before it, so the earlier of two merged partners is the one that carries
// the combination (and whose physical value a fit changes, see physical()). Friction and the
// platform first; per chain the rotor before the screw (the rotor is the motor's, the part most
// often unknown), the slider before the strut's mass (the slider carries the fixtures).
std::array<int, kIdentParams> preference() {
    std::array<int, kIdentParams> order{};
    int n = 0;
    for (int j = PM3R_REF_ID_FRICTION; j < kIdentParams; ++j) order[n++] = j;
    for (int j = 0; j < 6; ++j) order[n++] = PM3R_REF_ID_PLATFORM + j;
    for (int i = 0; i < 3; ++i)
        for (int k : {PM3R_REF_ID_ROTOR_INERTIA, PM3R_REF_ID_SLIDER_MASS, PM3R_REF_ID_STRUT_INERTIA_C,
                      PM3R_REF_ID_STRUT_MOMENT, PM3R_REF_ID_STRUT_MASS, PM3R_REF_ID_SCREW_INERTIA})
            order[n++] = chain_col(i, k);
    return order;
}

// Rows of Y at `states` random states that the guard accepts (orientation, rate and
// acceleration each uniform within +-its limit).
Matrix random_stack(const pm3r_ref_params &p, uint64_t seed, int states) {
    if (states < 1) throw ParamError("base parameters: states must be positive");
    Draw draw{seed};
    const pm3r_ref_limits &lim = p.limits;
    Matrix w(3 * states, kIdentParams);
    int found = 0;
    for (long tries = 0; found < states; ++tries) {
        if (tries > 1000L * states)
            throw ParamError("base parameters: too few random states within the limits pass the guard");
        pm3r_ref_input in{};
        for (int k = 0; k < 3; ++k) {
            in.phi[k] = lim.phi_max * (2.0 * draw() - 1.0);
            in.dphi[k] = lim.dphi_max * (2.0 * draw() - 1.0);
            in.ddphi[k] = lim.ddphi_max * (2.0 * draw() - 1.0);
        }
        try {
            if (evaluate(p, PM3R_REF_MAP_EXACT, in).guard != PM3R_REF_OK) continue;
        } catch (const PoseError &) {
            continue;
        }
        w.middleRows(3 * found, 3) = regressor(p, in.phi, in.dphi, in.ddphi);
        ++found;
    }
    return w;
}

// Columns closer than this (relative, on unit columns) to the span of the ones before them are
// taken as combinations of them. Exact merges leave residuals below 1e-14 on the test machines;
// the smallest independent one is 3e-3 (the point-mass combination with the A_i out of plane),
// the others above 5e-2 (docs/identification.md).
constexpr double kRankTol = 1e-9;

// 2-norm condition number of a matrix with unit columns, by the eigenvalues of its normal
// matrix (accurate to the bounds a fit is refused at, far below 1e8).
double condition_of(const Matrix &wn) {
    const Eigen::SelfAdjointEigenSolver<Matrix> eig(wn.transpose() * wn, Eigen::EigenvaluesOnly);
    const double lo = eig.eigenvalues().minCoeff(), hi = eig.eigenvalues().maxCoeff();
    if (!(lo > 0.0)) return INFINITY;
    return std::sqrt(hi / lo);
}

}  // namespace

double column_condition(const Matrix &w) {
    Matrix wn = w;
    for (Eigen::Index k = 0; k < w.cols(); ++k) {
        const double n = w.col(k).norm();
        if (!(n > 0.0)) return INFINITY;
        wn.col(k) /= n;
    }
    return condition_of(wn);
}

namespace {

std::string fmt(double x) {
    std::ostringstream s;
    s.precision(6);
    s << x;
    return s.str();
}

}  // namespace

const char *ident_name(int index) { return index >= 0 && index < kIdentParams ? kNames[index] : nullptr; }

IdentVector ident_vector(const pm3r_ref_params &p) {
    IdentVector v;
    const double(&ip)[3][3] = p.platform_inertia;
    v.head<6>() << ip[0][0], ip[0][1], ip[0][2], ip[1][1], ip[1][2], ip[2][2];
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        v[chain_col(i, PM3R_REF_ID_STRUT_MASS)] = ch.strut_mass;
        v[chain_col(i, PM3R_REF_ID_STRUT_MOMENT)] = ch.strut_mass * ch.strut_com;
        v[chain_col(i, PM3R_REF_ID_STRUT_INERTIA_C)] = ch.strut_inertia_t + ch.strut_mass * ch.strut_com * ch.strut_com;
        v[chain_col(i, PM3R_REF_ID_SLIDER_MASS)] = ch.slider_mass;
        v[chain_col(i, PM3R_REF_ID_SCREW_INERTIA)] = ch.screw_inertia;
        v[chain_col(i, PM3R_REF_ID_ROTOR_INERTIA)] = ch.rotor_inertia;
        v[PM3R_REF_ID_FRICTION + 2 * i] = ch.friction_coulomb;
        v[PM3R_REF_ID_FRICTION + 2 * i + 1] = ch.friction_viscous;
    }
    return v;
}

Regressor regressor(const pm3r_ref_params &p, const double phi[3], const double dphi[3],
                    const double ddphi[3]) {
    for (int k = 0; k < 3; ++k)
        if (!std::isfinite(phi[k]) || !std::isfinite(dphi[k]) || !std::isfinite(ddphi[k]))
            throw PoseError(PM3R_REF_ERR_NOT_FINITE, "state is not finite");
    for (int i = 0; i < 3; ++i)
        if (!(p.chain[i].friction_omega_s > 0.0))
            throw ParamError("chains[" + std::to_string(i) + "].friction.smoothing_speed: must be positive");
    const double zero[3] = {0.0, 0.0, 0.0};
    const Attitude att = attitude(phi, dphi, ddphi, zero, PM3R_REF_MAP_EXACT);
    const Pose pose = pose_at(p, att.R);  // throws at a direct singularity too
    const Vec3 &omega = att.omega, &alpha = att.alpha, g = vec(p.gravity);

    // G: generalised forces (N*m in omega-space) per unit parameter; Y = -Jtheta^-T G.
    Eigen::Matrix<double, 3, kIdentParams> gen = Eigen::Matrix<double, 3, kIdentParams>::Zero();
    // Platform: -(I alpha + omega x I omega), I = R E R^T for each unit component E.
    static const int kPairs[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
    for (int c = 0; c < 6; ++c) {
        Mat3 e = Mat3::Zero();
        e(kPairs[c][0], kPairs[c][1]) = e(kPairs[c][1], kPairs[c][0]) = 1.0;
        const Mat3 ib = pose.R * e * pose.R.transpose();
        gen.col(PM3R_REF_ID_PLATFORM + c) = -(ib * alpha + omega.cross(ib * omega));
    }
    Regressor y = Regressor::Zero();
    Mat3 jtheta = pose.jq;
    for (int i = 0; i < 3; ++i) {
        const pm3r_ref_chain &ch = p.chain[i];
        const Vec3 e = vec(ch.e);
        const Vec3 &r = pose.r[i];
        const double l = ch.strut_length;
        const Vec3 jqi = pose.jq.row(i).transpose();
        const Mat3 ju = -skew(r) - e * jqi.transpose();  // ud = ju omega
        const ChainMotion m = chain_motion(ch, pose, i, omega, alpha);
        // The strut, with C_i's acceleration qdd e and the centre at l_g along w = u/l:
        // J_v^T m (g - a_c) + J_w^T (-I_t alpha_s) with J_v = e Jq_i + (l_g/l) Ju, a_c = qdd e +
        // (l_g/l) udd, J_w^T alpha_s = Ju^T udd / l^2 (Ju^T u = 0, u.udd = -|ud|^2). The axial
        // inertia drops out: omega_s and alpha_s are normal to the strut.
        const Vec3 g_rel = g - m.qdd * e;  // m/s^2, gravity less C_i's acceleration
        gen.col(chain_col(i, PM3R_REF_ID_STRUT_MASS)) = jqi * e.dot(g_rel);
        gen.col(chain_col(i, PM3R_REF_ID_STRUT_MOMENT)) = (ju.transpose() * g_rel - jqi * e.dot(m.udd)) / l;
        gen.col(chain_col(i, PM3R_REF_ID_STRUT_INERTIA_C)) = -(ju.transpose() * m.udd) / (l * l);
        // The slider moves with C_i.
        gen.col(chain_col(i, PM3R_REF_ID_SLIDER_MASS)) = jqi * e.dot(g_rel);
        // Screw and rotor: spin (2 pi/lead) qd about e, moment -I (2 pi/lead) qdd.
        const double ratio = kTwoPi / ch.lead;
        gen.col(chain_col(i, PM3R_REF_ID_SCREW_INERTIA)) = -ratio * ratio * m.qdd * jqi;
        gen.col(chain_col(i, PM3R_REF_ID_ROTOR_INERTIA)) = -ratio * ratio * m.qdd * jqi;
        jtheta.row(i) *= ratio;
        // Friction acts on the shaft against its speed: the motor supplies its opposite.
        const double dtheta = ratio * m.qd;
        y(i, PM3R_REF_ID_FRICTION + 2 * i) = std::tanh(dtheta / ch.friction_omega_s);
        y(i, PM3R_REF_ID_FRICTION + 2 * i + 1) = dtheta;
    }
    const Eigen::PartialPivLU<Mat3> lu(jtheta.transpose());
    y.leftCols<PM3R_REF_ID_FRICTION>() = -lu.solve(gen.leftCols<PM3R_REF_ID_FRICTION>());
    return y;
}

BaseSet base_set(const pm3r_ref_params &p, uint64_t seed, int states) {
    const Matrix w = random_stack(p, seed, states);
    const Vector norms = w.colwise().norm().transpose();
    BaseSet b;
    Matrix kept(w.rows(), 0);
    for (int j : preference()) {
        if (!(norms[j] > 0.0)) continue;  // a parameter the motion never sees
        // Distance of the unit column j from the span of the kept unit columns.
        Vector cj = w.col(j) / norms[j];
        if (kept.cols() > 0) {
            const Eigen::HouseholderQR<Matrix> qr(kept);
            const Matrix q = qr.householderQ() * Matrix::Identity(kept.rows(), kept.cols());
            cj -= q * (q.transpose() * cj);
        }
        if (cj.norm() > kRankTol) {
            b.column.push_back(j);
            kept.conservativeResize(Eigen::NoChange, kept.cols() + 1);
            kept.col(kept.cols() - 1) = w.col(j) / norms[j];
        }
    }
    // Rank check of the whole stack by Eigen's pivoted QR, on unit columns: the greedy pass above
    // must agree with it, else the tolerance sits inside the singular-value gap.
    Matrix wn = w;
    for (int j = 0; j < kIdentParams; ++j)
        if (norms[j] > 0.0) wn.col(j) /= norms[j];
    Eigen::ColPivHouseholderQR<Matrix> full(wn);
    full.setThreshold(kRankTol);
    if (full.rank() != static_cast<Eigen::Index>(b.column.size()))
        throw ParamError("base parameters: the pivoted QR finds rank " + std::to_string(full.rank()) +
                         ", the ordered pass " + std::to_string(b.column.size()) +
                         " (no clear gap in the singular values)");
    const int r = static_cast<int>(b.column.size());
    b.K = Matrix::Zero(r, kIdentParams);
    Matrix wk(w.rows(), r);
    for (int k = 0; k < r; ++k) {
        b.K(k, b.column[k]) = 1.0;
        wk.col(k) = w.col(b.column[k]);
    }
    const Eigen::ColPivHouseholderQR<Matrix> qr(wk);
    for (int j = 0; j < kIdentParams; ++j) {
        if (std::find(b.column.begin(), b.column.end(), j) != b.column.end() || !(norms[j] > 0.0)) continue;
        const Vector beta = qr.solve(w.col(j));
        for (int k = 0; k < r; ++k) {
            // Coefficients that are round-off of an exact zero (relative to the columns' sizes).
            if (std::fabs(beta[k]) * norms[b.column[k]] > 1e-9 * norms[j]) b.K(k, j) = beta[k];
        }
    }
    return b;
}

std::string describe_base(const BaseSet &b) {
    std::ostringstream s;
    for (size_t k = 0; k < b.column.size(); ++k) {
        s << "b" << k + 1 << " = " << kNames[b.column[k]];
        for (int j = 0; j < kIdentParams; ++j) {
            if (j == b.column[k] || b.K(static_cast<Eigen::Index>(k), j) == 0.0) continue;
            const double c = b.K(static_cast<Eigen::Index>(k), j);
            s << (c < 0 ? " - " : " + ");
            if (std::fabs(std::fabs(c) - 1.0) > 1e-12) s << fmt(std::fabs(c)) << " ";
            s << kNames[j];
        }
        s << "\n";
    }
    std::vector<int> unseen;
    for (int j = 0; j < kIdentParams; ++j) {
        bool used = false;
        for (size_t k = 0; k < b.column.size(); ++k) used = used || b.K(static_cast<Eigen::Index>(k), j) != 0.0;
        if (!used) unseen.push_back(j);
    }
    if (!unseen.empty()) {
        s << "not identifiable (never in the torques):";
        for (int j : unseen) s << " " << kNames[j];
        s << "\n";
    }
    return s.str();
}

Fit fit(const pm3r_ref_params &nominal, const double *samples, size_t n, double condition_max) {
    if (samples == nullptr) throw std::invalid_argument("fit: no samples");
    if (!(condition_max > 0.0)) condition_max = kConditionMax;
    Fit f;
    f.base = base_set(nominal);
    const int r = static_cast<int>(f.base.column.size());
    // At least four samples (twelve equations) a base parameter: fewer leave the residual
    // variance, hence the weights and the standard deviations, without meaning.
    if (n < 4 * static_cast<size_t>(r))
        throw std::invalid_argument("fit refused: " + std::to_string(n) + " samples, at least " + std::to_string(4 * r) +
                         " needed (four per base parameter, " + std::to_string(r) + " base parameters)");
    const Eigen::Index rows = 3 * static_cast<Eigen::Index>(n);
    Matrix w(rows, r);
    Vector tau(rows);
    for (size_t s = 0; s < n; ++s) {
        const double *x = samples + 12 * s;
        for (int i = 0; i < 3; ++i)
            if (!std::isfinite(x[9 + i])) throw PoseError(PM3R_REF_ERR_NOT_FINITE, "sample " + std::to_string(s) + ": torque is not finite");
        Regressor y;
        try {
            y = regressor(nominal, x, x + 3, x + 6);
        } catch (const PoseError &e) {
            throw PoseError(e.code, "sample " + std::to_string(s) + ": " + e.what());
        }
        const Eigen::Index row = 3 * static_cast<Eigen::Index>(s);
        for (int k = 0; k < r; ++k) w.block(row, k, 3, 1) = y.col(f.base.column[k]);
        for (int i = 0; i < 3; ++i) tau[row + i] = x[9 + i];
    }
    const auto normalise = [](const Matrix &m, Vector &norms) {
        norms = m.colwise().norm().transpose();
        Matrix out = m;
        for (Eigen::Index k = 0; k < m.cols(); ++k)
            if (norms[k] > 0.0) out.col(k) /= norms[k];
        return out;
    };
    const auto refuse_condition = [&](double c, const char *which) {
        if (c > condition_max)
            throw std::invalid_argument(std::string("fit refused: the ") + which + " condition number " + fmt(c) +
                             " is above the bound " + fmt(condition_max) +
                             ": the motion does not excite every base parameter apart (a richer excitation is needed)");
    };
    // First pass: ordinary least squares, for each motor's residual variance.
    Vector norms;
    const Matrix wn = normalise(w, norms);
    refuse_condition(condition_of(wn), "unweighted");
    const Vector x0 = wn.colPivHouseholderQr().solve(tau);
    const Vector res0 = tau - wn * x0;
    const double dof = static_cast<double>(rows - r);
    double tau_rms_max = 0.0;
    for (int i = 0; i < 3; ++i) {
        double ss = 0.0, tt = 0.0;
        for (size_t s = 0; s < n; ++s) {
            ss += res0[3 * static_cast<Eigen::Index>(s) + i] * res0[3 * static_cast<Eigen::Index>(s) + i];
            tt += tau[3 * static_cast<Eigen::Index>(s) + i] * tau[3 * static_cast<Eigen::Index>(s) + i];
        }
        f.sigma[i] = std::sqrt(3.0 * ss / dof);  // each motor's share of the degrees of freedom
        tau_rms_max = std::max(tau_rms_max, std::sqrt(tt / static_cast<double>(n)));
    }
    if (!(tau_rms_max > 0.0) || !std::isfinite(tau_rms_max))
        throw std::invalid_argument("fit refused: the measured torques are all zero (or too large to square)");
    // Noise-free data leave round-off residuals: a floor keeps the weights finite and alike.
    const double floor = 1e-12 * tau_rms_max + DBL_MIN;
    for (int i = 0; i < 3; ++i) f.sigma[i] = std::max(f.sigma[i], floor);
    // Second pass: each motor's rows divided by its sigma.
    Matrix ww = w;
    Vector tw = tau;
    for (Eigen::Index row = 0; row < rows; ++row) {
        ww.row(row) /= f.sigma[row % 3];
        tw[row] /= f.sigma[row % 3];
    }
    Vector wnorms;
    const Matrix wwn = normalise(ww, wnorms);
    f.condition = condition_of(wwn);
    refuse_condition(f.condition, "weighted");
    f.nominal = f.base.K * ident_vector(nominal);
    // Weighted least squares over the base parameters still free; a parameter whose standard
    // deviation exceeds kHeldRatio of its size is held at its nominal value (its torque moved to
    // the measured side) and the rest fitted again, the worst first, until every free one is
    // determined: the data cannot tell it, and a noise-sized value would only make the machine
    // non-physical. Noise-free data hold none.
    f.estimate = f.nominal;
    f.std_dev = Vector::Zero(r);
    f.held.assign(static_cast<size_t>(r), 0);
    for (;;) {
        std::vector<int> free_cols;
        Vector target = tw;
        for (int k = 0; k < r; ++k) {
            if (f.held[static_cast<size_t>(k)]) target -= ww.col(k) * f.nominal[k];
            else free_cols.push_back(k);
        }
        const int m = static_cast<int>(free_cols.size());
        Matrix a(rows, m);
        Vector an(m);
        for (int c = 0; c < m; ++c) {
            an[c] = wnorms[free_cols[static_cast<size_t>(c)]];
            a.col(c) = wwn.col(free_cols[static_cast<size_t>(c)]);
        }
        const Vector xw = a.colPivHouseholderQr().solve(target);
        const Vector resw = target - a * xw;
        const double s2 = resw.squaredNorm() / static_cast<double>(rows - m);  // 1 when the weights are right
        const Matrix cov = s2 * (a.transpose() * a).ldlt().solve(Matrix::Identity(m, m));
        int worst = -1;
        double worst_ratio = kHeldRatio;
        for (int c = 0; c < m; ++c) {
            const int k = free_cols[static_cast<size_t>(c)];
            f.estimate[k] = xw[c] / an[c];
            f.std_dev[k] = std::sqrt(cov(c, c)) / an[c];
            const double ratio = f.std_dev[k] / (std::fabs(f.nominal[k]) + std::fabs(f.estimate[k]) + DBL_MIN);
            if (ratio > worst_ratio) {
                worst_ratio = ratio;
                worst = k;
            }
        }
        if (worst < 0 || m == 1) break;
        f.held[static_cast<size_t>(worst)] = 1;
        f.estimate[worst] = f.nominal[worst];
    }
    if (!f.estimate.allFinite() || !f.std_dev.allFinite())
        throw std::invalid_argument("fit refused: the least-squares solution is not finite");
    const Vector res = tau - w * f.estimate;
    for (int i = 0; i < 3; ++i) {
        double ss = 0.0;
        for (size_t s = 0; s < n; ++s) ss += res[3 * static_cast<Eigen::Index>(s) + i] * res[3 * static_cast<Eigen::Index>(s) + i];
        f.residual_rms[i] = std::sqrt(ss / static_cast<double>(n));
    }
    f.samples = n;
    return f;
}

pm3r_ref_params physical(const pm3r_ref_params &nominal, const Fit &f, std::array<int, kIdentParams> &identified) {
    const IdentVector pn = ident_vector(nominal);
    IdentVector pp = pn;
    identified.fill(0);
    const int r = static_cast<int>(f.base.column.size());
    if (f.estimate.size() != r) throw ParamError("physical: the fit's estimate does not match its base set");
    for (int k = 0; k < r; ++k) {
        const int c = f.base.column[k];
        // base_k = p_c + sum_{j != c} K_kj p_j: the partners keep their nominal values, p_c takes
        // the rest.
        double partners = 0.0;
        for (int j = 0; j < kIdentParams; ++j)
            if (j != c) partners += f.base.K(k, j) * pn[j];
        pp[c] = (f.estimate[k] - partners) / f.base.K(k, c);
        identified[c] = f.held.empty() || !f.held[static_cast<size_t>(k)] ? 1 : 0;
    }
    const auto refuse = [](const std::string &what, double v) {
        throw ParamError("identified parameters not physical: " + what + " = " + fmt(v));
    };
    pm3r_ref_params out = nominal;
    Mat3 ip;
    ip << pp[0], pp[1], pp[2], pp[1], pp[3], pp[4], pp[2], pp[4], pp[5];
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(ip);
    if (!(eig.eigenvalues().minCoeff() > 0.0))
        refuse("platform inertia's smallest principal moment (kg*m^2; not positive definite)", eig.eigenvalues().minCoeff());
    const Vec3 ev = eig.eigenvalues();
    if (ev[0] + ev[1] < ev[2] * (1.0 - 1e-12))
        refuse("platform inertia's principal moments (triangle inequality), I1 + I2 - I3", ev[0] + ev[1] - ev[2]);
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) out.platform_inertia[a][b] = ip(a, b);
    for (int i = 0; i < 3; ++i) {
        pm3r_ref_chain &ch = out.chain[i];
        const std::string at = "chains[" + std::to_string(i) + "].";
        const double m = pp[chain_col(i, PM3R_REF_ID_STRUT_MASS)];
        const double mlg = pp[chain_col(i, PM3R_REF_ID_STRUT_MOMENT)];
        const double jc = pp[chain_col(i, PM3R_REF_ID_STRUT_INERTIA_C)];
        if (!(m > 0.0)) refuse(at + "strut.mass (kg)", m);
        const double lg = mlg / m;
        if (!(lg > 0.0 && lg < ch.strut_length)) refuse(at + "strut.com (m, must lie on the strut)", lg);
        const double it = jc - m * lg * lg;
        if (!(it > 0.0)) refuse(at + "strut.inertia_transverse (kg*m^2)", it);
        ch.strut_mass = m;
        ch.strut_com = lg;
        ch.strut_inertia_t = it;
        const double sm = pp[chain_col(i, PM3R_REF_ID_SLIDER_MASS)];
        const double js = pp[chain_col(i, PM3R_REF_ID_SCREW_INERTIA)];
        const double jr = pp[chain_col(i, PM3R_REF_ID_ROTOR_INERTIA)];
        if (!(sm > 0.0)) refuse(at + "slider.mass (kg)", sm);
        if (!(js > 0.0)) refuse(at + "screw.inertia (kg*m^2)", js);
        if (!(jr > 0.0)) refuse(at + "motor.rotor_inertia (kg*m^2)", jr);
        ch.slider_mass = sm;
        ch.screw_inertia = js;
        ch.rotor_inertia = jr;
        const double fc = pp[PM3R_REF_ID_FRICTION + 2 * i], fv = pp[PM3R_REF_ID_FRICTION + 2 * i + 1];
        if (!(fc >= 0.0)) refuse(at + "friction.coulomb (N*m)", fc);
        if (!(fv >= 0.0)) refuse(at + "friction.viscous (N*m*s/rad)", fv);
        ch.friction_coulomb = fc;
        ch.friction_viscous = fv;
    }
    check_params(out);
    return out;
}

std::string machine_json(const std::string &nominal_path, const pm3r_ref_params &m) {
    std::ifstream in(nominal_path);
    if (!in) throw ParamError(nominal_path + ": cannot be read");
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception &e) {
        throw ParamError(nominal_path + ": not valid JSON: " + e.what());
    }
    try {
        j["description"] = j.value("description", std::string("machine")) + " (dynamic parameters identified)";
        nlohmann::json &inertia = j.at("platform").at("inertia");
        for (size_t a = 0; a < 3; ++a)
            for (size_t b = 0; b < 3; ++b) inertia.at(a).at(b) = m.platform_inertia[a][b];
        for (size_t i = 0; i < 3; ++i) {
            nlohmann::json &ch = j.at("chains").at(i);
            const pm3r_ref_chain &c = m.chain[i];
            ch.at("strut")["mass"] = c.strut_mass;
            ch.at("strut")["com"] = c.strut_com;
            ch.at("strut")["inertia_transverse"] = c.strut_inertia_t;
            ch.at("slider")["mass"] = c.slider_mass;
            ch.at("screw")["inertia"] = c.screw_inertia;
            ch.at("motor")["rotor_inertia"] = c.rotor_inertia;
            // Files of the format before friction have no such object: nothing to put it in.
            if (ch.contains("friction")) {
                ch.at("friction")["coulomb"] = c.friction_coulomb;
                ch.at("friction")["viscous"] = c.friction_viscous;
            }
        }
    } catch (const nlohmann::json::exception &e) {
        throw ParamError(nominal_path + ": not a machine file: " + e.what());
    }
    std::string text = j.dump(2) + "\n";
    parse_params(text);  // must load as it will be read
    return text;
}

}  // namespace pm3r
