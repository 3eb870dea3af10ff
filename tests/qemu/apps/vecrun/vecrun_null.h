/* vecrun_null.h: do-nothing functions with the signatures of the two step functions. Timing
 * N calls of these with the same loop as the real steps gives the loop's own overhead (the
 * loop, the argument set-up, the call and the return), which vecrun subtracts. They live in
 * their own translation unit so that the compiler cannot see that they are empty. */
#ifndef VECRUN_NULL_H
#define VECRUN_NULL_H

#include "pm3r_variant.h"

pm3r_status vecrun_null_ff_step(const pm3r_v_instance *S, const pm3r_v_setpoint *in,
                                const pm3r_v_wrench *ext, pm3r_v_ff *out);
pm3r_status vecrun_null_ff_step_full(const pm3r_v_instance *S, const pm3r_v_setpoint *in,
                                     const pm3r_v_wrench *ext, pm3r_v_ff_full *out);

/* A loop of `iterations` passes of two instructions each (subs, bne): a known number of
 * instructions, to measure how many instructions one timer tick is. */
void vecrun_spin(uint32_t iterations);

#endif
