/* fake_flash.c: the flash with power cuts (fake_flash.h). */
#include "fake_flash.h"

#include <string.h>

static uint32_t next_rng(fake_flash *f)
{
    f->rng ^= f->rng << 13;
    f->rng ^= f->rng >> 17;
    f->rng ^= f->rng << 5;
    return f->rng;
}

/* 1 if this step is the one the power goes at (the caller does the harm), else 0. */
static int cut_now(fake_flash *f)
{
    const long k = f->steps++;
    if (f->cut_at >= 0 && k == f->cut_at) {
        f->dead = 1;
        return 1;
    }
    return 0;
}

static int flash_erase(void *context, unsigned bank)
{
    fake_flash *f = context;
    if (f->dead || bank > 1u) {
        return -1;
    }
    if (cut_now(f)) {
        memset(f->bank[bank], 0xFF, FAKE_FLASH_BANK_BYTES / 2u);
        return -1;
    }
    memset(f->bank[bank], 0xFF, FAKE_FLASH_BANK_BYTES);
    return 0;
}

static int flash_program(void *context, unsigned bank, uint32_t offset, const uint8_t *data, uint32_t n)
{
    fake_flash *f = context;
    if (f->dead || bank > 1u || offset % PM3R_FLASH_UNIT != 0u || n % PM3R_FLASH_UNIT != 0u ||
        offset > FAKE_FLASH_BANK_BYTES || n > FAKE_FLASH_BANK_BYTES - offset) {
        return -1;
    }
    for (uint32_t u = 0; u < n; u += PM3R_FLASH_UNIT) {
        uint8_t *cell = &f->bank[bank][offset + u];
        for (unsigned b = 0; b < PM3R_FLASH_UNIT; ++b) {
            if (cell[b] != 0xFFu) {
                return -1;
            }
        }
        if (cut_now(f)) {
            for (unsigned b = 0; b < PM3R_FLASH_UNIT; ++b) {
                cell[b] = (uint8_t)(data[u + b] | (uint8_t)next_rng(f));
            }
            return -1;
        }
        memcpy(cell, data + u, PM3R_FLASH_UNIT);
    }
    return 0;
}

static int flash_read(void *context, unsigned bank, uint32_t offset, uint8_t *data, uint32_t n)
{
    fake_flash *f = context;
    if (f->dead || bank > 1u || offset > FAKE_FLASH_BANK_BYTES || n > FAKE_FLASH_BANK_BYTES - offset) {
        return -1;
    }
    memcpy(data, &f->bank[bank][offset], n);
    return 0;
}

void fake_flash_init(fake_flash *f, pm3r_flash *out)
{
    memset(f->bank, 0xFF, sizeof f->bank);
    f->steps = 0;
    f->cut_at = -1;
    f->dead = 0;
    f->rng = 0x2545F491u;
    out->context = f;
    out->bank_bytes = FAKE_FLASH_BANK_BYTES;
    out->erase = flash_erase;
    out->program = flash_program;
    out->read = flash_read;
}

void fake_flash_power_on(fake_flash *f)
{
    f->dead = 0;
    f->cut_at = -1;
}
