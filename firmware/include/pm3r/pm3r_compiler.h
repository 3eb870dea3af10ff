/* pm3r_compiler.h: the compiler-specific spellings of the core and the drive application, in
 * one place, so that they build alike with GCC (the host and arm-none-eabi) and clang (the host
 * tests of make test-unit-clang, the fuzzers), and without the hints on any other C11 compiler.
 * restrict needs no macro: it is a C11 keyword, and no public header that C++ includes uses it. */
#ifndef PM3R_COMPILER_H
#define PM3R_COMPILER_H

/* PM3R_INLINE: a helper of the hot path, inlined even at -Os so that its shifts and indices
 * stay constants; PM3R_NOINLINE: kept out of line where a measured call is cheaper. GCC and
 * clang both define __GNUC__ and take these attributes. */
#if defined(__GNUC__)
#define PM3R_INLINE static inline __attribute__((always_inline))
#define PM3R_NOINLINE __attribute__((noinline))
#else
#define PM3R_INLINE static inline
#define PM3R_NOINLINE
#endif

/* PM3R_OPT_O2: GCC's -O2 without instruction scheduling for one function of an -Os build,
 * where measured both faster and smaller (the float core's kinematics on the M4F:
 * 1,178 -> 1,163 instructions a fast step, 140 bytes less). clang has no per-function
 * optimisation level and builds the function with the file's. */
#if defined(__GNUC__) && !defined(__clang__)
#define PM3R_OPT_O2 __attribute__((optimize("O2", "no-schedule-insns", "no-schedule-insns2")))
#else
#define PM3R_OPT_O2
#endif

/* PM3R_POISON_FLOAT, after a file's includes: any float or double in the rest of that file is
 * a compile error, not a soft-float call on an FPU-less core. GCC and clang both know the
 * pragma; another compiler only loses the check. */
#if defined(__GNUC__)
#define PM3R_POISON_FLOAT _Pragma("GCC poison float double")
#else
#define PM3R_POISON_FLOAT
#endif

#endif
