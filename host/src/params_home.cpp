// params_home.cpp: the reference's parameter loading: the parameter library's parser and rules
// (params.cpp), then the one rule that needs the model, that the home pose assembles, inside
// the strokes, and passes the guard.
#include <sstream>

#include "model.hpp"

namespace pm3r {
namespace {

[[noreturn]] void refuse_home(const std::string &why) { throw ParamError("home: " + why); }

std::string fmt(double x) {
    std::ostringstream s;
    s << x;
    return s.str();
}

void check_home(const pm3r_ref_params &p) {
    pm3r_ref_input in{};
    for (int k = 0; k < 3; ++k) in.phi[k] = p.home[k];
    pm3r_ref_output out;
    try {
        out = evaluate(p, PM3R_REF_MAP_EXACT, in);
    } catch (const PoseError &e) {
        refuse_home(std::string("the home pose cannot be assembled: ") + e.what());
    }
    switch (out.guard) {
    case PM3R_REF_OK: break;
    case PM3R_REF_ERR_INPUT_LIMIT: refuse_home("outside limits.phi_max");
    case PM3R_REF_ERR_STROKE: refuse_home("a slider is outside its stroke at the home pose");
    case PM3R_REF_ERR_INVERSE_SINGULAR:
        refuse_home("inverse index " + fmt(out.inverse_index) + " below limits.inverse_index_min");
    case PM3R_REF_ERR_DIRECT_SINGULAR:
        refuse_home("direct index " + fmt(out.direct_index) + " below limits.direct_index_min");
    default: refuse_home("refused by the guard");
    }
}

}  // namespace

void check_params(const pm3r_ref_params &p) {
    check_fields(p);
    check_home(p);
}

pm3r_ref_params parse_params(const std::string &text) {
    const pm3r_ref_params p = parse_fields(text);
    check_home(p);
    return p;
}

pm3r_ref_params load_params_file(const std::string &path) {
    const pm3r_ref_params p = load_fields_file(path);
    try {
        check_home(p);
    } catch (const ParamError &e) {
        throw ParamError(path + ": " + e.what());
    }
    return p;
}

}  // namespace pm3r
