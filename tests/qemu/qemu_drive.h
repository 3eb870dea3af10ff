/* qemu_drive.h: judges what a Cortex-M drive image (firmware/port/cortexm/pm3r_drive_image.c)
 * printed against the reference. */
#ifndef PM3R_TEST_QEMU_DRIVE_H
#define PM3R_TEST_QEMU_DRIVE_H

/* output: the image's console text. variant: "f32" or "q31" (its tolerances). Each status line
 * ("status SEQ Q QD QDD TAU POWER THETA_CMD OMEGA_CMD TAU_CMD SATURATED") is compared with the
 * reference evaluated at that setpoint of the frame table (pm3r_drive_frames.h, exactly the
 * integers the image sent) on the default machine, node 1's chain, within the variant's
 * tolerances (tests/support/vectors.h); one status per setpoint, in order. Prints a line of
 * worst error / bound per quantity. Returns the number of failures (0: passed). */
int qemu_drive_check(const char *top, const char *label, const char *variant, const char *output);

#endif
