// c_api.cpp: the extern "C" face of the reference (pm3r_ref.h). Exceptions never cross it:
// each call catches, writes the message to err and returns the code.
#include <cmath>
#include <cstdio>
#include <cstring>

#include "excitation.hpp"
#include "model.hpp"
#include "pm3r_ref.h"
#include "simulate.hpp"
#include "trajectory.hpp"

struct pm3r_ref_trajectory {
    std::unique_ptr<pm3r::Trajectory> impl;
};

namespace {

using pm3r::report;

template <class F>
int guarded(char *err, size_t err_len, F &&body) {
    return pm3r::guarded(err, err_len, body, [](const std::exception &e) {
        if (const auto *pose = dynamic_cast<const pm3r::PoseError *>(&e)) return pose->code;
        if (dynamic_cast<const pm3r::TrajectoryError *>(&e) != nullptr) return static_cast<int>(PM3R_REF_ERR_TRAJECTORY);
        return static_cast<int>(PM3R_REF_ERR_ARG);
    });
}

}  // namespace

extern "C" {

size_t pm3r_ref_sizeof_params(void) { return sizeof(pm3r_ref_params); }
size_t pm3r_ref_sizeof_input(void) { return sizeof(pm3r_ref_input); }
size_t pm3r_ref_sizeof_output(void) { return sizeof(pm3r_ref_output); }
size_t pm3r_ref_sizeof_fd_input(void) { return sizeof(pm3r_ref_fd_input); }
size_t pm3r_ref_sizeof_fd_output(void) { return sizeof(pm3r_ref_fd_output); }

int pm3r_ref_params_load(const char *path, pm3r_ref_params *out, char *err, size_t err_len) {
    if (path == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::load_params_file(path); });
}

int pm3r_ref_params_parse(const char *json, pm3r_ref_params *out, char *err, size_t err_len) {
    if (json == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::parse_params(json); });
}

int pm3r_ref_params_check(const pm3r_ref_params *params, char *err, size_t err_len) {
    if (params == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { pm3r::check_params(*params); });
}

int pm3r_ref_evaluate(const pm3r_ref_params *params, int map, const pm3r_ref_input *in,
                      pm3r_ref_output *out, char *err, size_t err_len) {
    if (params == nullptr || in == nullptr || out == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::evaluate(*params, map, *in); });
}

int pm3r_ref_friction(const pm3r_ref_params *params, const double dtheta[3], double tau_friction[3]) {
    if (params == nullptr || dtheta == nullptr || tau_friction == nullptr) return PM3R_REF_ERR_ARG;
    for (int i = 0; i < 3; ++i)
        if (!std::isfinite(dtheta[i])) return PM3R_REF_ERR_NOT_FINITE;
    pm3r::put(pm3r::friction(*params, pm3r::vec(dtheta)), tau_friction);
    return PM3R_REF_OK;
}

int pm3r_ref_forward_dynamics(const pm3r_ref_params *params, int map, const pm3r_ref_fd_input *in,
                              pm3r_ref_fd_output *out, char *err, size_t err_len) {
    if (params == nullptr || in == nullptr || out == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::forward_dynamics(*params, map, *in); });
}

int pm3r_ref_forward_kinematics(const pm3r_ref_params *params, const double q[3],
                                const double phi_start[3], double tol, int max_iter, double phi[3],
                                int *iterations, char *err, size_t err_len) {
    if (params == nullptr || q == nullptr || phi_start == nullptr || phi == nullptr || iterations == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] {
        const pm3r::ForwardKinematics fk =
            pm3r::forward_kinematics(*params, pm3r::vec(q), pm3r::vec(phi_start), tol, max_iter);
        pm3r::put(fk.phi, phi);
        *iterations = fk.iterations;
    });
}

int pm3r_ref_trajectory_count(void) { return pm3r::builtin_count(); }
const char *pm3r_ref_trajectory_name(int index) { return pm3r::builtin_name(index); }
const char *pm3r_ref_trajectory_description(int index) { return pm3r::builtin_description(index); }

int pm3r_ref_trajectory_new(const char *name_or_path, pm3r_ref_trajectory **out, char *err,
                            size_t err_len) {
    if (name_or_path == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    *out = nullptr;
    return guarded(err, err_len, [&] {
        auto t = std::make_unique<pm3r_ref_trajectory>();
        t->impl = pm3r::make_trajectory(name_or_path);
        *out = t.release();
    });
}

void pm3r_ref_trajectory_free(pm3r_ref_trajectory *traj) { delete traj; }

double pm3r_ref_trajectory_duration(const pm3r_ref_trajectory *traj) {
    return traj != nullptr ? traj->impl->duration() : 0.0;
}

int pm3r_ref_trajectory_sample(const pm3r_ref_trajectory *traj, double t, double phi[3],
                               double dphi[3], double ddphi[3], double dddphi[3]) {
    if (traj == nullptr || phi == nullptr || dphi == nullptr || ddphi == nullptr || dddphi == nullptr)
        return PM3R_REF_ERR_ARG;
    traj->impl->at(t, phi, dphi, ddphi, dddphi);
    return PM3R_REF_OK;
}

int pm3r_ref_energy_compute(const double *t, const double *power, const double *tau, size_t n,
                            pm3r_ref_energy *out) {
    if (t == nullptr || power == nullptr || tau == nullptr || out == nullptr || n == 0)
        return PM3R_REF_ERR_ARG;
    *out = pm3r::energy(std::vector<double>(t, t + n), std::vector<double>(power, power + 3 * n),
                        std::vector<double>(tau, tau + 3 * n));
    return PM3R_REF_OK;
}

// Identification (regressor.cpp, excitation.cpp).
static_assert(sizeof(pm3r_ref_id_sample) == 12 * sizeof(double), "fit reads samples as rows of 12 doubles");

const char *pm3r_ref_id_name(int index) { return pm3r::ident_name(index); }

int pm3r_ref_id_vector(const pm3r_ref_params *params, double p[PM3R_REF_ID_PARAMS]) {
    if (params == nullptr || p == nullptr) return PM3R_REF_ERR_ARG;
    const pm3r::IdentVector v = pm3r::ident_vector(*params);
    for (int j = 0; j < PM3R_REF_ID_PARAMS; ++j) p[j] = v[j];
    return PM3R_REF_OK;
}

int pm3r_ref_id_regressor(const pm3r_ref_params *params, const double phi[3], const double dphi[3],
                          const double ddphi[3], double y[3][PM3R_REF_ID_PARAMS], char *err,
                          size_t err_len) {
    if (params == nullptr || phi == nullptr || dphi == nullptr || ddphi == nullptr || y == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] {
        const pm3r::Regressor r = pm3r::regressor(*params, phi, dphi, ddphi);
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < PM3R_REF_ID_PARAMS; ++j) y[i][j] = r(i, j);
    });
}

static void put_base(const pm3r::BaseSet &b, pm3r_ref_id_base *out) {
    *out = pm3r_ref_id_base{};
    out->rank = static_cast<int>(b.column.size());
    for (int k = 0; k < out->rank; ++k) {
        out->column[k] = b.column[static_cast<size_t>(k)];
        for (int j = 0; j < PM3R_REF_ID_PARAMS; ++j) out->combination[k][j] = b.K(k, j);
    }
}

static pm3r::BaseSet get_base(const pm3r_ref_id_base &in) {
    if (in.rank < 1 || in.rank > PM3R_REF_ID_PARAMS) throw std::invalid_argument("base: rank out of range");
    pm3r::BaseSet b;
    b.K = pm3r::Matrix::Zero(in.rank, PM3R_REF_ID_PARAMS);
    for (int k = 0; k < in.rank; ++k) {
        if (in.column[k] < 0 || in.column[k] >= PM3R_REF_ID_PARAMS) throw std::invalid_argument("base: column out of range");
        b.column.push_back(in.column[k]);
        for (int j = 0; j < PM3R_REF_ID_PARAMS; ++j) b.K(k, j) = in.combination[k][j];
        if (b.K(k, in.column[k]) != 1.0) throw std::invalid_argument("base: a base parameter must hold its own column once");
    }
    return b;
}

int pm3r_ref_id_base_find(const pm3r_ref_params *params, unsigned long long seed, int states,
                     pm3r_ref_id_base *out, char *err, size_t err_len) {
    if (params == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { put_base(pm3r::base_set(*params, seed, states), out); });
}

int pm3r_ref_id_base_describe(const pm3r_ref_id_base *base, char *text, size_t text_len) {
    if (base == nullptr) return PM3R_REF_ERR_ARG;
    try {
        const std::string s = pm3r::describe_base(get_base(*base));
        if (text != nullptr && text_len > 0) std::snprintf(text, text_len, "%s", s.c_str());
        return static_cast<int>(s.size());
    } catch (const std::exception &) {
        return PM3R_REF_ERR_ARG;
    }
}

static pm3r::Fit get_fit(const pm3r_ref_id_fit &in) {
    pm3r::Fit f;
    f.base = get_base(in.base);
    const int r = in.base.rank;
    f.estimate = Eigen::Map<const pm3r::Vector>(in.estimate, r);
    f.std_dev = Eigen::Map<const pm3r::Vector>(in.std_dev, r);
    f.nominal = Eigen::Map<const pm3r::Vector>(in.nominal, r);
    f.held.assign(in.held, in.held + r);
    f.condition = in.condition;
    f.samples = in.samples;
    return f;
}

int pm3r_ref_id_fit_run(const pm3r_ref_params *nominal, const pm3r_ref_id_sample *samples, size_t n,
                    double condition_max, pm3r_ref_id_fit *out, char *err, size_t err_len) {
    if (nominal == nullptr || samples == nullptr || out == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] {
        const pm3r::Fit f = pm3r::fit(*nominal, &samples[0].phi[0], n, condition_max);
        pm3r_ref_id_fit o{};
        put_base(f.base, &o.base);
        for (int k = 0; k < o.base.rank; ++k) {
            o.estimate[k] = f.estimate[k];
            o.std_dev[k] = f.std_dev[k];
            o.nominal[k] = f.nominal[k];
            o.held[k] = f.held[static_cast<size_t>(k)];
        }
        o.condition = f.condition;
        for (int i = 0; i < 3; ++i) {
            o.residual_rms[i] = f.residual_rms[static_cast<size_t>(i)];
            o.sigma[i] = f.sigma[static_cast<size_t>(i)];
        }
        o.samples = f.samples;
        *out = o;
    });
}

int pm3r_ref_id_physical(const pm3r_ref_params *nominal, const pm3r_ref_id_fit *fit,
                         pm3r_ref_params *out, int identified[PM3R_REF_ID_PARAMS], char *err,
                         size_t err_len) {
    if (nominal == nullptr || fit == nullptr || out == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] {
        std::array<int, PM3R_REF_ID_PARAMS> which{};
        const pm3r_ref_params p = pm3r::physical(*nominal, get_fit(*fit), which);
        *out = p;
        if (identified != nullptr)
            for (int j = 0; j < PM3R_REF_ID_PARAMS; ++j) identified[j] = which[static_cast<size_t>(j)];
    });
}

int pm3r_ref_id_write_machine(const char *nominal_path, const pm3r_ref_params *machine,
                              const char *out_path, char *err, size_t err_len) {
    if (nominal_path == nullptr || machine == nullptr || out_path == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    std::string text;
    const int rc = guarded(err, err_len, [&] { text = pm3r::machine_json(nominal_path, *machine); });
    if (rc != PM3R_REF_OK) return rc;
    std::FILE *f = std::fopen(out_path, "w");
    if (f == nullptr) return report(err, err_len, PM3R_REF_ERR_IO, (std::string(out_path) + ": cannot be written").c_str());
    const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
    if (std::fclose(f) != 0 || !ok) return report(err, err_len, PM3R_REF_ERR_IO, (std::string(out_path) + ": write failed").c_str());
    return PM3R_REF_OK;
}

int pm3r_ref_excitation_new(const pm3r_ref_params *params, const pm3r_ref_excitation_options *opt,
                            pm3r_ref_trajectory **out, double *condition, char *err, size_t err_len) {
    if (params == nullptr || opt == nullptr || out == nullptr)
        return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    *out = nullptr;
    return guarded(err, err_len, [&] {
        pm3r::ExcitationOptions o;
        if (opt->period > 0.0) o.period = opt->period;
        if (opt->harmonics > 0) o.harmonics = opt->harmonics;
        if (opt->evaluations > 0) o.evaluations = opt->evaluations;
        o.seed = opt->seed;
        pm3r::Excitation e = pm3r::design_excitation(*params, o);
        auto t = std::make_unique<pm3r_ref_trajectory>();
        t->impl = std::move(e.trajectory);
        if (condition != nullptr) *condition = e.condition;
        *out = t.release();
    });
}

}  // extern "C"
