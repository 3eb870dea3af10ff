/* sizeprobe.c: the smallest image that calls the core's public functions: startup code, the
 * core and whatever the core pulls in from libgcc and newlib's libm/libc, with no stdio. It is
 * linked only to measure what the core costs in flash and RAM on each target (firmware.mk
 * reports it); it is never run. Its inputs come through volatile reads so that the compiler
 * must keep every call. */

#include <stddef.h>

#include "pm3r_variant.h"
#include "startup.h"

static volatile unsigned char params_bytes[sizeof(pm3r_v_params)];
static volatile unsigned char input_bytes[sizeof(pm3r_v_input_record)];
static pm3r_v_instance instance;
static pm3r_v_ff_full full;
static pm3r_v_ff fast;

int pm3r_target_main(void)
{
    pm3r_v_params params;
    pm3r_v_input_record input;
    unsigned char *dst = (unsigned char *)&params;
    for (size_t i = 0; i < sizeof params; ++i) {
        dst[i] = params_bytes[i];
    }
    dst = (unsigned char *)&input;
    for (size_t i = 0; i < sizeof input; ++i) {
        dst[i] = input_bytes[i];
    }
    pm3r_status status = pm3r_v_init(&instance, &params);
    if (status == PM3R_OK) {
        status = pm3r_v_ff_step_full(&instance, &input.setpoint, &input.wrench, &full);
    }
    if (status == PM3R_OK) {
        status = pm3r_v_ff_step(&instance, &input.setpoint, &input.wrench, &fast);
    }
    /* The results reach the exit status, so no call is dead code. */
    const unsigned char *bytes = (const unsigned char *)&full;
    unsigned sum = 0;
    for (size_t i = 0; i < sizeof full; ++i) {
        sum += bytes[i];
    }
    bytes = (const unsigned char *)&fast;
    for (size_t i = 0; i < sizeof fast; ++i) {
        sum += bytes[i];
    }
    return (int)status + (int)(sum & 1u);
}
