// cli.cpp: pm3r-ref, the reference model's command line.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <new>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "excitation.hpp"
#include "model.hpp"
#include "simulate.hpp"
#include "trajectory.hpp"

namespace {

const char *kUsage =
    "usage: pm3r-ref COMMAND [OPTIONS]\n"
    "\n"
    "The pm3r reference model (double precision, Eigen): inverse kinematics and virtual-work\n"
    "feedforward torques of the three-chain rotary table. SI units throughout.\n"
    "\n"
    "commands:\n"
    "  simulate       sample a trajectory at a fixed rate, write the results table (CSV)\n"
    "  pose           evaluate the model at one orientation and print it\n"
    "  forward        forward dynamics: the accelerations the motor torques give at one state\n"
    "  fk             forward kinematics: the orientation of given slider positions\n"
    "  check-params   check a machine parameter file\n"
    "  trajectories   list the built-in trajectories\n"
    "  excitation     design an excitation trajectory for identification (CSV trajectory file)\n"
    "  base-params    print a machine's base parameters (identification)\n"
    "\n"
    "Run 'pm3r-ref COMMAND --help' for a command's options.\n";

const char *kSimulateUsage =
    "usage: pm3r-ref simulate --params FILE --trajectory NAME|FILE --out results.csv\n"
    "                         [--duration S] [--rate HZ] [--summary energy.json] [--map exact|paper]\n"
    "                         [--force FX,FY,FZ] [--point PX,PY,PZ] [--moment MX,MY,MZ]\n"
    "\n"
    "  --params FILE      machine parameters (JSON; host/params/default.json is the default machine)\n"
    "  --trajectory T     a built-in name (pm3r-ref trajectories) or a CSV file with columns\n"
    "                     t,phi_x,phi_y,phi_z,dphi_x..z,ddphi_x..z,dddphi_x..z (rad, s)\n"
    "  --duration S       seconds to simulate (default: the trajectory's own length)\n"
    "  --rate HZ          samples per second (default 1000)\n"
    "  --out FILE         results table, one row a sample, SI units\n"
    "  --summary FILE     energy summary per motor (JSON), also printed\n"
    "  --map M            angular-velocity map: exact (default) or paper (Eq. 2, omega = dphi)\n"
    "  --force, --point, --moment\n"
    "                     a constant external wrench: force (N, base frame) at a point (m, platform\n"
    "                     frame, from O') and a moment (N*m, base frame)\n"
    "\n"
    "The run stops, with the time and the reason, at the first sample the guard refuses\n"
    "(stroke, singularity index below its threshold, input beyond its limit): the rows before\n"
    "it are written, the table ends with '# stopped: t = T s: REASON', the summary says it in\n"
    "\"stopped\" (null for a complete run), and the exit status is 1.\n";

const char *kPoseUsage =
    "usage: pm3r-ref pose --params FILE --phi X,Y,Z [--dphi X,Y,Z] [--ddphi X,Y,Z] [--dddphi X,Y,Z]\n"
    "                     [--map exact|paper]\n"
    "Prints q, qd, qdd, qddd, the indices, the guard verdict and the torques with their parts.\n";

const char *kForwardUsage =
    "usage: pm3r-ref forward --params FILE --phi X,Y,Z [--dphi X,Y,Z] [--tau T1,T2,T3] [--no-friction 1]\n"
    "                        [--map exact|paper] [--force FX,FY,FZ] [--point PX,PY,PZ] [--moment MX,MY,MZ]\n"
    "Prints ddphi (rad/s^2), alpha, the motor speeds, the friction torques, K, U and the condition\n"
    "number of tau = A alpha + b (docs/dynamics.md). tau (N*m) at the motor shafts, default 0;\n"
    "the machine's friction acts unless --no-friction 1.\n";

const char *kFkUsage =
    "usage: pm3r-ref fk --params FILE --q Q1,Q2,Q3 [--start X,Y,Z] [--tol M] [--max-iter N]\n"
    "Newton-Raphson from --start (default: the machine's home) until max |q(phi) - q| <= tol\n"
    "(default 1e-15 m) within max-iter iterations (default 50); prints phi and the iterations.\n";

struct Args {
    std::map<std::string, std::string> opt;
    bool help = false;
};

Args parse(int argc, char **argv, int first, const std::vector<std::string> &known) {
    Args a;
    for (int k = first; k < argc; ++k) {
        const std::string s = argv[k];
        if (s == "--help" || s == "-h") {
            a.help = true;
            continue;
        }
        bool ok = false;
        for (const auto &name : known) ok = ok || s == "--" + name;
        if (!ok) throw std::runtime_error("unknown option '" + s + "'");
        if (k + 1 >= argc) throw std::runtime_error(s + " needs a value");
        a.opt[s.substr(2)] = argv[++k];
    }
    return a;
}

double number(const std::string &name, const std::string &text) {
    char *end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || !std::isfinite(v))
        throw std::runtime_error("--" + name + " needs a number, got '" + text + "'");
    return v;
}

void triple(const Args &a, const std::string &name, double out[3]) {
    const auto it = a.opt.find(name);
    if (it == a.opt.end()) return;
    std::stringstream ss(it->second);
    std::string cell;
    int k = 0;
    while (std::getline(ss, cell, ',')) {
        if (k == 3) break;
        out[k++] = number(name, cell);
    }
    if (k != 3 || ss.rdbuf()->in_avail() != 0) throw std::runtime_error("--" + name + " needs three comma-separated numbers");
}

// One line per vector: its name left-aligned in `width` columns, then its three components.
void print_rows(int width, std::initializer_list<std::pair<const char *, const double *>> rows) {
    for (const auto &r : rows) std::printf("%-*s % .10e % .10e % .10e\n", width, r.first, r.second[0], r.second[1], r.second[2]);
}

// triple() for each option named, in order.
void triples(const Args &a, std::initializer_list<std::pair<const char *, double *>> options) {
    for (const auto &o : options) triple(a, o.first, o.second);
}

int map_of(const Args &a) {
    const auto it = a.opt.find("map");
    if (it == a.opt.end() || it->second == "exact") return PM3R_REF_MAP_EXACT;
    if (it->second == "paper") return PM3R_REF_MAP_PAPER;
    throw std::runtime_error("--map is exact or paper, got '" + it->second + "'");
}

// What each numeric option may be: the table the check and the help's bounds section both read.
struct Bound {
    const char *name;
    double lo, hi;
    bool lo_open, whole;
    const char *unit, *why;
};

// Samples and rows a command makes at most: simulate holds every sample (about 1 kB) in memory
// before it writes the table, excitation writes a row of 13 numbers each.
constexpr double kRowsMax = 1e6;

const Bound kSimulateBounds[] = {
    {"rate", 0.0, 1e6, true, false, "Hz", "a sample per microsecond at most"},
    {"duration", 0.0, 1e6, true, false, "s", "and rate * duration at most 1e6 samples, held in memory"},
};
const Bound kFkBounds[] = {
    {"tol", 0.0, 1.0, false, false, "m", "0 runs every iteration; a metre is the whole stroke"},
    {"max-iter", 0.0, 1e6, false, true, "", "Newton-Raphson converges in a few or not at all"},
};
const Bound kExcitationBounds[] = {
    {"duration", 0.1, 600.0, false, false, "s", "the excitation's period"},
    {"seed", 1.0, 1e12, false, true, "", "any start; whole numbers up to 1e12"},
    {"harmonics", 3.0, 20.0, false, true, "", "fewer cannot excite every base parameter"},
    {"evaluations", 1.0, 1e5, false, true, "", "each evaluation samples the regressor 100 times"},
    {"rate", 0.0, 1e6, true, false, "Hz", "and rate * duration at most 1e6 rows"},
};

template <size_t N> const Bound &bound_of(const Bound (&table)[N], const std::string &name) {
    for (const Bound &b : table)
        if (name == b.name) return b;
    throw std::logic_error("no bound for --" + name);
}

std::string bound_text(const Bound &b) {
    std::ostringstream m;
    m << b.lo << (b.lo_open ? " < " : " <= ") << "value <= " << b.hi << (b.unit[0] ? " " : "") << b.unit;
    if (b.whole) m << ", whole";
    return m.str();
}

template <size_t N> void print_bounds(const Bound (&table)[N]) {
    std::fputs("\nbounds (checked before anything is read or written):\n", stdout);
    for (const Bound &b : table)
        std::printf("  --%-12s %s (%s)\n", b.name, bound_text(b).c_str(), b.why);
}

// --help: prints the usage (and the bounds table, if given) and says so.
bool help(const Args &a, const char *usage) {
    if (a.help) std::fputs(usage, stdout);
    return a.help;
}
template <size_t N> bool help(const Args &a, const char *usage, const Bound (&bounds)[N]) {
    if (a.help) {
        std::fputs(usage, stdout);
        print_bounds(bounds);
    }
    return a.help;
}

double number(const std::string &name, const std::string &text);

// The option's value if given (else fallback), within the table's bound for it.
template <size_t N> double bounded(const Args &a, const Bound (&table)[N], const std::string &name, double fallback) {
    const auto it = a.opt.find(name);
    if (it == a.opt.end()) return fallback;
    const Bound &b = bound_of(table, name);
    const double v = number(name, it->second);
    const bool low_ok = b.lo_open ? v > b.lo : v >= b.lo;
    if (!low_ok || v > b.hi || (b.whole && v != std::floor(v)))
        throw std::runtime_error("--" + name + " " + it->second + ": outside " + bound_text(b) + " (" + b.why + ")");
    return v;
}

void check_rows(double duration, double rate, const char *what) {
    if (duration * rate + 1.0 > kRowsMax) {
        std::ostringstream m;
        m << duration << " s at " << rate << " Hz is more than the " << kRowsMax << " " << what
          << " a run makes: a shorter --duration or a lower --rate";
        throw std::runtime_error(m.str());
    }
}

const std::string &required(const Args &a, const std::string &name) {
    const auto it = a.opt.find(name);
    if (it == a.opt.end()) throw std::runtime_error("--" + name + " is required");
    return it->second;
}

// Columns of the results table: name, then a getter from one sample for motor i (or none).
// The results table; a run the guard stopped ends with one comment line that says where and why
// ("# stopped: t = T s: REASON"), after the last row it kept.
void write_csv(const std::string &path, const std::vector<pm3r::Sample> &rows, const pm3r::Stop &stop) {
    std::FILE *f = std::fopen(path.c_str(), "w");
    if (f == nullptr) throw std::runtime_error(path + ": cannot be written");
    static const char *cause[PM3R_REF_CAUSES] = {"acc", "vel", "grav", "ext"};
    // The body split without the external part: it is tau_ext, written with the causes.
    static const char *body[PM3R_REF_BODIES - 1] = {"platform", "strut", "slider", "screw", "rotor"};
    std::vector<std::string> head = {"t", "phi_x", "phi_y", "phi_z", "dphi_x", "dphi_y", "dphi_z",
                                     "ddphi_x", "ddphi_y", "ddphi_z", "dddphi_x", "dddphi_y", "dddphi_z"};
    const auto per_motor = [&](const std::string &name) {
        for (int i = 1; i <= 3; ++i) head.push_back(name + "_" + std::to_string(i));
    };
    for (const char *n : {"q", "qd", "qdd", "qddd", "theta", "dtheta", "tau"}) per_motor(n);
    for (const char *c : cause) per_motor(std::string("tau_") + c);
    for (int b = 0; b < PM3R_REF_BODIES - 1; ++b) per_motor(std::string("tau_") + body[b]);
    per_motor("P");
    for (const char *c : cause) per_motor(std::string("P_") + c);
    for (int b = 0; b < PM3R_REF_BODIES - 1; ++b) per_motor(std::string("P_") + body[b]);
    for (const char *n : {"inverse_index", "direct_index", "jq_condition", "K", "U", "P_wrench"}) head.push_back(n);
    for (size_t c = 0; c < head.size(); ++c) std::fprintf(f, "%s%s", c ? "," : "", head[c].c_str());
    std::fputc('\n', f);
    for (const auto &s : rows) {
        const pm3r_ref_output &o = s.out;
        std::vector<double> v = {s.t};
        for (const double *a : {s.in.phi, s.in.dphi, s.in.ddphi, s.in.dddphi}) v.insert(v.end(), a, a + 3);
        for (const double *a : {o.q, o.qd, o.qdd, o.qddd, o.theta, o.dtheta, o.tau}) v.insert(v.end(), a, a + 3);
        for (int c = 0; c < PM3R_REF_CAUSES; ++c) v.insert(v.end(), o.tau_cause[c], o.tau_cause[c] + 3);
        // tau_ext is the same in both splits, so the body split writes its five bodies only.
        for (int b = 0; b < PM3R_REF_BODIES - 1; ++b) v.insert(v.end(), o.tau_body[b], o.tau_body[b] + 3);
        v.insert(v.end(), o.power, o.power + 3);
        for (int c = 0; c < PM3R_REF_CAUSES; ++c) v.insert(v.end(), o.power_cause[c], o.power_cause[c] + 3);
        for (int b = 0; b < PM3R_REF_BODIES - 1; ++b) v.insert(v.end(), o.power_body[b], o.power_body[b] + 3);
        for (double x : {o.inverse_index, o.direct_index, o.jq_condition, o.kinetic_energy, o.potential_energy, o.external_power})
            v.push_back(x);
        for (size_t c = 0; c < v.size(); ++c) std::fprintf(f, "%s%.17g", c ? "," : "", v[c]);
        std::fputc('\n', f);
    }
    if (stop.stopped) std::fprintf(f, "# stopped: t = %.17g s: %s\n", stop.t, stop.reason.c_str());
    if (std::fclose(f) != 0) throw std::runtime_error(path + ": write failed");
}

// A JSON string's body: quotes and backslashes escaped, control characters as spaces.
std::string json_text(const std::string &s) {
    std::string r;
    for (char c : s) {
        if (c == '"' || c == '\\') r += '\\';
        r += static_cast<unsigned char>(c) < 0x20 ? ' ' : c;
    }
    return r;
}

int cmd_simulate(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params", "trajectory", "duration", "rate", "out", "summary", "map", "force", "point", "moment"});
    if (help(a, kSimulateUsage, kSimulateBounds)) return 0;
    const double rate = bounded(a, kSimulateBounds, "rate", 1000.0);
    const double given_duration = bounded(a, kSimulateBounds, "duration", 0.0);
    if (given_duration > 0.0) check_rows(given_duration, rate, "samples");
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    const std::string tname = required(a, "trajectory");
    const auto traj = pm3r::make_trajectory(tname);
    const std::string out = required(a, "out");
    const double duration = given_duration > 0.0 ? given_duration : traj->duration();
    check_rows(duration, rate, "samples");
    pm3r_ref_input wrench{};
    triples(a, {{"force", wrench.force}, {"point", wrench.point}, {"moment", wrench.moment}});
    const pm3r::Simulation sim = pm3r::simulate(p, *traj, map_of(a), duration, rate, wrench);
    const auto &rows = sim.rows;
    write_csv(out, rows, sim.stop);

    std::vector<double> t, power, tau;
    for (const auto &s : rows) {
        t.push_back(s.t);
        power.insert(power.end(), s.out.power, s.out.power + 3);
        tau.insert(tau.end(), s.out.tau, s.out.tau + 3);
    }
    const pm3r_ref_energy e = pm3r::energy(t, power, tau);
    std::printf("%s: %zu samples at %g Hz over %g s -> %s\n", tname.c_str(), rows.size(), rate, duration, out.c_str());
    std::printf("motor  work [J]  no-regen [J]  peak tau [N*m]  rms tau [N*m]  peak P [W]  peak/rated\n");
    for (int i = 0; i < 3; ++i)
        std::printf("%5d  %8.4f  %12.4f  %14.4f  %13.4f  %10.3f  %9.3f\n", i + 1, e.work[i], e.work_no_regen[i],
                    e.tau_peak[i], e.tau_rms[i], e.power_peak[i], e.tau_peak[i] / p.chain[i].torque_peak);
    if (a.opt.count("summary")) {
        const std::string path = a.opt.at("summary");
        std::FILE *f = std::fopen(path.c_str(), "w");
        if (f == nullptr) throw std::runtime_error(path + ": cannot be written");
        std::fprintf(f, "{\n  \"trajectory\": \"%s\",\n  \"duration_s\": %.17g,\n  \"rate_Hz\": %.17g,\n"
                        "  \"samples\": %zu,\n  \"quadrature\": \"trapezoid\",\n  \"motors\": [\n",
                     tname.c_str(), duration, rate, rows.size());
        for (int i = 0; i < 3; ++i)
            std::fprintf(f, "    {\"motor\": %d, \"work_J\": %.17g, \"work_no_regen_J\": %.17g, \"tau_peak_Nm\": %.17g, "
                            "\"tau_rms_Nm\": %.17g, \"power_peak_W\": %.17g, \"torque_peak_rated_Nm\": %.17g, "
                            "\"torque_continuous_rated_Nm\": %.17g}%s\n",
                         i + 1, e.work[i], e.work_no_regen[i], e.tau_peak[i], e.tau_rms[i], e.power_peak[i],
                         p.chain[i].torque_peak, p.chain[i].torque_continuous, i < 2 ? "," : "");
        std::fprintf(f, "  ],\n");
        if (sim.stop.stopped)
            std::fprintf(f, "  \"stopped\": {\"t_s\": %.17g, \"reason\": \"%s\"}\n}\n", sim.stop.t,
                         json_text(sim.stop.reason).c_str());
        else
            std::fprintf(f, "  \"stopped\": null\n}\n");
        if (std::fclose(f) != 0) throw std::runtime_error(path + ": write failed");
    }
    if (sim.stop.stopped) {
        std::fprintf(stderr, "pm3r-ref simulate: t = %g s: stopped: %s (the %zu rows before it are in %s)\n",
                     sim.stop.t, sim.stop.reason.c_str(), rows.size(), out.c_str());
        return 1;
    }
    return 0;
}

int cmd_pose(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params", "phi", "dphi", "ddphi", "dddphi", "map"});
    if (help(a, kPoseUsage)) return 0;
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    pm3r_ref_input in{};
    required(a, "phi");
    triples(a, {{"phi", in.phi}, {"dphi", in.dphi}, {"ddphi", in.ddphi}, {"dddphi", in.dddphi}});
    const pm3r_ref_output o = pm3r::evaluate(p, map_of(a), in);
    print_rows(14, {{"q [m]", o.q}, {"qd [m/s]", o.qd}, {"qdd [m/s^2]", o.qdd}, {"qddd [m/s^3]", o.qddd},
                    {"tau [N*m]", o.tau}});
    static const char *cause[] = {"tau_acc", "tau_vel", "tau_grav", "tau_ext"};
    for (int c = 0; c < PM3R_REF_CAUSES; ++c) print_rows(14, {{cause[c], o.tau_cause[c]}});
    static const char *body[] = {"tau_platform", "tau_strut", "tau_slider", "tau_screw", "tau_rotor", "tau_extbody"};
    for (int b = 0; b < PM3R_REF_BODIES; ++b) print_rows(14, {{body[b], o.tau_body[b]}});
    std::printf("inverse_index  %.10f\ndirect_index   %.10f\njq_condition   %.6f\nguard          %s\n",
                o.inverse_index, o.direct_index, o.jq_condition,
                o.guard == 0 ? "accepts" : pm3r::verdict_text(p, o, o.guard).c_str());
    return 0;
}

int cmd_forward(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params", "phi", "dphi", "tau", "no-friction", "map", "force", "point", "moment"});
    if (help(a, kForwardUsage)) return 0;
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    pm3r_ref_fd_input in{};
    required(a, "phi");
    triples(a, {{"phi", in.phi}, {"dphi", in.dphi}, {"tau", in.tau}, {"force", in.force}, {"point", in.point},
                {"moment", in.moment}});
    in.friction = 1;
    if (a.opt.count("no-friction")) {
        const std::string &v = a.opt.at("no-friction");
        if (v != "0" && v != "1") throw std::runtime_error("--no-friction is 0 or 1, got '" + v + "'");
        in.friction = v == "1" ? 0 : 1;
    }
    const pm3r_ref_fd_output o = pm3r::forward_dynamics(p, map_of(a), in);
    print_rows(20, {{"ddphi [rad/s^2]", o.ddphi}, {"alpha [rad/s^2]", o.alpha}, {"omega [rad/s]", o.omega},
                    {"q [m]", o.q}, {"dtheta [rad/s]", o.dtheta}, {"tau_friction [N*m]", o.tau_friction}});
    std::printf("K [J]                % .10e\nU [J]                % .10e\n", o.kinetic_energy, o.potential_energy);
    std::printf("inverse_index        %.10f\ndirect_index         %.10f\na_condition          %.6f\n",
                o.inverse_index, o.direct_index, o.a_condition);
    return 0;
}

int cmd_fk(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params", "q", "start", "tol", "max-iter"});
    if (help(a, kFkUsage, kFkBounds)) return 0;
    const double tol = bounded(a, kFkBounds, "tol", 1e-15);
    const double max_iter = bounded(a, kFkBounds, "max-iter", 50.0);
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    double q[3], start[3] = {p.home[0], p.home[1], p.home[2]};
    required(a, "q");
    triple(a, "q", q);
    triple(a, "start", start);
    const pm3r::ForwardKinematics fk = pm3r::forward_kinematics(p, pm3r::vec(q), pm3r::vec(start), tol, int(max_iter));
    std::printf("phi [rad]   % .15e % .15e % .15e\niterations  %d\n", fk.phi[0], fk.phi[1], fk.phi[2], fk.iterations);
    return 0;
}

const char *kExcitationUsage =
    "usage: pm3r-ref excitation --params FILE --out traj.csv [--duration S] [--seed N]\n"
    "                           [--harmonics L] [--evaluations N] [--rate HZ]\n"
    "\n"
    "A finite Fourier series per axis (L harmonics of 1/S Hz, default 5 of 0.2 Hz), at rest at\n"
    "home at both ends, within the machine's limits, strokes, guard thresholds and motor peak\n"
    "torques, its coefficients chosen (Nelder-Mead, at most N evaluations, default 3000, from a\n"
    "start drawn with seed N, default 1) to minimise the condition number of the stacked base\n"
    "regressor. Writes the trajectory file (rows at HZ, default 1000) and prints the condition\n"
    "number of the base regressor stacked at 1 kHz along it.\n";

int cmd_excitation(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params", "out", "duration", "seed", "harmonics", "evaluations", "rate"});
    if (help(a, kExcitationUsage, kExcitationBounds)) return 0;
    pm3r::ExcitationOptions o;
    o.period = bounded(a, kExcitationBounds, "duration", o.period);
    o.seed = static_cast<uint64_t>(bounded(a, kExcitationBounds, "seed", static_cast<double>(o.seed)));
    o.harmonics = static_cast<int>(bounded(a, kExcitationBounds, "harmonics", o.harmonics));
    o.evaluations = static_cast<int>(bounded(a, kExcitationBounds, "evaluations", o.evaluations));
    const double rate = bounded(a, kExcitationBounds, "rate", 1000.0);
    check_rows(o.period, rate, "rows");
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    const std::string out = required(a, "out");
    const pm3r::Excitation e = pm3r::design_excitation(p, o);
    const long n = static_cast<long>(std::ceil(o.period * rate - 1e-9));
    std::FILE *f = std::fopen(out.c_str(), "w");
    if (f == nullptr) throw std::runtime_error(out + ": cannot be written");
    std::fputs("t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,dddphi_x,dddphi_y,dddphi_z\n", f);
    for (long s = 0; s <= n; ++s) {
        const double t = o.period * static_cast<double>(s) / static_cast<double>(n);
        double d[4][3];
        e.trajectory->at(t, d[0], d[1], d[2], d[3]);
        std::fprintf(f, "%.17g", t);
        for (int m = 0; m < 4; ++m)
            for (int k = 0; k < 3; ++k) std::fprintf(f, ",%.17g", d[m][k]);
        std::fputc('\n', f);
    }
    if (std::fclose(f) != 0) throw std::runtime_error(out + ": write failed");
    std::printf("excitation: %d harmonics of %g Hz over %g s, %d evaluations -> %s\n", e.trajectory->harmonics(),
                1.0 / o.period, o.period, e.evaluations, out.c_str());
    std::printf("condition number %.6g (base regressor, columns normalised, stacked at 1 kHz)\n", e.condition);
    return 0;
}

int cmd_base_params(int argc, char **argv) {
    const Args a = parse(argc, argv, 2, {"params"});
    if (a.help) {
        std::fputs("usage: pm3r-ref base-params --params FILE\n"
                   "The base parameters of the machine's regressor: each a parameter of its own or a\n"
                   "combination (docs/identification.md), with the nominal value.\n", stdout);
        return 0;
    }
    const pm3r_ref_params p = pm3r::load_params_file(required(a, "params"));
    const pm3r::BaseSet b = pm3r::base_set(p);
    const pm3r::Vector nominal = b.K * pm3r::ident_vector(p);
    std::printf("%zu base parameters of %d\n", b.column.size(), pm3r::kIdentParams);
    std::stringstream ss(pm3r::describe_base(b));
    std::string line;
    for (size_t k = 0; std::getline(ss, line); ++k)
        if (k < b.column.size()) std::printf("%-100s nominal %.6g\n", line.c_str(), nominal[static_cast<Eigen::Index>(k)]);
        else std::printf("%s\n", line.c_str());
    return 0;
}

}  // namespace

int main(int argc, char **argv) {
    if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
        std::fputs(kUsage, argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    const std::string cmd = argv[1];
    try {
        if (cmd == "simulate") return cmd_simulate(argc, argv);
        if (cmd == "pose") return cmd_pose(argc, argv);
        if (cmd == "forward") return cmd_forward(argc, argv);
        if (cmd == "fk") return cmd_fk(argc, argv);
        if (cmd == "excitation") return cmd_excitation(argc, argv);
        if (cmd == "base-params") return cmd_base_params(argc, argv);
        if (cmd == "check-params") {
            if (argc != 3 || !std::strcmp(argv[2], "--help")) {
                std::fputs("usage: pm3r-ref check-params FILE\n", argc == 3 ? stdout : stderr);
                return argc == 3 ? 0 : 2;
            }
            pm3r::load_params_file(argv[2]);
            std::printf("%s: ok\n", argv[2]);
            return 0;
        }
        if (cmd == "trajectories") {
            for (int i = 0; i < pm3r::builtin_count(); ++i)
                std::printf("%-22s %s\n", pm3r::builtin_name(i), pm3r::builtin_description(i));
            return 0;
        }
        std::fprintf(stderr, "pm3r-ref: unknown command '%s'\n%s", cmd.c_str(), kUsage);
        return 2;
    } catch (const std::bad_alloc &) {
        std::fprintf(stderr, "pm3r-ref %s: out of memory\n", cmd.c_str());
        return 1;
    } catch (const std::exception &e) {
        std::fprintf(stderr, "pm3r-ref %s: %s\n", cmd.c_str(), e.what());
        return 1;
    }
}
