/* vecrun_null.c: see vecrun_null.h. */
#include "vecrun_null.h"

/* One body for both null steps (they differ only in the output's type): every argument is
 * ignored and the step reports success. */
#define VECRUN_NULL_STEP(name, out_type)                                                       \
    pm3r_status name(const pm3r_v_instance *S, const pm3r_v_setpoint *in,                      \
                     const pm3r_v_wrench *ext, out_type *out)                                  \
    {                                                                                          \
        (void)S;                                                                               \
        (void)in;                                                                              \
        (void)ext;                                                                             \
        (void)out;                                                                             \
        return PM3R_OK;                                                                        \
    }

VECRUN_NULL_STEP(vecrun_null_ff_step, pm3r_v_ff)
VECRUN_NULL_STEP(vecrun_null_ff_step_full, pm3r_v_ff_full)

void vecrun_spin(uint32_t iterations)
{
    if (iterations == 0u) {
        return;
    }
    /* Exactly 2 * iterations instructions in the loop (Thumb-1 encodings: ARMv6-M too). */
    __asm__ volatile("1:\n\t"
                     "subs %0, %0, #1\n\t"
                     "bne 1b"
                     : "+l"(iterations)
                     :
                     : "cc");
}
