/* vecrun_null.c: see vecrun_null.h. */
#include "vecrun_null.h"

pm3r_status vecrun_null_ff_step(const pm3r_v_instance *S, const pm3r_v_setpoint *in,
                                const pm3r_v_wrench *ext, pm3r_v_ff *out)
{
    (void)S;
    (void)in;
    (void)ext;
    (void)out;
    return PM3R_OK;
}

pm3r_status vecrun_null_ff_step_full(const pm3r_v_instance *S, const pm3r_v_setpoint *in,
                                     const pm3r_v_wrench *ext, pm3r_v_ff_full *out)
{
    (void)S;
    (void)in;
    (void)ext;
    (void)out;
    return PM3R_OK;
}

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
