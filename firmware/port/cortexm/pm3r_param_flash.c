/* pm3r_param_flash.c: the parameter set in two flash banks (pm3r_param_flash.h). */
#include "pm3r_param_flash.h"

#include <string.h>

/* Record layout, bytes: 0 magic "PM3R", 4 sequence number, 8 scalar count, 12 set ID, 16 the
 * set, then the CRC-32 of bytes 0 .. 16 + set, then 0xFF to the programming unit. Integers
 * little-endian. */
#define REC_SET 16u
#define REC_CRC (REC_SET + PM3R_PARAM_SET_BYTES)
static const uint8_t magic[4] = {'P', 'M', '3', 'R'};

static void put32(uint8_t *p, uint32_t v)
{
    for (unsigned b = 0; b < 4u; ++b) {
        p[b] = (uint8_t)(v >> (8u * b));
    }
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* One record in RAM (static: no heap, no 900 bytes of stack). */
static uint8_t rec[PM3R_PARAM_FLASH_RECORD_BYTES];

/* Reads bank b's record into rec: 1 when valid (*seq its sequence number), else 0. */
static int read_valid(const pm3r_flash *f, unsigned b, uint32_t *seq)
{
    if (f->read(f->context, b, 0u, rec, sizeof rec) != 0 || memcmp(rec, magic, sizeof magic) != 0 ||
        get32(rec + 8) != PM3R_PARAM_SET_COUNT ||
        pm3r_param_crc32(0u, rec, REC_CRC) != get32(rec + REC_CRC) ||
        pm3r_param_crc32(0u, rec + REC_SET, PM3R_PARAM_SET_BYTES) != get32(rec + 12)) {
        return 0;
    }
    *seq = get32(rec + 4);
    return 1;
}

int pm3r_param_flash_load(pm3r_param_flash *s, const pm3r_flash *flash, pm3r_machine *out,
                          pm3r_drive_config *gains, uint32_t *id)
{
    s->flash = flash;
    s->newest_bank = -1;
    s->newest_seq = 0u;
    if (flash == NULL || flash->bank_bytes < PM3R_PARAM_FLASH_RECORD_BYTES) {
        return 0;
    }
    uint32_t seq[2] = {0u, 0u};
    const int ok0 = read_valid(flash, 0u, &seq[0]);
    const int ok1 = read_valid(flash, 1u, &seq[1]);
    if (!ok0 && !ok1) {
        return 0;
    }
    /* The newer by serial number arithmetic (a wrap of 2^32 stores is no concern, but costs
     * nothing). */
    const unsigned b = !ok1 ? 0u : !ok0 ? 1u : (int32_t)(seq[1] - seq[0]) > 0 ? 1u : 0u;
    if (read_valid(flash, b, &seq[b]) != 1) {
        return 0;
    }
    pm3r_machine m;
    pm3r_drive_config g = *gains;
    pm3r_param_decode(rec + REC_SET, &m, &g);
    pm3r_param_verdict v;
    if (pm3r_param_check(&m, &v) != 0 || pm3r_param_check_gains(&g, &v) != 0) {
        return 0;
    }
    s->newest_bank = (int)b;
    s->newest_seq = seq[b];
    *out = m;
    *gains = g;
    *id = get32(rec + 12);
    return 1;
}

int pm3r_param_flash_store(void *context, const uint8_t *set, size_t n, uint32_t id)
{
    pm3r_param_flash *s = context;
    if (s == NULL || s->flash == NULL || n != PM3R_PARAM_SET_BYTES ||
        s->flash->bank_bytes < PM3R_PARAM_FLASH_RECORD_BYTES) {
        return -1;
    }
    const pm3r_flash *f = s->flash;
    const unsigned b = s->newest_bank == 0 ? 1u : 0u;
    const uint32_t seq = s->newest_bank < 0 ? 1u : s->newest_seq + 1u;
    memset(rec, 0xFF, sizeof rec);
    memcpy(rec, magic, sizeof magic);
    put32(rec + 4, seq);
    put32(rec + 8, PM3R_PARAM_SET_COUNT);
    put32(rec + 12, id);
    memcpy(rec + REC_SET, set, n);
    put32(rec + REC_CRC, pm3r_param_crc32(0u, rec, REC_CRC));
    /* The CRC's unit last: until it is written the record is not valid. */
    const uint32_t last = (REC_CRC / PM3R_FLASH_UNIT) * PM3R_FLASH_UNIT;
    if (f->erase(f->context, b) != 0 || f->program(f->context, b, 0u, rec, last) != 0 ||
        f->program(f->context, b, last, rec + last, (uint32_t)sizeof rec - last) != 0) {
        return -1;
    }
    /* Read back: a store that did not take is a failure, and the old record is still the
     * newest. */
    uint32_t back = 0u;
    if (read_valid(f, b, &back) != 1 || back != seq) {
        return -1;
    }
    s->newest_bank = (int)b;
    s->newest_seq = seq;
    return 0;
}
