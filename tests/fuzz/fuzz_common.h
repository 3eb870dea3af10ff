/* fuzz_common.h: what the libFuzzer harnesses of tests/fuzz share: a failed invariant aborts
 * with its reason (libFuzzer then keeps the input as a crash), and a reader that takes fields
 * off the fuzzer's bytes, reading zeros once they run out (so every input is a whole case). */
#ifndef PM3R_FUZZ_COMMON_H
#define PM3R_FUZZ_COMMON_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FUZZ_CHECK(cond, ...)                                                                  \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "%s:%d: invariant failed: %s: ", __FILE__, __LINE__, #cond);       \
            fprintf(stderr, __VA_ARGS__);                                                      \
            fputc('\n', stderr);                                                               \
            abort();                                                                           \
        }                                                                                      \
    } while (0)

typedef struct fuzz_reader {
    const uint8_t *data;
    size_t size, pos;
} fuzz_reader;

static inline int fuzz_more(const fuzz_reader *r)
{
    return r->pos < r->size;
}

static inline uint8_t fuzz_u8(fuzz_reader *r)
{
    return r->pos < r->size ? r->data[r->pos++] : 0u;
}

static inline uint16_t fuzz_u16(fuzz_reader *r)
{
    const uint16_t lo = fuzz_u8(r);
    return (uint16_t)(lo | (uint16_t)(fuzz_u8(r) << 8));
}

static inline uint32_t fuzz_u32(fuzz_reader *r)
{
    const uint32_t lo = fuzz_u16(r);
    return lo | ((uint32_t)fuzz_u16(r) << 16);
}

static inline int16_t fuzz_i16(fuzz_reader *r)
{
    const uint16_t u = fuzz_u16(r);
    int16_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static inline int32_t fuzz_i32(fuzz_reader *r)
{
    const uint32_t u = fuzz_u32(r);
    int32_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

/* A value within +-limit (and up to 1/32767 past it at -32768, to hit the boundary), from two
 * bytes: limit * v / 32767. */
static inline int32_t fuzz_scaled(fuzz_reader *r, int32_t limit)
{
    const int64_t v = (int64_t)limit * fuzz_i16(r) / 32767;
    return v < INT32_MIN ? INT32_MIN : v > INT32_MAX ? INT32_MAX : (int32_t)v;
}

#endif
