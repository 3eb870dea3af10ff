// trajectory.cpp: the built-in trajectories (each with exact derivatives up to jerk) and
// trajectory files (CSV, interpolated by septic Hermite segments).
#include "trajectory.hpp"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <utility>
#include <vector>
#include <algorithm>

#include <Eigen/Dense>

namespace pm3r {
namespace {

constexpr double kTwoPi = 6.283185307179586476925286766559;

// phi_k = amp sin(w t + ph) and its derivatives, added into d[0..3][k].
void add_sine(double amp, double w, double ph, double t, int k, double d[4][3]) {
    const double s = std::sin(w * t + ph), c = std::cos(w * t + ph);
    d[0][k] += amp * s;
    d[1][k] += amp * w * c;
    d[2][k] -= amp * w * w * s;
    d[3][k] -= amp * w * w * w * c;
}

class Coning final : public Trajectory {
public:
    // phi_x = A sin(2 pi t/T), phi_y = A cos(2 pi t/T): the platform's normal circles the z axis.
    static constexpr double kAmp = 0.15, kPeriod = 1.0;
    double duration() const override { return 2.0 * kPeriod; }
    void sample(double t, double d[4][3]) const override {
        add_sine(kAmp, kTwoPi / kPeriod, 0.0, t, 0, d);
        add_sine(kAmp, kTwoPi / kPeriod, kTwoPi / 4.0, t, 1, d);
    }
};

class YawSweep final : public Trajectory {
public:
    // phi_z = Z0 + Z sin(2 pi t/T), no tilt: the three chains stay alike (a symmetric case).
    // Centred below home: the default machine's direct singularity lies at phi_z = +0.395 rad.
    static constexpr double kCentre = -0.1, kAmp = 0.35, kPeriod = 2.0;
    double duration() const override { return kPeriod; }
    void sample(double t, double d[4][3]) const override {
        d[0][2] += kCentre;
        add_sine(kAmp, kTwoPi / kPeriod, 0.0, t, 2, d);
    }
};

// The septic rest-to-rest profile s(x) = 35x^4 - 84x^5 + 70x^6 - 20x^7 on [0, 1]: zero velocity,
// acceleration and jerk at both ends, so the jerk is continuous and bounded.
void septic(double x, double out[4]) {
    if (x <= 0.0) {
        out[0] = out[1] = out[2] = out[3] = 0.0;
        return;
    }
    if (x >= 1.0) {
        out[0] = 1.0;
        out[1] = out[2] = out[3] = 0.0;
        return;
    }
    const double x2 = x * x, x3 = x2 * x;
    out[0] = x3 * x * (35.0 - 84.0 * x + 70.0 * x2 - 20.0 * x3);
    out[1] = x3 * (140.0 - 420.0 * x + 420.0 * x2 - 140.0 * x3);
    out[2] = x2 * (420.0 - 1680.0 * x + 2100.0 * x2 - 840.0 * x3);
    out[3] = x * (840.0 - 5040.0 * x + 8400.0 * x2 - 4200.0 * x3);
}

class PointToPoint final : public Trajectory {
public:
    // Home -> target in kMove s, dwell kDwell s, target -> home in kMove s (septic profiles).
    static constexpr double kMove = 1.0, kDwell = 0.25;
    static constexpr double kTarget[3] = {0.10, -0.08, -0.30};
    double duration() const override { return 2.0 * kMove + kDwell; }
    void sample(double t, double d[4][3]) const override {
        double s[4], back[4];
        septic(t / kMove, s);
        septic((t - kMove - kDwell) / kMove, back);
        for (int n = 0; n < 4; ++n) {
            const double scale = std::pow(kMove, -n);
            for (int k = 0; k < 3; ++k) d[n][k] += kTarget[k] * (s[n] - back[n]) * scale;
        }
    }
};

class RandomSines final : public Trajectory {
public:
    // Five sines an axis, frequencies 0.2 to 1.5 Hz, random phases, amplitudes scaled so that
    // the sum stays within 0.12 rad of tilt and within 0.25 rad of yaw about -0.15 rad (clear of
    // the default machine's direct singularity at phi_z = +0.395 rad). The generator is splitmix64 and
    // the draws are taken in a fixed order, so a seed gives the same trajectory everywhere.
    static constexpr int kTerms = 5;
    static constexpr double kYawCentre = -0.15;
    explicit RandomSines(uint64_t seed) : state_(seed) {
        const double budget[3] = {0.12, 0.12, 0.25};
        for (int k = 0; k < 3; ++k) {
            double sum = 0.0;
            for (int n = 0; n < kTerms; ++n) {
                amp_[k][n] = 0.2 + 0.8 * uniform();
                sum += amp_[k][n];
                w_[k][n] = kTwoPi * (0.2 + 1.3 * uniform());
                ph_[k][n] = kTwoPi * uniform();
            }
            for (int n = 0; n < kTerms; ++n) amp_[k][n] *= budget[k] / sum;
        }
    }
    double duration() const override { return 5.0; }
    void sample(double t, double d[4][3]) const override {
        d[0][2] += kYawCentre;
        for (int k = 0; k < 3; ++k)
            for (int n = 0; n < kTerms; ++n) add_sine(amp_[k][n], w_[k][n], ph_[k][n], t, k, d);
    }

private:
    double uniform() {  // [0, 1), 53 bits
        uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
        return static_cast<double>(z >> 11) * 0x1.0p-53;
    }
    uint64_t state_;
    double amp_[3][kTerms], w_[3][kTerms], ph_[3][kTerms];
};

class SingularityApproach final : public Trajectory {
public:
    // A septic yaw from home towards 0.6 rad: on the way the struts of the default machine turn
    // into the planes through the z axis (at phi_z = atan(0.05/0.12) = 0.395 rad the direct index is 0), so the
    // guard must trip (direct index below its threshold) before the torques grow without bound.
    static constexpr double kMove = 2.0;
    static constexpr double kTarget[3] = {0.0, 0.0, 0.6};
    double duration() const override { return kMove; }
    void sample(double t, double d[4][3]) const override {
        double s[4];
        septic(t / kMove, s);
        for (int n = 0; n < 4; ++n)
            for (int k = 0; k < 3; ++k) d[n][k] += kTarget[k] * s[n] * std::pow(kMove, -n);
    }
};

// A trajectory file: rows t, phi(3), dphi(3), ddphi(3), dddphi(3). Between rows, each component
// is the septic polynomial matching its value and first three derivatives at both rows, so that
// the derivatives sampled are those of the curve sampled.
class FileTrajectory final : public Trajectory {
public:
    explicit FileTrajectory(const std::string &path) {
        static const char *cols[13] = {"t",        "phi_x",    "phi_y",    "phi_z",   "dphi_x",
                                       "dphi_y",   "dphi_z",   "ddphi_x",  "ddphi_y", "ddphi_z",
                                       "dddphi_x", "dddphi_y", "dddphi_z"};
        // The rules for files as spreadsheets and other systems write them (docs/input.md):
        // a UTF-8 byte order mark is skipped; lines end in LF, CRLF or CR alone; blank lines
        // and spaces or tabs around a field are ignored; fields are separated by commas only,
        // with a point as the decimal sign (';' or tab separators, the export of a locale with
        // decimal commas, are refused with that said).
        const std::string text = read_bounded(path);
        size_t pos = text.compare(0, 3, "\xEF\xBB\xBF") == 0 ? 3 : 0;
        int lineno = 0;
        while (pos < text.size()) {
            const size_t eol = text.find_first_of("\r\n", pos);
            const size_t stop = eol == std::string::npos ? text.size() : eol;
            std::string line = text.substr(pos, stop - pos);
            pos = stop == text.size() ? stop : stop + (text.compare(stop, 2, "\r\n") == 0 ? 2 : 1);
            ++lineno;
            if (line.find_first_not_of(" \t") == std::string::npos) continue;
            const std::string where = path + ":" + std::to_string(lineno) + ": ";
            if (line.find(',') == std::string::npos && (line.find(';') != std::string::npos || line.find('\t') != std::string::npos))
                throw TrajectoryError(where + "fields separated by '" + (line.find(';') != std::string::npos ? ";" : "tab") +
                                      "': this format takes commas between fields and a point as the decimal sign "
                                      "(export the sheet as CSV in an English locale)");
            std::vector<std::string> fields;
            for (size_t b = 0;;) {
                const size_t comma = line.find(',', b);
                const std::string cell = line.substr(b, comma == std::string::npos ? std::string::npos : comma - b);
                const size_t first = cell.find_first_not_of(" \t"), last = cell.find_last_not_of(" \t");
                fields.push_back(first == std::string::npos ? std::string() : cell.substr(first, last - first + 1));
                if (comma == std::string::npos) break;
                b = comma + 1;
            }
            if (fields.size() != 13)
                throw TrajectoryError(where + "expected 13 comma-separated fields, got " + std::to_string(fields.size()) +
                                      (header_seen_ && fields.size() > 13 ? " (a decimal comma? this format takes a point)" : ""));
            if (rows_.size() >= kMaxRows)
                throw TrajectoryError(where + "more than " + std::to_string(kMaxRows) + " rows of samples");
            if (!header_seen_) {
                for (int c = 0; c < 13; ++c)
                    if (fields[c] != cols[c])
                        throw TrajectoryError(where + "header must be t,phi_x,phi_y,phi_z,dphi_x,...,dddphi_z; column " +
                                              std::to_string(c + 1) + " is '" + fields[c] + "'");
                header_seen_ = true;
                continue;
            }
            Row row;
            for (int c = 0; c < 13; ++c) {
                char *end = nullptr;
                const double v = std::strtod(fields[c].c_str(), &end);
                if (end == fields[c].c_str() || *end != '\0' || !std::isfinite(v))
                    throw TrajectoryError(where + "column " + cols[c] + " is not a finite number: '" + fields[c] + "'");
                // Bounds under which every sample of the septic is finite (its coefficients
                // scale as value * h^3 and are divided by up to h^3 again).
                if (!(std::fabs(v) <= (c == 0 ? kMaxTime : kMaxValue)))
                    throw TrajectoryError(where + "column " + cols[c] + " is beyond +-" +
                                          (c == 0 ? "1e6 s" : "1e9 (SI units)") + ": '" + fields[c] + "'");
                if (c == 0) row.t = v;
                else row.d[(c - 1) / 3][(c - 1) % 3] = v;
            }
            if (!rows_.empty() && !(row.t > rows_.back().t))
                throw TrajectoryError(where + "t must increase from row to row");
            if (!rows_.empty() && !(row.t - rows_.back().t >= kMinStep))
                throw TrajectoryError(where + "rows less than 1 us apart in t (the drives' time resolution)");
            rows_.push_back(row);
        }
        if (!header_seen_) throw TrajectoryError(path + ": empty file (no header)");
        if (rows_.size() < 2) throw TrajectoryError(path + ": needs at least two rows of samples");
    }
    double start() const override { return rows_.front().t; }
    double duration() const override { return rows_.back().t - rows_.front().t; }
    void sample(double t, double d[4][3]) const override {
        const double t0 = rows_.front().t;
        t += t0;
        // The segment [rows_[seg].t, rows_[seg + 1].t) holding t; the first and last extend out.
        const auto after = std::upper_bound(rows_.begin() + 1, rows_.end() - 1, t,
                                            [](double x, const Row &r) { return x < r.t; });
        const size_t seg = static_cast<size_t>(after - rows_.begin()) - 1;
        const Row &a = rows_[seg], &b = rows_[seg + 1];
        const double h = b.t - a.t;
        const double x = std::clamp((t - a.t) / h, 0.0, 1.0);
        // Septic Hermite in x: p(x) = sum c_n x^n with p^(m)(0), p^(m)(1) for m = 0..3 given
        // (scaled by h^m). The system is the same for every segment: factored once.
        static const Eigen::PartialPivLU<Eigen::Matrix<double, 8, 8>> lu(hermite_system());
        for (int k = 0; k < 3; ++k) {
            Eigen::Matrix<double, 8, 1> rhs;
            for (int m = 0; m < 4; ++m) {
                rhs[m] = a.d[m][k] * std::pow(h, m);
                rhs[4 + m] = b.d[m][k] * std::pow(h, m);
            }
            const Eigen::Matrix<double, 8, 1> c = lu.solve(rhs);
            for (int m = 0; m < 4; ++m) {
                double v = 0.0;
                for (int n = 7; n >= m; --n) {
                    double fn = 1.0;
                    for (int j = 0; j < m; ++j) fn *= (n - j);
                    v = v * x + c[n] * fn;
                }
                d[m][k] += v / std::pow(h, m);
            }
        }
    }

private:
    static constexpr double kMaxTime = 1e6;  // s, |t|
    // Rows of samples a file may hold, and its size: the host's runs take at most 1e6 setpoints,
    // and a row of 13 numbers at full precision is under 320 bytes.
    static constexpr size_t kMaxRows = 1000000;
    static constexpr std::streamoff kMaxBytes = 400000000;

    static std::string read_bounded(const std::string &path) {
        std::ifstream f(path, std::ios::binary);
        if (!f) throw TrajectoryError(path + ": cannot be read");
        f.seekg(0, std::ios::end);
        const std::streamoff size = f.tellg();
        if (size < 0) throw TrajectoryError(path + ": cannot be read");
        if (size > kMaxBytes)
            throw TrajectoryError(path + ": " + std::to_string(size) + " bytes, more than the " +
                                  std::to_string(kMaxBytes) + " a trajectory file may have");
        f.seekg(0, std::ios::beg);
        std::string text(static_cast<size_t>(size), '\0');
        if (!f.read(&text[0], size)) throw TrajectoryError(path + ": cannot be read");
        return text;
    }
    static constexpr double kMaxValue = 1e9; // rad, rad/s, rad/s^2, rad/s^3
    static constexpr double kMinStep = 1e-6; // s, between rows
    struct Row {
        double t;
        double d[4][3];
    };
    // Rows m: derivative m at x = 0; rows 4 + m: derivative m at x = 1, of sum c_n x^n.
    static Eigen::Matrix<double, 8, 8> hermite_system() {
        Eigen::Matrix<double, 8, 8> A = Eigen::Matrix<double, 8, 8>::Zero();
        for (int m = 0; m < 4; ++m) {
            for (int n = m; n < 8; ++n) {
                double fn = 1.0;  // n (n-1) ... (n-m+1)
                for (int j = 0; j < m; ++j) fn *= (n - j);
                if (n == m) A(m, m) = fn;
                A(4 + m, n) = fn;
            }
        }
        return A;
    }
    std::vector<Row> rows_;
    bool header_seen_ = false;
};

struct Builtin {
    const char *name;
    const char *description;
};
const Builtin kBuiltins[] = {
    {"coning", "wobble: phi_x = 0.15 sin(2 pi t), phi_y = 0.15 cos(2 pi t), two periods of 1 s"},
    {"yaw_sweep", "phi_z = -0.1 + 0.35 sin(pi t) rad, no tilt, one period of 2 s"},
    {"point_to_point", "septic rest-to-rest move home -> (0.10, -0.08, -0.30) rad in 1 s, 0.25 s dwell, back in 1 s"},
    {"random_sines", "five random sines an axis (tilt within 0.12 rad, yaw -0.15 +- 0.25 rad), seed 1 (random_sines:SEED for another), 5 s"},
    {"singularity_approach", "septic yaw from home towards 0.6 rad in 2 s: crosses the direct singularity at 0.395 rad, the guard must trip first"},
};

// "from_rest:S:SPEC": SPEC faded in from rest at phi = 0 (the home orientation of every machine
// file here) over S seconds, phi(t) = s(t / S) phi_SPEC(t) with the septic s above (0 to 1, its
// first three derivatives 0 at both ends), the derivatives by the product rule: at t = 0 phi
// and its first three derivatives are 0, from t = S on the trajectory is SPEC's own, and the
// jerk is continuous throughout. A closed-loop run from rest: the plant starts at home, still.
class FromRest final : public Trajectory {
public:
    FromRest(std::unique_ptr<Trajectory> inner, double fade) : inner_(std::move(inner)), fade_(fade) {}
    double duration() const override { return inner_->duration(); }
    double start() const override { return inner_->start(); }
    void sample(double t, double d[4][3]) const override {
        double g[4][3] = {};
        inner_->sample(t, g);
        double s[4];
        septic(t / fade_, s);
        for (int n = 1; n < 4; ++n) s[n] *= std::pow(fade_, -n);
        static const double binom[4][4] = {{1, 0, 0, 0}, {1, 1, 0, 0}, {1, 2, 1, 0}, {1, 3, 3, 1}};
        for (int n = 0; n < 4; ++n)
            for (int k = 0; k < 3; ++k)
                for (int m = 0; m <= n; ++m) d[n][k] += binom[n][m] * s[m] * g[n - m][k];
    }

private:
    std::unique_ptr<Trajectory> inner_;
    double fade_;
};

}  // namespace

int builtin_count() { return static_cast<int>(sizeof kBuiltins / sizeof kBuiltins[0]); }
const char *builtin_name(int i) { return i >= 0 && i < builtin_count() ? kBuiltins[i].name : nullptr; }
const char *builtin_description(int i) {
    return i >= 0 && i < builtin_count() ? kBuiltins[i].description : nullptr;
}

void Trajectory::at(double t, double phi[3], double dphi[3], double ddphi[3], double dddphi[3]) const {
    double d[4][3] = {};
    sample(t, d);
    for (int k = 0; k < 3; ++k) {
        phi[k] = d[0][k];
        dphi[k] = d[1][k];
        ddphi[k] = d[2][k];
        dddphi[k] = d[3][k];
    }
}

std::unique_ptr<Trajectory> make_trajectory(const std::string &spec) {
    const std::string fr = "from_rest:";
    if (spec.compare(0, fr.size(), fr) == 0) {
        const size_t colon = spec.find(':', fr.size());
        const std::string num = spec.substr(fr.size(), colon == std::string::npos ? std::string::npos : colon - fr.size());
        char *end = nullptr;
        const double fade = std::strtod(num.c_str(), &end);
        if (colon == std::string::npos || num.empty() || *end != '\0' || !(fade >= 1e-3 && fade <= 1e3))
            throw TrajectoryError("from_rest:S:SPEC needs a fade time S of 0.001 to 1000 s and a trajectory, got '" + spec + "'");
        return std::make_unique<FromRest>(make_trajectory(spec.substr(colon + 1)), fade);
    }
    if (spec == "coning") return std::make_unique<Coning>();
    if (spec == "yaw_sweep") return std::make_unique<YawSweep>();
    if (spec == "point_to_point") return std::make_unique<PointToPoint>();
    if (spec == "singularity_approach") return std::make_unique<SingularityApproach>();
    if (spec == "random_sines") return std::make_unique<RandomSines>(1);
    const std::string rs = "random_sines:";
    if (spec.compare(0, rs.size(), rs) == 0) {
        const std::string num = spec.substr(rs.size());
        char *end = nullptr;
        const unsigned long long seed = std::strtoull(num.c_str(), &end, 10);
        if (num.empty() || *end != '\0') throw TrajectoryError("random_sines:SEED needs a whole number, got '" + num + "'");
        return std::make_unique<RandomSines>(seed);
    }
    if (spec.find('/') != std::string::npos || spec.find('.') != std::string::npos)
        return std::make_unique<FileTrajectory>(spec);
    std::string names;
    for (int i = 0; i < builtin_count(); ++i) names += std::string(i ? ", " : "") + kBuiltins[i].name;
    throw TrajectoryError("unknown trajectory '" + spec + "' (built-ins: " + names +
                          "; or a CSV file path; from_rest:S:SPEC fades SPEC in from rest over S s)");
}

}  // namespace pm3r
