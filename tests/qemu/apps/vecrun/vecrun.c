/* vecrun.c: runs the pm3r core over a vector file on a Cortex-M target (under QEMU, with
 * semihosted file I/O), and times it. Built once per image against that image's core library,
 * the same objects with the same flags as the shipped archive.
 *
 *   vecrun vectors PARAMS INPUTS OUTPUTS
 *       pm3r_v_init on PARAMS, then for every record of INPUTS the full path and the fast
 *       path, writing one record to OUTPUTS per input (layout: firmware/README.md). Prints the
 *       deepest stack the core's calls used (stack painting). Exit 0 unless a file or the
 *       parameters are bad: the host compares the statuses and values.
 *   vecrun icount PARAMS INPUTS CALLS
 *       times CALLS calls of each path over the records of INPUTS for which both paths return
 *       PM3R_OK, and the same loop around do-nothing functions, with SysTick. Prints raw tick
 *       counts and a calibration loop; tools/fw_icount.py turns them into instructions per
 *       step (run QEMU with -icount shift=0).
 *   vecrun products                       (fixed-point images only)
 *       checks the core's exact 32 x 32 -> 64 products, differences and sums of two and dot
 *       products (pm3r_mul64, pm3r_umul64, pm3r_mul64_diff/_sum, pm3r_dot3_64: Thumb-1
 *       assembly on ARMv6-M) against the compiler's 64-bit
 *       multiply, on edge values and pseudo-random operands; prints "products ok N" or the
 *       first mismatch.
 * Status 0 on success; 2 a file error, 3 bad parameters, 4 a product mismatch, 64 a usage
 * error. */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pm3r_variant.h"
#include "systick.h"
#include "vecrun_null.h"
#if defined(PM3R_VARIANT_Q31)
#include "pm3r_math_q31.h"
#endif

/* Records handled per batch: the batch is read, computed with no I/O in between (so the stack
 * measure sees only the core), then written. Small on boards with little RAM. */
#ifndef VECRUN_BATCH
#define VECRUN_BATCH 64
#endif
/* Records kept for timing, evenly spaced over the inputs file; the calls cycle through them.
 * The same number on every board, so that every image is timed on the same records. */
#define VECRUN_ICOUNT_RECORDS 24u

enum {
    VECRUN_OK = 0,
    VECRUN_ERR_FILE = 2,
    VECRUN_ERR_PARAMS = 3,
    VECRUN_ERR_PRODUCT = 4,
    VECRUN_ERR_USAGE = 64
};

/* Stack painting: the words between the stack's reserved bottom (linker script) and a margin
 * below the current stack pointer are set to a pattern before the core runs; the lowest word
 * changed afterwards is the deepest point the core reached. */
extern uint32_t __stack_limit__[];
#define STACK_PATTERN 0x5AC3A55Cu
#define STACK_MARGIN 16u /* bytes left unpainted just below SP */

static inline __attribute__((always_inline)) uintptr_t stack_pointer(void)
{
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}

/* Inlined, so that it runs in its caller's frame and paints nothing the caller is using. */
static inline __attribute__((always_inline)) void stack_paint(uintptr_t sp)
{
    for (volatile uint32_t *p = __stack_limit__; (uintptr_t)p < sp - STACK_MARGIN; ++p) {
        *p = STACK_PATTERN;
    }
}

/* Bytes of stack used below sp since stack_paint(sp); STACK_MARGIN when the core stayed
 * inside the margin. */
static uint32_t stack_used(uintptr_t sp)
{
    const volatile uint32_t *p = __stack_limit__;
    while ((uintptr_t)p < sp - STACK_MARGIN && *p == STACK_PATTERN) {
        ++p;
    }
    return (uint32_t)(sp - (uintptr_t)p);
}

static pm3r_v_instance instance;
static pm3r_v_input_record batch_in[VECRUN_BATCH];
static pm3r_v_output_record batch_out[VECRUN_BATCH];
static pm3r_v_input_record timed_in[VECRUN_ICOUNT_RECORDS];

/* Reads the params file (exactly one struct) and initialises the instance. */
static int load_instance(const char *path)
{
    static pm3r_v_params params;
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "vecrun: cannot open %s\n", path);
        return VECRUN_ERR_FILE;
    }
    unsigned char extra;
    const size_t got = fread(&params, 1, sizeof params, f);
    const size_t more = fread(&extra, 1, 1, f);
    (void)fclose(f);
    if (got != sizeof params || more != 0u) {
        fprintf(stderr, "vecrun: %s is not one params struct of %u bytes\n", path,
                (unsigned)sizeof params);
        return VECRUN_ERR_FILE;
    }
    const pm3r_status status = pm3r_v_init(&instance, &params);
    if (status != PM3R_OK) {
        fprintf(stderr, "vecrun: init refused the parameters: %s\n", pm3r_status_str(status));
        return VECRUN_ERR_PARAMS;
    }
    return VECRUN_OK;
}

/* Reads up to `max` whole records; sets *count. A partial record is a file error. */
static int read_records(FILE *f, pm3r_v_input_record *records, size_t max, size_t *count)
{
    const size_t bytes = fread(records, 1, max * sizeof *records, f);
    if (bytes % sizeof *records != 0u || ferror(f)) {
        fprintf(stderr, "vecrun: inputs file is not a whole number of %u-byte records\n",
                (unsigned)sizeof *records);
        return VECRUN_ERR_FILE;
    }
    *count = bytes / sizeof *records;
    return VECRUN_OK;
}

/* The instance from params_path, and inputs_path opened for reading into *in. */
static int start(const char *params_path, const char *inputs_path, FILE **in)
{
    const int status = load_instance(params_path);
    if (status != VECRUN_OK) {
        return status;
    }
    *in = fopen(inputs_path, "rb");
    if (*in == NULL) {
        fprintf(stderr, "vecrun: cannot open %s\n", inputs_path);
        return VECRUN_ERR_FILE;
    }
    return VECRUN_OK;
}

static int run_vectors(const char *params_path, const char *inputs_path, const char *outputs_path)
{
    FILE *in = NULL;
    int status = start(params_path, inputs_path, &in);
    if (status != VECRUN_OK) {
        return status;
    }
    FILE *out = fopen(outputs_path, "wb");
    if (out == NULL) {
        fprintf(stderr, "vecrun: cannot create %s\n", outputs_path);
        (void)fclose(in);
        return VECRUN_ERR_FILE;
    }
    uint32_t records = 0, full_ok = 0, fast_ok = 0, stack_max = 0;
    for (;;) {
        size_t n = 0;
        status = read_records(in, batch_in, VECRUN_BATCH, &n);
        if (status != VECRUN_OK || n == 0u) {
            break;
        }
        /* A step that refuses writes nothing: its output stays zero. */
        memset(batch_out, 0, n * sizeof batch_out[0]);
        const uintptr_t sp = stack_pointer();
        stack_paint(sp);
        for (size_t i = 0; i < n; ++i) {
            batch_out[i].full_status = (int32_t)pm3r_v_ff_step_full(
                &instance, &batch_in[i].setpoint, &batch_in[i].wrench, &batch_out[i].full);
            batch_out[i].fast_status = (int32_t)pm3r_v_ff_step(
                &instance, &batch_in[i].setpoint, &batch_in[i].wrench, &batch_out[i].fast);
        }
        const uint32_t used = stack_used(sp);
        stack_max = used > stack_max ? used : stack_max;
        for (size_t i = 0; i < n; ++i) {
            full_ok += batch_out[i].full_status == PM3R_OK ? 1u : 0u;
            fast_ok += batch_out[i].fast_status == PM3R_OK ? 1u : 0u;
        }
        if (fwrite(batch_out, sizeof batch_out[0], n, out) != n) {
            fprintf(stderr, "vecrun: cannot write %s\n", outputs_path);
            status = VECRUN_ERR_FILE;
            break;
        }
        records += (uint32_t)n;
    }
    (void)fclose(in);
    if (fclose(out) != 0 && status == VECRUN_OK) {
        fprintf(stderr, "vecrun: cannot write %s\n", outputs_path);
        status = VECRUN_ERR_FILE;
    }
    if (status == VECRUN_OK) {
        printf("vecrun %s: %" PRIu32 " records, full path ok %" PRIu32 ", fast path ok %" PRIu32
               ", stack %" PRIu32 " bytes (measured)\n",
               PM3R_VARIANT_NAME, records, full_ok, fast_ok, stack_max);
    }
    return status;
}

/* The timed loops. Each pair (real, null) is the same loop around a different callee, so the
 * difference is the callee's own instructions. The output goes to one buffer each time: its
 * cache behaviour does not matter, QEMU counts instructions, not cycles. */
#define TIMED_LOOP(fn, out_var, ticks_var)                                                     \
    do {                                                                                       \
        const pm3r_v_input_record *p = timed_in;                                               \
        const pm3r_v_input_record *const end = timed_in + kept;                                \
        uint32_t acc = 0;                                                                      \
        pm3r_systick_start();                                                                  \
        const uint32_t t0 = pm3r_systick_now();                                                \
        for (uint32_t k = 0; k < calls; ++k) {                                                 \
            acc += (uint32_t)fn(&instance, &p->setpoint, &p->wrench, &(out_var));              \
            if (++p == end) {                                                                  \
                p = timed_in;                                                                  \
            }                                                                                  \
        }                                                                                      \
        (ticks_var) = pm3r_systick_elapsed(t0, pm3r_systick_now());                            \
        wrapped |= pm3r_systick_wrapped();                                                     \
        refused += acc;                                                                        \
    } while (0)

static int run_icount(const char *params_path, const char *inputs_path, const char *calls_text)
{
    const long calls_arg = strtol(calls_text, NULL, 10);
    if (calls_arg <= 0 || calls_arg > 1000000) {
        fprintf(stderr, "vecrun: CALLS must be 1..1000000\n");
        return VECRUN_ERR_USAGE;
    }
    const uint32_t calls = (uint32_t)calls_arg;
    FILE *in = NULL;
    int status = start(params_path, inputs_path, &in);
    if (status != VECRUN_OK) {
        return status;
    }
    /* Every stride-th record, of those both paths accept: a refused record returns early and
     * would make the step look cheaper than it is. */
    long file_bytes = -1;
    if (fseek(in, 0, SEEK_END) == 0) {
        file_bytes = ftell(in);
    }
    if (file_bytes < 0 || fseek(in, 0, SEEK_SET) != 0) {
        fprintf(stderr, "vecrun: cannot size %s\n", inputs_path);
        (void)fclose(in);
        return VECRUN_ERR_FILE;
    }
    const size_t records = (size_t)file_bytes / sizeof(pm3r_v_input_record);
    const size_t stride = records > VECRUN_ICOUNT_RECORDS ? records / VECRUN_ICOUNT_RECORDS : 1u;
    size_t kept = 0, total = 0;
    static pm3r_v_ff_full full;
    static pm3r_v_ff fast;
    for (;;) {
        size_t n = 0;
        status = read_records(in, batch_in, VECRUN_BATCH, &n);
        if (status != VECRUN_OK || n == 0u) {
            break;
        }
        for (size_t i = 0; i < n && kept < VECRUN_ICOUNT_RECORDS; ++i) {
            if ((total + i) % stride == 0u &&
                pm3r_v_ff_step_full(&instance, &batch_in[i].setpoint, &batch_in[i].wrench,
                                    &full) == PM3R_OK &&
                pm3r_v_ff_step(&instance, &batch_in[i].setpoint, &batch_in[i].wrench, &fast) ==
                    PM3R_OK) {
                timed_in[kept++] = batch_in[i];
            }
        }
        total += n;
    }
    (void)fclose(in);
    if (status != VECRUN_OK) {
        return status;
    }
    if (kept == 0u) {
        fprintf(stderr, "vecrun: no record of %s passes both paths\n", inputs_path);
        return VECRUN_ERR_FILE;
    }

    uint32_t refused = 0, full_ticks, fast_ticks, null_full_ticks, null_fast_ticks;
    int wrapped = 0;
    /* Calibration: a loop of a known number of instructions. */
    const uint32_t spin = 1000000u;
    pm3r_systick_start();
    const uint32_t s0 = pm3r_systick_now();
    vecrun_spin(spin);
    const uint32_t spin_ticks = pm3r_systick_elapsed(s0, pm3r_systick_now());
    wrapped |= pm3r_systick_wrapped();
    TIMED_LOOP(pm3r_v_ff_step_full, full, full_ticks);
    TIMED_LOOP(vecrun_null_ff_step_full, full, null_full_ticks);
    TIMED_LOOP(pm3r_v_ff_step, fast, fast_ticks);
    TIMED_LOOP(vecrun_null_ff_step, fast, null_fast_ticks);
    if (wrapped) {
        fprintf(stderr, "vecrun: a timed loop took 2^24 ticks or more; ask for fewer calls\n");
        return VECRUN_ERR_USAGE;
    }
    if (refused != 0u) {
        fprintf(stderr, "vecrun: a timed call refused a record it had accepted\n");
        return VECRUN_ERR_FILE;
    }
    printf("icount variant=%s records=%u of=%u calls=%" PRIu32 " spin_instructions=%" PRIu32
           " spin_ticks=%" PRIu32 " full_ticks=%" PRIu32 " null_full_ticks=%" PRIu32
           " fast_ticks=%" PRIu32 " null_fast_ticks=%" PRIu32 "\n",
           PM3R_VARIANT_NAME, (unsigned)kept, (unsigned)total, calls, 2u * spin, spin_ticks,
           full_ticks, null_full_ticks, fast_ticks, null_fast_ticks);
    return VECRUN_OK;
}

#if defined(PM3R_VARIANT_Q31)
/* One pair: the core's products against the compiler's (__aeabi_lmul on ARMv6-M, UMULL/SMULL
 * elsewhere). Returns 1 on a mismatch, after printing it. */
static int check_product(uint32_t a, uint32_t b)
{
    const int64_t s_want = (int64_t)(int32_t)a * (int64_t)(int32_t)b;
    const uint64_t u_want = (uint64_t)a * (uint64_t)b;
    const int64_t s_got = pm3r_mul64((int32_t)a, (int32_t)b);
    const uint64_t u_got = pm3r_umul64(a, b);
    if (s_got != s_want || u_got != u_want) {
        /* in 32-bit halves: this newlib's printf has no 64-bit conversions */
        printf("products mismatch a=0x%08" PRIx32 " b=0x%08" PRIx32 " signed 0x%08" PRIx32
               "%08" PRIx32 " want 0x%08" PRIx32 "%08" PRIx32 " unsigned 0x%08" PRIx32 "%08" PRIx32
               " want 0x%08" PRIx32 "%08" PRIx32 "\n",
               a, b, (uint32_t)((uint64_t)s_got >> 32), (uint32_t)s_got,
               (uint32_t)((uint64_t)s_want >> 32), (uint32_t)s_want, (uint32_t)(u_got >> 32),
               (uint32_t)u_got, (uint32_t)(u_want >> 32), (uint32_t)u_want);
        return 1;
    }
    return 0;
}

static int run_products(void)
{
    /* the halves' edges (0, 1, 2^15 - 1, 2^15, 2^16 - 1, 2^16), the words' and their signs */
    static const uint32_t edge[] = {
        0u,          1u,          2u,          0x7FFFu,     0x8000u,     0xFFFFu,
        0x10000u,    0x10001u,    0x7FFF8000u, 0x7FFFFFFFu, 0x80000000u, 0x80000001u,
        0xFFFF0000u, 0xFFFF7FFFu, 0xFFFF8000u, 0xFFFFFFFEu, 0xFFFFFFFFu, 0x12345678u,
        0xDEADBEEFu, 0x00018000u, 0x8000FFFFu, 0x7FFF0001u,
    };
    const size_t n_edge = sizeof edge / sizeof edge[0];
    uint32_t checked = 0u;
    for (size_t i = 0; i < n_edge; ++i) {
        for (size_t j = 0; j < n_edge; ++j) {
            if (check_product(edge[i], edge[j]) != 0) {
                return VECRUN_ERR_PRODUCT;
            }
            ++checked;
        }
    }
    uint32_t x = 2463534242u; /* xorshift32 */
    for (uint32_t k = 0; k < 20000u; ++k) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        const uint32_t a = x;
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        /* every fourth pair with a short second factor, as the core's coefficients often are */
        const uint32_t b = (k & 3u) == 0u ? (uint32_t)((int32_t)x >> 16) : x;
        if (check_product(a, b) != 0) {
            return VECRUN_ERR_PRODUCT;
        }
        /* a b - c d and a b + c d (pm3r_mul64_diff, pm3r_mul64_sum: one call each on
         * ARMv6-M), c and d scrambled from a and b */
        const uint32_t c = x * 2654435761u, d = a ^ b;
        const int64_t diff_want =
            (int64_t)(int32_t)a * (int32_t)b - (int64_t)(int32_t)c * (int32_t)d;
        const int64_t diff_got = pm3r_mul64_diff((int32_t)a, (int32_t)b, (int32_t)c, (int32_t)d);
        const int64_t sum_want =
            (int64_t)(int32_t)a * (int32_t)b + (int64_t)(int32_t)c * (int32_t)d;
        const int64_t sum_got = pm3r_mul64_sum((int32_t)a, (int32_t)b, (int32_t)c, (int32_t)d);
        if (diff_got != diff_want || sum_got != sum_want) {
            printf("products mismatch in a b -+ c d, a=0x%08" PRIx32 " b=0x%08" PRIx32
                   " c=0x%08" PRIx32 " d=0x%08" PRIx32 "\n", a, b, c, d);
            return VECRUN_ERR_PRODUCT;
        }
        checked += 3u;
    }
    /* dot products of three (pm3r_dot3_64: one call on ARMv6-M), one factor within 2^30 per
     * component as the core's are, the other any word */
    for (uint32_t k = 0; k < 5000u; ++k) {
        int32_t va[3], vb[3];
        int64_t want = 0;
        for (int c = 0; c < 3; ++c) {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            va[c] = (int32_t)x >> 1;
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            vb[c] = (k & 1u) == 0u ? (int32_t)x : (int32_t)(x | 0x80000000u);
            want += (int64_t)va[c] * (int64_t)vb[c];
        }
        const int64_t got = pm3r_dot3_64(va, vb);
        if (got != want) {
            printf("products mismatch in a dot product at %" PRIu32 ": 0x%08" PRIx32 "%08" PRIx32
                   " want 0x%08" PRIx32 "%08" PRIx32 "\n",
                   k, (uint32_t)((uint64_t)got >> 32), (uint32_t)got,
                   (uint32_t)((uint64_t)want >> 32), (uint32_t)want);
            return VECRUN_ERR_PRODUCT;
        }
        ++checked;
    }
    printf("products ok %" PRIu32 "\n", checked);
    return VECRUN_OK;
}
#endif

int main(int argc, char **argv)
{
#if defined(PM3R_VARIANT_Q31)
    if (argc == 2 && strcmp(argv[1], "products") == 0) {
        return run_products();
    }
#endif
    if (argc == 5 && strcmp(argv[1], "vectors") == 0) {
        return run_vectors(argv[2], argv[3], argv[4]);
    }
    if (argc == 5 && strcmp(argv[1], "icount") == 0) {
        return run_icount(argv[2], argv[3], argv[4]);
    }
    fprintf(stderr, "usage: vecrun vectors PARAMS INPUTS OUTPUTS | icount PARAMS INPUTS CALLS\n");
    return VECRUN_ERR_USAGE;
}
