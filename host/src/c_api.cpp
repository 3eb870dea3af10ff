// c_api.cpp: the extern "C" face of the reference (pm3r_ref.h). Exceptions never cross it:
// each call catches, writes the message to err and returns the code.
#include <cmath>
#include <cstdio>
#include <cstring>

#include "model.hpp"
#include "pm3r_ref.h"
#include "simulate.hpp"
#include "trajectory.hpp"

struct pm3r_ref_trajectory {
    std::unique_ptr<pm3r::Trajectory> impl;
};

namespace {

int report(char *err, size_t err_len, int code, const char *what) {
    if (err != nullptr && err_len > 0) std::snprintf(err, err_len, "%s", what);
    return code;
}

template <class F>
int guarded(char *err, size_t err_len, F &&body) {
    try {
        body();
        return report(err, err_len, PM3R_REF_OK, "");
    } catch (const pm3r::ParamError &e) {
        return report(err, err_len, PM3R_REF_ERR_PARAM, e.what());
    } catch (const pm3r::PoseError &e) {
        return report(err, err_len, e.code, e.what());
    } catch (const pm3r::TrajectoryError &e) {
        return report(err, err_len, PM3R_REF_ERR_TRAJECTORY, e.what());
    } catch (const std::exception &e) {
        return report(err, err_len, PM3R_REF_ERR_ARG, e.what());
    }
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

}  // extern "C"
