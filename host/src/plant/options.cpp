// options.cpp: pm3r-plant's command line, its log rows and its summary line (plant.hpp).
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <set>
#include <sstream>

#include "plant.hpp"

namespace pm3r::plant {

const Bound kBounds[] = {
    {"--cycle-us", 10, 100000, false, true, "us"},
    {"--substeps", 1, PM3R_PLANT_SUBSTEPS_MAX, false, true, ""},
    {"--encoder-cpr", PM3R_PLANT_CPR_MIN, static_cast<double>(PM3R_PLANT_CPR_MAX), false, true, ""},
    {"--duration", 0, kDurationMax, true, false, "s"},
    {"--lockstep-timeout", 0, kLockstepTimeoutMax, true, false, "s"},
    {"--torque-limit", 0, PM3R_PLANT_TORQUE_LIMIT_MAX, true, false, "N*m"},
    {"--log-max-mb", 1, static_cast<double>(kLogMaxMb), false, true, "MB"},
    {"--phi0", -kPhi0Max, kPhi0Max, false, false, "rad"},
    {"--dphi0", -kDphi0Max, kDphi0Max, false, false, "rad/s"},
};
const size_t kBoundCount = sizeof kBounds / sizeof kBounds[0];

namespace {

const Bound &bound_of(const std::string &option) {
    for (const Bound &b : kBounds)
        if (option == b.option) return b;
    throw std::logic_error(option + ": no bound in kBounds");
}

std::string num_text(double v) {
    std::ostringstream m;
    m << v;
    return m.str();
}

}  // namespace

std::string bound_text(const Bound &b) {
    const std::string unit = *b.unit ? std::string(" ") + b.unit : "";
    if (b.integer)
        return std::to_string(static_cast<long long>(b.lo)) + ".." + std::to_string(static_cast<long long>(b.hi)) + unit;
    return std::string(b.lo_open ? "> " : ">= ") + num_text(b.lo) + " and <= " + num_text(b.hi) + unit;
}

std::string usage() {
    // Each numeric option's line ends with its bound from kBounds.
    auto bounded = [](const char *option) { return " (" + bound_text(bound_of(option)) + ")"; };
    std::string u =
        "usage: pm3r-plant --params FILE [--channel vcan1] [--lockstep | --realtime] [--cycle-us 100]\n"
        "                  [--substeps 4] [--encoder-cpr 1048576] [--phi0 X,Y,Z] [--dphi0 X,Y,Z]\n"
        "                  [--log FILE] [--log-max-mb 1024] [--duration S] [--lockstep-timeout S]\n"
        "                  [--torque-limit NM] [--fault frozen-encoder:NODE@T] [--fault jam:NODE@T]\n"
        "                  [--no-friction] [--brake]\n"
        "\n"
        "The simulated machine for closed-loop drives: three motors, lead screws, encoders and the\n"
        "parallel mechanism, integrated with RK4 on the reference's forward dynamics, on its own CAN FD\n"
        "bus (frames: firmware/protocol/pm3r_plant.dbc). SI units. See docs/plant.md.\n"
        "\n"
        "  --params FILE          the machine (JSON, as pm3r-ref's; host/params/default.json)\n"
        "  --channel IF           SocketCAN interface of the plant bus (default vcan1)\n"
        "  --lockstep             advance a cycle once the three drives' torques for it are in (default)\n"
        "  --realtime             advance every cycle on the plant's clock with each drive's latest torque\n";
    u += "  --cycle-us N           control cycle, us, default 100" + bounded("--cycle-us") + "\n";
    u += "  --substeps N           RK4 steps per cycle, default 4" + bounded("--substeps") + "\n";
    u += "  --encoder-cpr N        encoder counts per motor revolution, default 2^20" + bounded("--encoder-cpr") +
         "\n";
    u += "  --phi0 X,Y,Z           start orientation, rad, default the machine's home; each" + bounded("--phi0") +
         "\n";
    u += "  --dphi0 X,Y,Z          start Euler-angle rates, rad/s, default 0; each" + bounded("--dphi0") + "\n";
    u += "  --log FILE             one CSV row per cycle (state, motor angles, torques, friction)\n";
    u += "  --log-max-mb MB        the log's size limit, default 1024" + bounded("--log-max-mb") +
         ": at it the\n"
         "                         rows stop (said on stderr and in the summary), the run goes on\n";
    u += "  --duration S           stop after S s of plant time, default until SIGINT/SIGTERM" +
         bounded("--duration") + "\n";
    u += "  --lockstep-timeout S   lockstep: a drive silent this long for a cycle ends the run, exit 3,\n"
         "                         default 5" + bounded("--lockstep-timeout") + "\n";
    u += "  --torque-limit NM      clamp every motor's torque to +-NM instead of its torque_peak" +
         bounded("--torque-limit") + "\n";
    u += "  --fault frozen-encoder:NODE@T   encoder NODE's count stops changing at T s (T 0..1e6)\n"
         "  --fault jam:NODE@T     slider NODE is held fixed from T s (the others move on, constrained)\n"
         "                         (either fault with T usr1, real time: from the first cycle\n"
         "                         boundary after the plant gets SIGUSR1)\n"
         "  --no-friction          no friction on the shafts\n"
         "  --brake                real time: a holding brake while any drive's torque is not active\n"
         "                         (state and time frozen; the encoders still go out every period)\n"
         "\n"
         "On exit it prints one JSON line: {\"cycles\": N, \"refused\": {...}, \"missing\": {...}, ...}.\n"
         "Exit status: 0 done (duration, SIGINT, SIGTERM), 1 a run-time error, 2 bad options or machine\n"
         "file, 3 a drive missing in lockstep.\n";
    return u;
}

const char *const kLogHeader =
    "t,phi_x,phi_y,phi_z,dphi_x,dphi_y,dphi_z,ddphi_x,ddphi_y,ddphi_z,theta_1,theta_2,theta_3,"
    "omega_1,omega_2,omega_3,tau_1,tau_2,tau_3,tau_friction_1,tau_friction_2,tau_friction_3\n";

namespace {

double real(const std::string &opt, const std::string &text) {
    char *end = nullptr;
    errno = 0;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v))
        throw UsageError(opt + " needs a number, got '" + text + "'");
    return v;
}

// A number within its bound from kBounds (an integer where the bound says so).
double checked(const std::string &opt, const std::string &text) {
    const Bound &b = bound_of(opt);
    double v = 0.0;
    if (b.integer) {
        char *end = nullptr;
        errno = 0;
        const long n = std::strtol(text.c_str(), &end, 10);
        if (text.empty() || *end != '\0' || errno == ERANGE)
            throw UsageError(opt + " needs an integer, got '" + text + "'");
        v = static_cast<double>(n);
    } else {
        v = real(opt, text);
    }
    const bool low = b.lo_open ? !(v > b.lo) : !(v >= b.lo);
    if (low || !(v <= b.hi))
        throw UsageError(opt + " " + text + (b.integer ? ": outside " : ": must be ") + bound_text(b));
    return v;
}

std::array<double, 3> triple(const std::string &opt, const std::string &text) {
    std::array<double, 3> v{};
    std::stringstream ss(text);
    std::string cell;
    int k = 0;
    while (std::getline(ss, cell, ',')) {
        if (k == 3) throw UsageError(opt + " needs three comma-separated numbers, got '" + text + "'");
        v[k++] = checked(opt, cell);
    }
    if (k != 3 || (!text.empty() && text.back() == ','))
        throw UsageError(opt + " needs three comma-separated numbers, got '" + text + "'");
    return v;
}

Fault fault(const std::string &text) {
    const std::string usage = "--fault is frozen-encoder:NODE@T or jam:NODE@T (NODE 1..3, T >= 0 s or usr1), got '" + text + "'";
    const auto colon = text.find(':');
    const auto at = text.find('@');
    if (colon == std::string::npos || at == std::string::npos || at < colon) throw UsageError(usage);
    const std::string kind = text.substr(0, colon), node = text.substr(colon + 1, at - colon - 1),
                      t = text.substr(at + 1);
    Fault f{};
    if (kind == "frozen-encoder")
        f.kind = Fault::FrozenEncoder;
    else if (kind == "jam")
        f.kind = Fault::Jam;
    else
        throw UsageError(usage);
    if (node.size() != 1 || node[0] < '1' || node[0] > '3') throw UsageError(usage);
    f.node = node[0] - '0';
    if (t == "usr1") {
        f.on_signal = true;
        return f;
    }
    char *end = nullptr;
    f.t = std::strtod(t.c_str(), &end);
    if (t.empty() || *end != '\0' || !std::isfinite(f.t) || f.t < 0.0 || f.t > kFaultTimeMax)
        throw UsageError(usage + " (T at most 1e6 s)");
    return f;
}

}  // namespace

Options parse_options(int argc, const char *const *argv) {
    Options o;
    static const std::set<std::string> with_value = {
        "--params", "--channel", "--cycle-us", "--substeps", "--encoder-cpr", "--phi0", "--dphi0",
        "--log", "--log-max-mb", "--duration", "--lockstep-timeout", "--torque-limit", "--fault"};
    static const std::set<std::string> flags = {"--lockstep", "--realtime", "--no-friction", "--brake"};
    std::set<std::string> seen;
    for (int k = 1; k < argc; ++k) {
        const std::string s = argv[k];
        if (s == "--help" || s == "-h") {
            o.help = true;
            continue;
        }
        const bool value = with_value.count(s) != 0;
        if (!value && flags.count(s) == 0) throw UsageError("unknown option '" + s + "'");
        if (s != "--fault" && !seen.insert(s).second) throw UsageError(s + " given twice");
        if (!value) {
            if (s == "--lockstep") o.realtime = false;
            if (s == "--realtime") o.realtime = true;
            if (s == "--no-friction") o.friction = false;
            if (s == "--brake") o.brake = true;
            continue;
        }
        if (k + 1 >= argc) throw UsageError(s + " needs a value");
        const std::string v = argv[++k];
        if (s == "--params") {
            if (v.empty()) throw UsageError("--params needs a file name");
            o.params = v;
        } else if (s == "--channel") {
            // IFNAMSIZ is 16 with the NUL.
            if (v.empty() || v.size() > 15) throw UsageError("--channel '" + v + "': not an interface name (1..15 characters)");
            o.channel = v;
        } else if (s == "--cycle-us") {
            o.cycle_us = static_cast<long>(checked(s, v));
        } else if (s == "--substeps") {
            o.substeps = static_cast<int>(checked(s, v));
        } else if (s == "--encoder-cpr") {
            o.encoder_cpr = static_cast<long>(checked(s, v));
        } else if (s == "--phi0") {
            o.phi0 = triple(s, v);
            o.have_phi0 = true;
        } else if (s == "--dphi0") {
            o.dphi0 = triple(s, v);
            o.have_dphi0 = true;
        } else if (s == "--log") {
            if (v.empty()) throw UsageError("--log needs a file name");
            o.log = v;
        } else if (s == "--log-max-mb") {
            o.log_max_mb = static_cast<long>(checked(s, v));
        } else if (s == "--duration") {
            o.duration = checked(s, v);
        } else if (s == "--lockstep-timeout") {
            o.lockstep_timeout = checked(s, v);
        } else if (s == "--torque-limit") {
            o.torque_limit = checked(s, v);
        } else if (s == "--fault") {
            const Fault f = fault(v);
            for (const Fault &g : o.faults)
                if (g.kind == f.kind && g.node == f.node)
                    throw UsageError("--fault " + v + ": node " + std::to_string(f.node) + " already has this fault");
            o.faults.push_back(f);
        }
    }
    if (seen.count("--lockstep") && seen.count("--realtime")) throw UsageError("--lockstep and --realtime exclude each other");
    if (o.brake && !o.realtime) throw UsageError("--brake: real time only (a lockstep plant waits for the torques)");
    for (const Fault &f : o.faults)
        if (f.on_signal && !o.realtime)
            throw UsageError("--fault ...@usr1: real time only (a lockstep run's faults are at plant times)");
    if (!o.help && o.params.empty()) throw UsageError("--params is required");
    return o;
}

pm3r_plant_config make_config(const pm3r_ref_params &params, const Options &o) {
    pm3r_plant_config c;
    pm3r_plant_config_default(&params, &c);
    c.cycle_s = static_cast<double>(o.cycle_us) * 1e-6;
    c.substeps = o.substeps;
    c.encoder_cpr = o.encoder_cpr;
    c.friction = o.friction ? 1 : 0;
    for (int i = 0; i < 3; ++i) {
        if (o.torque_limit > 0.0) c.torque_limit[i] = o.torque_limit;
        if (o.have_phi0) c.phi0[i] = o.phi0[static_cast<size_t>(i)];
        if (o.have_dphi0) c.dphi0[i] = o.dphi0[static_cast<size_t>(i)];
    }
    for (const Fault &f : o.faults)
        if (!f.on_signal) (f.kind == Fault::Jam ? c.jam_at : c.frozen_at)[f.node - 1] = f.t;
    return c;
}

std::string log_row(const pm3r_plant_row &r) {
    char cell[32];
    std::snprintf(cell, sizeof cell, "%.17g", r.t);
    std::string row = cell;
    for (const double *a : {r.phi, r.dphi, r.ddphi, r.theta, r.omega, r.tau, r.tau_friction})
        for (int k = 0; k < 3; ++k) {
            std::snprintf(cell, sizeof cell, ",%.17g", a[k]);
            row += cell;
        }
    row += '\n';
    return row;
}

std::string summary_json(const Counters &c, const pm3r_plant &plant, const std::string &stop) {
    std::ostringstream s;
    s << "{\"cycles\": " << c.cycles << ", \"refused\": {";
    for (int r = 0; r < PM3R_PLANT_REFUSALS; ++r)
        s << (r ? ", " : "") << '"' << pm3r_plant_refusal_name(r) << "\": " << c.refused[r];
    s << "}, \"missing\": {";
    for (int i = 0; i < 3; ++i) s << (i ? ", " : "") << "\"" << i + 1 << "\": " << c.missing[i];
    s << "}, \"limited\": {";
    for (int i = 0; i < 3; ++i) s << (i ? ", " : "") << "\"" << i + 1 << "\": " << c.limited[i];
    s << "}, \"hold\": {";
    for (int i = 0; i < 3; ++i) s << (i ? ", " : "") << "\"" << i + 1 << "\": " << c.hold[i];
    char t[64];
    std::snprintf(t, sizeof t, "%.9g", plant.t);
    s << "}, \"log_rows\": " << c.log_rows << ", \"log_full\": " << (c.log_full ? "true" : "false")
      << ", \"queries\": " << c.queries << ", \"overruns\": " << c.overruns
      << ", \"braked\": " << c.braked << ", \"tx_errors\": " << c.tx_errors
      << ", \"t\": " << t << ", \"jammed\": [" << plant.jammed[0] << ", " << plant.jammed[1] << ", "
      << plant.jammed[2] << "], \"frozen\": [" << plant.frozen[0] << ", " << plant.frozen[1] << ", "
      << plant.frozen[2] << "], \"stop\": \"" << stop << "\"}";
    return s.str();
}

}  // namespace pm3r::plant
