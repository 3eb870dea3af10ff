/* pm3r_variant.h: one name for each type and function of the core variant an application is
 * built against, so that one source serves both: -DPM3R_VARIANT_Q31 selects the fixed-point
 * core (pm3r_core_q31.h), otherwise the float core (pm3r_core_f32.h). The two headers have the
 * same shape (the same structs and functions, suffix _f32 or _q31). */
#ifndef PM3R_VARIANT_H
#define PM3R_VARIANT_H

#include <stdint.h>

#if defined(PM3R_VARIANT_Q31)
#include "pm3r/pm3r_core_q31.h"
#define PM3R_VARIANT_NAME "q31"
typedef pm3r_params_q31 pm3r_v_params;
typedef pm3r_instance_q31 pm3r_v_instance;
typedef pm3r_setpoint_q31 pm3r_v_setpoint;
typedef pm3r_wrench_q31 pm3r_v_wrench;
#define pm3r_v_init pm3r_init_q31
#define pm3r_v_ff_step pm3r_ff_step_q31
#define pm3r_v_ff_step_full pm3r_ff_step_full_q31
typedef pm3r_ff_q31 pm3r_v_ff;
typedef pm3r_ff_full_q31 pm3r_v_ff_full;
#else
#include "pm3r/pm3r_core_f32.h"
#define PM3R_VARIANT_NAME "f32"
typedef pm3r_params_f32 pm3r_v_params;
typedef pm3r_instance_f32 pm3r_v_instance;
typedef pm3r_setpoint_f32 pm3r_v_setpoint;
typedef pm3r_wrench_f32 pm3r_v_wrench;
#define pm3r_v_init pm3r_init_f32
#define pm3r_v_ff_step pm3r_ff_step_f32
#define pm3r_v_ff_step_full pm3r_ff_step_full_f32
typedef pm3r_ff_f32 pm3r_v_ff;
typedef pm3r_ff_full_f32 pm3r_v_ff_full;
#endif

/* One record of the inputs file and of the outputs file (see firmware/README.md). Every field
 * is 4 bytes wide, so these structs have no padding and the same layout on every target. */
typedef struct pm3r_v_input_record {
    pm3r_v_setpoint setpoint;
    pm3r_v_wrench wrench;
} pm3r_v_input_record;

typedef struct pm3r_v_output_record {
    int32_t full_status;
    pm3r_v_ff_full full;
    int32_t fast_status;
    pm3r_v_ff fast;
} pm3r_v_output_record;

_Static_assert(sizeof(pm3r_v_input_record) == sizeof(pm3r_v_setpoint) + sizeof(pm3r_v_wrench),
               "input record has padding");
_Static_assert(sizeof(pm3r_v_output_record) ==
                   2 * sizeof(int32_t) + sizeof(pm3r_v_ff_full) + sizeof(pm3r_v_ff),
               "output record has padding");

#endif
