// params.cpp: the parameter library (pm3r_params.h): a machine's parameters from JSON, with
// every key checked, and the rules on the values that need no model.
//
// The keys, their places in the file and their rules come from the generated table
// PM3R_PARAMS_FIELDS (tools/machine_schema.py); the default machine is
// host/params/default.json. Every refusal names the key (as a JSON path) and the reason.
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

#include "params.hpp"

namespace pm3r {
namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string &key, const std::string &why) {
    throw ParamError(key + ": " + why);
}

// A key as a message can carry it: control characters escaped as \uXXXX (a NUL would end the
// message at the C ABI, leaving it empty).
std::string printable(const std::string &k) {
    std::string out;
    for (const char ch : k) {
        const auto c = static_cast<unsigned char>(ch);
        if (c < 0x20 || c == 0x7f) {
            static const char hex[] = "0123456789abcdef";
            out += std::string("\\u00") + hex[c >> 4] + hex[c & 15];
        } else {
            out += ch;
        }
    }
    return out;
}

// A JSON object whose keys are all known: refuses unknown keys, and hands out the known ones.
class Object {
public:
    Object(const json &j, std::string path, std::set<std::string> keys, std::set<std::string> optional = {})
        : j_(j), path_(std::move(path)) {
        if (!j.is_object()) fail(name(), "expected an object");
        for (const auto &item : j.items())
            if (!keys.count(item.key()) && !optional.count(item.key()))
                fail(child(printable(item.key())), "unknown key");
        for (const auto &k : keys)
            if (!j.contains(k)) fail(child(k), "missing");
    }
    std::string child(const std::string &k) const { return path_.empty() ? k : path_ + "." + k; }
    std::string name() const { return path_.empty() ? "(top level)" : path_; }
    const json &at(const std::string &k) const { return j_.at(k); }
    bool has(const std::string &k) const { return j_.contains(k); }

    double number(const std::string &k) const {
        const json &v = at(k);
        if (!v.is_number()) fail(child(k), "expected a number");
        const double x = v.get<double>();
        if (!std::isfinite(x)) fail(child(k), "expected a finite number");
        return x;
    }
    double positive(const std::string &k) const {
        const double x = number(k);
        if (!(x > 0.0)) fail(child(k), "must be positive (got " + fmt(x) + ")");
        return x;
    }
    double non_negative(const std::string &k) const {
        const double x = number(k);
        if (!(x >= 0.0)) fail(child(k), "must not be negative (got " + fmt(x) + ")");
        return x;
    }
    void vector3(const std::string &k, double out[3]) const {
        const json &v = at(k);
        if (!v.is_array() || v.size() != 3) fail(child(k), "expected an array of 3 numbers");
        for (size_t i = 0; i < 3; ++i) {
            if (!v[i].is_number()) fail(child(k), "expected an array of 3 numbers");
            out[i] = v[i].get<double>();
            if (!std::isfinite(out[i])) fail(child(k), "expected finite numbers");
        }
    }
    static std::string fmt(double x) {
        std::ostringstream s;
        s << x;
        return s.str();
    }

private:
    const json &j_;
    std::string path_;
};

enum class Rule { number, positive, non_negative };

// One row of the generated table: the field's group, its place in its struct, its count and
// where it stands in the file.
struct Row {
    std::string group;
    size_t offset;
    int count;
    std::string json;
    Rule rule;
};

#define PM3R_STRUCT_params pm3r_ref_params
#define PM3R_STRUCT_chain pm3r_ref_chain
#define PM3R_STRUCT_limits pm3r_ref_limits
#define PM3R_ROW(group, member, count, json, rule) \
    Row{#group, offsetof(PM3R_STRUCT_##group, member), count, json, Rule::rule},
const std::vector<Row> &rows() {
    static const std::vector<Row> table{PM3R_PARAMS_FIELDS(PM3R_ROW)};
    return table;
}
#undef PM3R_ROW

double checked(double x, Rule rule, const std::string &key) {
    if (rule == Rule::positive && !(x > 0.0)) fail(key, "must be positive (got " + Object::fmt(x) + ")");
    if (rule == Rule::non_negative && !(x >= 0.0))
        fail(key, "must not be negative (got " + Object::fmt(x) + ")");
    return x;
}

// A row and the part of its place still to walk ("strut.length" inside a chain object, then
// "length" inside strut).
struct Pending {
    const Row *row;
    std::string rest;
};

std::string head_of(const std::string &rest) { return rest.substr(0, rest.find_first_of(".[")); }

// One field whose key names the whole value: a number, a vector of 3 or a 3x3 matrix.
void read_whole(const Object &o, const std::string &k, const Row &r, double *out) {
    const json &v = o.at(k);
    const std::string key = o.child(k);
    if (r.count == 1) {
        out[0] = checked(o.number(k), r.rule, key);
    } else if (r.count == 3) {
        o.vector3(k, out);
        for (int i = 0; i < 3; ++i) checked(out[i], r.rule, key);
    } else {
        if (!v.is_array() || v.size() != 3) fail(key, "expected a 3x3 array");
        for (size_t row = 0; row < 3; ++row) {
            if (!v[row].is_array() || v[row].size() != 3) fail(key, "expected a 3x3 array");
            for (size_t c = 0; c < 3; ++c) {
                if (!v[row][c].is_number()) fail(key, "expected a 3x3 array of numbers");
                out[3 * row + c] = checked(v[row][c].get<double>(), r.rule, key);
            }
        }
    }
}

// Reads the pending rows inside object j (at path) into the struct at base; extra keys are
// required but read by the caller, optional ones allowed.
void read_object(const json &j, const std::string &path, const std::vector<Pending> &pending, char *base,
                 const std::set<std::string> &extra = {}, const std::set<std::string> &optional = {}) {
    std::vector<std::string> order;
    std::set<std::string> keys = extra;
    for (const Pending &p : pending) {
        const std::string k = head_of(p.rest);
        if (keys.insert(k).second) order.push_back(k);
    }
    const Object o(j, path, keys, optional);
    for (const std::string &k : order) {
        std::vector<Pending> inner, slots;
        for (const Pending &p : pending) {
            if (head_of(p.rest) != k) continue;
            auto *out = reinterpret_cast<double *>(base + p.row->offset);
            if (p.rest == k) read_whole(o, k, *p.row, out);
            else if (p.rest[k.size()] == '[') slots.push_back(p);
            else inner.push_back({p.row, p.rest.substr(k.size() + 1)});
        }
        if (!inner.empty()) read_object(o.at(k), o.child(k), inner, base);
        if (!slots.empty()) {
            // An array whose slots are fields of their own ("stroke": [min, max]).
            const json &v = o.at(k);
            const std::string n = std::to_string(slots.size());
            if (!v.is_array() || v.size() != slots.size()) fail(o.child(k), "expected an array of " + n + " numbers");
            for (const Pending &p : slots) {
                const size_t at = std::stoul(p.rest.substr(k.size() + 1));
                if (at >= v.size() || !v[at].is_number()) fail(o.child(k), "expected an array of " + n + " numbers");
                const double x = v[at].get<double>();
                if (!std::isfinite(x)) fail(o.child(k), "expected finite numbers");
                *reinterpret_cast<double *>(base + p.row->offset) = checked(x, p.row->rule, o.child(k));
            }
        }
    }
}

std::vector<Pending> group_rows(const std::string &group) {
    std::vector<Pending> out;
    for (const Row &r : rows())
        if (r.group == group) out.push_back({&r, r.json});
    return out;
}

pm3r_ref_params from_json(const json &j) {
    pm3r_ref_params p{};
    char *top = reinterpret_cast<char *>(&p);
    read_object(j, "", group_rows("params"), top, {"chains", "limits"}, {"description"});
    if (j.contains("description") && !j.at("description").is_string()) fail("description", "expected a string");
    const json &chains = j.at("chains");
    if (!chains.is_array() || chains.size() != PM3R_REF_CHAINS) fail("chains", "expected an array of 3 chains");
    for (size_t i = 0; i < PM3R_REF_CHAINS; ++i)
        read_object(chains[i], "chains[" + std::to_string(i) + "]", group_rows("chain"),
                    reinterpret_cast<char *>(&p.chain[i]));
    read_object(j.at("limits"), "limits", group_rows("limits"), reinterpret_cast<char *>(&p.limits));
    check_fields(p);
    return p;
}

}  // namespace

void check_fields(const pm3r_ref_params &p) {
    const auto nonfinite = [](const double *v, size_t n) {
        for (size_t k = 0; k < n; ++k)
            if (!std::isfinite(v[k])) return true;
        return false;
    };
    if (nonfinite(&p.h[0], sizeof p / sizeof(double))) fail("(parameters)", "a value is not finite");
    // Each field's own rule, as the parser applies it (a struct filled in by hand too).
    for (const Row &r : rows()) {
        const std::string place = r.json.substr(0, r.json.find('['));
        std::vector<std::pair<const char *, std::string>> at;
        if (r.group == "params") at.push_back({reinterpret_cast<const char *>(&p), place});
        if (r.group == "limits") at.push_back({reinterpret_cast<const char *>(&p.limits), "limits." + place});
        if (r.group == "chain")
            for (int i = 0; i < PM3R_REF_CHAINS; ++i)
                at.push_back({reinterpret_cast<const char *>(&p.chain[i]), "chains[" + std::to_string(i) + "]." + place});
        for (const auto &[base, key] : at)
            for (int k = 0; k < r.count; ++k)
                checked(reinterpret_cast<const double *>(base + r.offset)[k], r.rule, key);
    }
    const Eigen::Matrix3d ip = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(&p.platform_inertia[0][0]);
    if ((ip - ip.transpose()).cwiseAbs().maxCoeff() > 1e-12 * ip.cwiseAbs().maxCoeff())
        fail("platform.inertia", "must be symmetric");
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(ip);
    const Eigen::Vector3d ev = eig.eigenvalues();
    if (!(ev.minCoeff() > 0.0)) fail("platform.inertia", "must be positive definite");
    // Triangle inequality of the principal moments: a rigid body cannot violate it.
    if (ev[0] + ev[1] < ev[2] * (1.0 - 1e-12)) fail("platform.inertia", "principal moments violate the triangle inequality");
    for (int i = 0; i < PM3R_REF_CHAINS; ++i) {
        const pm3r_ref_chain &c = p.chain[i];
        const std::string at = "chains[" + std::to_string(i) + "]";
        if (std::fabs(Eigen::Vector3d(c.e[0], c.e[1], c.e[2]).norm() - 1.0) > 1e-9) fail(at + ".e", "must be a unit vector");
        if (!(Eigen::Vector3d(c.a[0], c.a[1], c.a[2]).norm() > 0.0)) fail(at + ".a", "must not be at the platform's centre");
        if (!(c.strut_com < c.strut_length))
            fail(at + ".strut.com", "must lie between the strut's ends (0, length)");
        if (!(c.stroke_min < c.stroke_max)) fail(at + ".slider.stroke", "needs min < max");
        if (!(c.torque_continuous <= c.torque_peak))
            fail(at + ".motor", "needs 0 < torque_continuous <= torque_peak");
    }
    const pm3r_ref_limits &l = p.limits;
    if (!(l.inverse_index_min < 1.0)) fail("limits.inverse_index_min", "must lie in (0, 1)");
    if (!(l.direct_index_min < 1.0)) fail("limits.direct_index_min", "must lie in (0, 1)");
}

namespace {

// The library's message without its "[json.exception.parse_error.101] " tag.
std::string untagged(const char *what) {
    const std::string m = what;
    const size_t close = m.rfind("] ", m.find(' '));
    return m.compare(0, 1, "[") == 0 && close != std::string::npos ? m.substr(close + 2) : m;
}

// What JSON itself allows and a machine file may not have (docs/input.md): a key twice in one
// object (the parser would keep the last silently), nesting deeper than any machine's, and
// numbers beyond a double (1e999, which the parser refuses as out of range).
class Strict final : public nlohmann::json_sax<json> {
public:
    static constexpr size_t kMaxDepth = 16;
    std::string error;

    bool null() override { return value(); }
    bool boolean(bool) override { return value(); }
    bool number_integer(number_integer_t) override { return value(); }
    bool number_unsigned(number_unsigned_t) override { return value(); }
    bool number_float(number_float_t, const string_t &) override { return value(); }
    bool string(string_t &) override { return value(); }
    bool binary(binary_t &) override { return value(); }
    bool start_object(std::size_t) override { return open(true); }
    bool start_array(std::size_t) override { return open(false); }
    bool end_object() override { return close(); }
    bool end_array() override { return close(); }
    bool key(string_t &k) override {
        Level &top = stack_.back();
        if (!top.keys.insert(k).second) {
            error = (top.path.empty() ? "" : top.path + ".") + printable(k) + ": key given twice";
            return false;
        }
        top.key = printable(k);
        return true;
    }
    bool parse_error(std::size_t, const std::string &, const nlohmann::detail::exception &e) override {
        error = "not valid JSON: " + untagged(e.what());
        return false;
    }

private:
    struct Level {
        bool object;
        std::string path, key;
        size_t index = 0;
        std::set<std::string> keys;
    };
    std::vector<Level> stack_;

    std::string here() {
        if (stack_.empty()) return "";
        Level &top = stack_.back();
        if (top.object) return top.path.empty() ? top.key : top.path + "." + top.key;
        return top.path + "[" + std::to_string(top.index++) + "]";
    }
    bool value() {
        if (!stack_.empty() && !stack_.back().object) ++stack_.back().index;
        return true;
    }
    bool open(bool object) {
        const std::string path = here();
        if (stack_.size() >= kMaxDepth) {
            error = (path.empty() ? "(top level)" : path) + ": nested deeper than " + std::to_string(kMaxDepth) + " levels";
            return false;
        }
        stack_.push_back(Level{object, path, "", 0, {}});
        return true;
    }
    bool close() {
        stack_.pop_back();
        return true;
    }
};

// Bytes a machine file may have: the default machine is about 3 kB.
constexpr std::streamoff kMaxParamsBytes = 1000000;

}  // namespace

pm3r_ref_params parse_fields(const std::string &text) {
    Strict strict;
    if (!json::sax_parse(text, &strict)) throw ParamError(strict.error);
    json j;
    try {
        j = json::parse(text);
    } catch (const json::exception &e) {  // parse_error, and out_of_range for a number like 1e999
        throw ParamError("not valid JSON: " + untagged(e.what()));
    }
    return from_json(j);
}

pm3r_ref_params load_fields_file(const std::string &path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw ParamError(path + ": cannot be read");
    f.seekg(0, std::ios::end);
    const std::streamoff size = f.tellg();
    if (size > kMaxParamsBytes)
        throw ParamError(path + ": " + std::to_string(size) + " bytes, more than the " + std::to_string(kMaxParamsBytes) +
                         " a machine file may have");
    f.seekg(0, std::ios::beg);
    std::stringstream ss;
    ss << f.rdbuf();
    try {
        return parse_fields(ss.str());
    } catch (const ParamError &e) {
        throw ParamError(path + ": " + e.what());
    }
}

}  // namespace pm3r

int pm3r::report(char *err, size_t err_len, int code, const char *what) {
    if (err != nullptr && err_len > 0) std::snprintf(err, err_len, "%s", what);
    return code;
}

namespace {

using pm3r::report;

template <class F>
int guarded(char *err, size_t err_len, F &&body) {
    return pm3r::guarded(err, err_len, body, [](const std::exception &) { return PM3R_REF_ERR_PARAM; });
}

}  // namespace

extern "C" {

int pm3r_params_load(const char *path, pm3r_ref_params *out, char *err, size_t err_len) {
    if (path == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::load_fields_file(path); });
}

int pm3r_params_parse(const char *json, pm3r_ref_params *out, char *err, size_t err_len) {
    if (json == nullptr || out == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { *out = pm3r::parse_fields(json); });
}

int pm3r_params_check(const pm3r_ref_params *params, char *err, size_t err_len) {
    if (params == nullptr) return report(err, err_len, PM3R_REF_ERR_ARG, "NULL argument");
    return guarded(err, err_len, [&] { pm3r::check_fields(*params); });
}

}  // extern "C"
