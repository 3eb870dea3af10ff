// params.cpp: a machine's parameters from JSON, with every key checked.
//
// The file's keys, units and frames are listed in README.md ("Machine parameters"); the default
// machine is host/params/default.json. Every refusal names the key (as a JSON path) and the reason.
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>

#include "model.hpp"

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

void read_chain(const json &j, const std::string &path, pm3r_ref_chain &c) {
    const Object o(j, path, {"a", "b", "d", "e", "strut", "slider", "screw", "motor", "friction"});
    o.vector3("a", c.a);
    o.vector3("b", c.b);
    o.vector3("d", c.d);
    o.vector3("e", c.e);
    const Object strut(o.at("strut"), o.child("strut"),
                       {"length", "mass", "com", "inertia_transverse", "inertia_axial"});
    c.strut_length = strut.positive("length");
    c.strut_mass = strut.positive("mass");
    c.strut_com = strut.positive("com");
    c.strut_inertia_t = strut.positive("inertia_transverse");
    c.strut_inertia_a = strut.positive("inertia_axial");
    const Object slider(o.at("slider"), o.child("slider"), {"mass", "stroke"});
    c.slider_mass = slider.positive("mass");
    const json &stroke = slider.at("stroke");
    if (!stroke.is_array() || stroke.size() != 2 || !stroke[0].is_number() || !stroke[1].is_number())
        fail(slider.child("stroke"), "expected [min, max] in m");
    c.stroke_min = stroke[0].get<double>();
    c.stroke_max = stroke[1].get<double>();
    const Object screw(o.at("screw"), o.child("screw"), {"lead", "inertia"});
    c.lead = screw.positive("lead");
    c.screw_inertia = screw.positive("inertia");
    const Object motor(o.at("motor"), o.child("motor"),
                       {"rotor_inertia", "torque_continuous", "torque_peak"});
    c.rotor_inertia = motor.positive("rotor_inertia");
    c.torque_continuous = motor.positive("torque_continuous");
    c.torque_peak = motor.positive("torque_peak");
    // At the motor shaft: screw, preloaded nut, support bearings and motor (docs/dynamics.md).
    const Object friction(o.at("friction"), o.child("friction"), {"coulomb", "viscous", "smoothing_speed"});
    c.friction_coulomb = friction.non_negative("coulomb");
    c.friction_viscous = friction.non_negative("viscous");
    c.friction_omega_s = friction.positive("smoothing_speed");
}

pm3r_ref_params from_json(const json &j) {
    pm3r_ref_params p{};
    const Object top(j, "", {"gravity", "home", "platform", "chains", "limits"}, {"description"});
    if (top.has("description") && !top.at("description").is_string())
        fail("description", "expected a string");
    top.vector3("gravity", p.gravity);
    top.vector3("home", p.home);
    const Object plat(top.at("platform"), "platform", {"center", "mass", "inertia"});
    plat.vector3("center", p.h);
    p.platform_mass = plat.positive("mass");
    const json &inertia = plat.at("inertia");
    if (!inertia.is_array() || inertia.size() != 3) fail("platform.inertia", "expected a 3x3 array");
    for (size_t r = 0; r < 3; ++r) {
        if (!inertia[r].is_array() || inertia[r].size() != 3) fail("platform.inertia", "expected a 3x3 array");
        for (size_t c = 0; c < 3; ++c) {
            if (!inertia[r][c].is_number()) fail("platform.inertia", "expected a 3x3 array of numbers");
            p.platform_inertia[r][c] = inertia[r][c].get<double>();
        }
    }
    const json &chains = top.at("chains");
    if (!chains.is_array() || chains.size() != PM3R_REF_CHAINS)
        fail("chains", "expected an array of 3 chains");
    for (size_t i = 0; i < PM3R_REF_CHAINS; ++i)
        read_chain(chains[i], "chains[" + std::to_string(i) + "]", p.chain[i]);
    const Object lim(top.at("limits"), "limits",
                     {"inverse_index_min", "direct_index_min", "phi_max", "dphi_max", "ddphi_max",
                      "dddphi_max", "force_max", "moment_max", "point_max"});
    pm3r_ref_limits &l = p.limits;
    l.inverse_index_min = lim.positive("inverse_index_min");
    l.direct_index_min = lim.positive("direct_index_min");
    l.phi_max = lim.positive("phi_max");
    l.dphi_max = lim.positive("dphi_max");
    l.ddphi_max = lim.positive("ddphi_max");
    l.dddphi_max = lim.positive("dddphi_max");
    l.force_max = lim.positive("force_max");
    l.moment_max = lim.positive("moment_max");
    l.point_max = lim.positive("point_max");
    check_params(p);
    return p;
}

}  // namespace

void check_params(const pm3r_ref_params &p) {
    const auto nonfinite = [](const double *v, size_t n) {
        for (size_t k = 0; k < n; ++k)
            if (!std::isfinite(v[k])) return true;
        return false;
    };
    if (nonfinite(&p.h[0], sizeof p / sizeof(double))) fail("(parameters)", "a value is not finite");
    if (!(p.platform_mass > 0.0)) fail("platform.mass", "must be positive");
    const Mat3 ip = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(&p.platform_inertia[0][0]);
    if ((ip - ip.transpose()).cwiseAbs().maxCoeff() > 1e-12 * ip.cwiseAbs().maxCoeff())
        fail("platform.inertia", "must be symmetric");
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(ip);
    const Vec3 ev = eig.eigenvalues();
    if (!(ev.minCoeff() > 0.0)) fail("platform.inertia", "must be positive definite");
    // Triangle inequality of the principal moments: a rigid body cannot violate it.
    if (ev[0] + ev[1] < ev[2] * (1.0 - 1e-12)) fail("platform.inertia", "principal moments violate the triangle inequality");
    for (int i = 0; i < PM3R_REF_CHAINS; ++i) {
        const pm3r_ref_chain &c = p.chain[i];
        const std::string at = "chains[" + std::to_string(i) + "]";
        if (std::fabs(vec(c.e).norm() - 1.0) > 1e-9) fail(at + ".e", "must be a unit vector");
        if (!(vec(c.a).norm() > 0.0)) fail(at + ".a", "must not be at the platform's centre");
        if (!(c.strut_length > 0.0)) fail(at + ".strut.length", "must be positive");
        if (!(c.strut_com > 0.0 && c.strut_com < c.strut_length))
            fail(at + ".strut.com", "must lie between the strut's ends (0, length)");
        if (!(c.strut_mass > 0.0)) fail(at + ".strut.mass", "must be positive");
        if (!(c.strut_inertia_t > 0.0)) fail(at + ".strut.inertia_transverse", "must be positive");
        if (!(c.strut_inertia_a > 0.0)) fail(at + ".strut.inertia_axial", "must be positive");
        if (!(c.slider_mass > 0.0)) fail(at + ".slider.mass", "must be positive");
        if (!(c.stroke_min < c.stroke_max)) fail(at + ".slider.stroke", "needs min < max");
        if (!(c.lead > 0.0)) fail(at + ".screw.lead", "must be positive");
        if (!(c.screw_inertia > 0.0)) fail(at + ".screw.inertia", "must be positive");
        if (!(c.rotor_inertia > 0.0)) fail(at + ".motor.rotor_inertia", "must be positive");
        if (!(c.torque_continuous > 0.0 && c.torque_continuous <= c.torque_peak))
            fail(at + ".motor", "needs 0 < torque_continuous <= torque_peak");
        if (!(c.friction_coulomb >= 0.0)) fail(at + ".friction.coulomb", "must not be negative");
        if (!(c.friction_viscous >= 0.0)) fail(at + ".friction.viscous", "must not be negative");
        if (!(c.friction_omega_s > 0.0)) fail(at + ".friction.smoothing_speed", "must be positive");
    }
    const pm3r_ref_limits &l = p.limits;
    if (!(l.inverse_index_min > 0.0 && l.inverse_index_min < 1.0))
        fail("limits.inverse_index_min", "must lie in (0, 1)");
    if (!(l.direct_index_min > 0.0 && l.direct_index_min < 1.0))
        fail("limits.direct_index_min", "must lie in (0, 1)");
    for (double v : {l.phi_max, l.dphi_max, l.ddphi_max, l.dddphi_max, l.force_max, l.moment_max, l.point_max})
        if (!(v > 0.0)) fail("limits", "every limit must be positive");
    // The home pose must assemble, inside the strokes, and pass the guard.
    pm3r_ref_input in{};
    for (int k = 0; k < 3; ++k) in.phi[k] = p.home[k];
    pm3r_ref_output out;
    try {
        out = evaluate(p, PM3R_REF_MAP_EXACT, in);
    } catch (const PoseError &e) {
        fail("home", std::string("the home pose cannot be assembled: ") + e.what());
    }
    switch (out.guard) {
    case PM3R_REF_OK: break;
    case PM3R_REF_ERR_INPUT_LIMIT: fail("home", "outside limits.phi_max");
    case PM3R_REF_ERR_STROKE: fail("home", "a slider is outside its stroke at the home pose");
    case PM3R_REF_ERR_INVERSE_SINGULAR:
        fail("home", "inverse index " + Object::fmt(out.inverse_index) + " below limits.inverse_index_min");
    case PM3R_REF_ERR_DIRECT_SINGULAR:
        fail("home", "direct index " + Object::fmt(out.direct_index) + " below limits.direct_index_min");
    default: fail("home", "refused by the guard");
    }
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

pm3r_ref_params parse_params(const std::string &text) {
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

pm3r_ref_params load_params_file(const std::string &path) {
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
        return parse_params(ss.str());
    } catch (const ParamError &e) {
        throw ParamError(path + ": " + e.what());
    }
}

}  // namespace pm3r
