// plant.hpp: pm3r-plant's portable parts. The core (integrator, encoders, faults, frames,
// lockstep and real-time bookkeeping) is C (pm3r_plant.h, for the cmocka tests); this adds the
// program's options, its log rows and its summary, all testable without a socket.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include "pm3r_plant.h"

namespace pm3r::plant {

// A bad command line: pm3r-plant prints the message and exits 2.
struct UsageError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct Fault {
    enum Kind { FrozenEncoder, Jam } kind;
    int node;   // 1..3
    double t;   // s of plant time
    bool on_signal;  // NODE@usr1: from the first cycle boundary after SIGUSR1 instead (real time)
};

struct Options {
    bool help = false;
    std::string params;
    std::string channel = "vcan1";
    bool realtime = false;              // default: lockstep
    bool brake = false;                 // real time: held while a drive's torque is not active
    long cycle_us = 100;
    int substeps = 4;
    long encoder_cpr = 1L << 20;
    bool have_phi0 = false, have_dphi0 = false;
    std::array<double, 3> phi0{}, dphi0{};
    std::string log;                    // empty: no log
    double duration = 0.0;              // s of plant time; 0: until a signal
    double lockstep_timeout = 5.0;      // s
    double torque_limit = 0.0;          // N*m; 0: each motor's torque_peak
    std::vector<Fault> faults;
    bool friction = true;
    long log_max_mb = 1024;             // the log stops growing here (MB of 10^6 bytes)
};

// Bounds of the options that the core does not already bound (pm3r_plant.h).
constexpr double kDurationMax = 1e6;        // s
constexpr double kLockstepTimeoutMax = 3600; // s
constexpr double kFaultTimeMax = 1e6;       // s
constexpr long kLogMaxMb = 1000000;         // MB: a terabyte of log
// The start state's bounds: what the drives' setpoint wire can carry (pm3r.dbc's phi and dphi
// raw ranges, 2^31 LSBs of 2^-31 rad and 2^-27 rad/s): a plant elsewhere no drive can follow.
constexpr double kPhi0Max = 1.0;            // rad
constexpr double kDphi0Max = 16.0;          // rad/s

// One numeric option's bound, the one table the parser, its messages and --help read.
struct Bound {
    const char *option;
    double lo, hi;
    bool lo_open;   // lo itself excluded
    bool integer;
    const char *unit;
};
extern const Bound kBounds[];
extern const size_t kBoundCount;
// The bound as the messages and --help give it: "10..100000 us", "> 0 and <= 1e+06 s".
std::string bound_text(const Bound &b);

// The --help text (the bounds from kBounds).
std::string usage();

// argv[1..] to options; throws UsageError naming the option.
Options parse_options(int argc, const char *const *argv);

// The plant's configuration for a machine from the options (defaults where not given).
pm3r_plant_config make_config(const pm3r_ref_params &params, const Options &o);

// The log (CSV): its header line and one row per cycle, both with the newline.
extern const char *const kLogHeader;
std::string log_row(const pm3r_plant_row &row);

// What the plant counts, for the summary line.
struct Counters {
    uint64_t cycles = 0;
    uint64_t refused[PM3R_PLANT_REFUSALS] = {};
    uint64_t missing[3] = {};
    uint64_t queries = 0;
    uint64_t limited[3] = {};   // cycles where motor i's torque was clamped
    uint64_t hold[3] = {};      // cycles integrated with drive i's hold flag set (its safe state)
    uint64_t overruns = 0;      // real time: periods the plant finished late
    uint64_t braked = 0;        // real time: periods held at the start before every drive was active
    uint64_t tx_errors = 0;     // frames that could not be sent
    uint64_t log_rows = 0;      // rows written to --log
    bool log_full = false;      // the log reached --log-max-mb; later rows were not written
};

// One JSON line (no newline): {"cycles": N, "refused": {...}, "missing": {...}, ...}.
std::string summary_json(const Counters &c, const pm3r_plant &plant, const std::string &stop);

}  // namespace pm3r::plant
