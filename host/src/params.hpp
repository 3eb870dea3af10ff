// params.hpp: the parameter library's C++ face (libpm3r_params, pm3r_params.h): the parser and
// the rules on the values that need no model. The reference adds the home pose (model.hpp).
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>

#include "pm3r_params.h"

namespace pm3r {

// Thrown for a bad parameter file or value; the message names the key.
struct ParamError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// The file's fields, each checked by its rule, then check_fields. Throws ParamError.
pm3r_ref_params parse_fields(const std::string &json_text);
// The same from a file; every message starts with the path.
pm3r_ref_params load_fields_file(const std::string &path);
// The rules on the values (pm3r_params_check). Throws ParamError naming the key.
void check_fields(const pm3r_ref_params &p);

// The C ABI's way out: writes what (NUL-terminated, cut to err_len) to err if given, and
// returns code.
int report(char *err, size_t err_len, int code, const char *what);

// Runs body for a C ABI function: exceptions never cross it. Returns PM3R_REF_OK, or the code
// of what body threw (PM3R_REF_ERR_PARAM for a ParamError, code_of(e) for any other) with its
// message in err.
template <class F, class C>
int guarded(char *err, size_t err_len, F &&body, C &&code_of) {
    try {
        body();
        return report(err, err_len, PM3R_REF_OK, "");
    } catch (const ParamError &e) {
        return report(err, err_len, PM3R_REF_ERR_PARAM, e.what());
    } catch (const std::exception &e) {
        return report(err, err_len, code_of(e), e.what());
    }
}

}  // namespace pm3r
