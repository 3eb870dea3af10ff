/* pm3r_flash.h: the small flash interface the Cortex-M port keeps its parameter set behind
 * (pm3r_param_flash.h). Two banks, each erased as one unit (a flash page or sector); a board
 * supplies the three functions for its controller, the tests a fake that can cut the power at
 * any step (tests/support/fake_flash.h), the QEMU images one in RAM.
 *
 * Semantics every implementation keeps: erase sets every byte of a bank to 0xFF; program writes
 * bytes at an offset that is a multiple of PM3R_FLASH_UNIT, n a multiple of it, into erased
 * bytes only; read copies bytes out. Each returns 0, or negative when it failed (or the power
 * went while it ran: what it left in the bank is then undefined). */
#ifndef PM3R_FLASH_H
#define PM3R_FLASH_H

#include <stdint.h>

/* The programming unit, bytes (a double word: what STM32G4/H7-class flash programs at once). */
#define PM3R_FLASH_UNIT 8u

typedef struct pm3r_flash {
    void *context;
    uint32_t bank_bytes; /* each bank's size, a multiple of PM3R_FLASH_UNIT */
    int (*erase)(void *context, unsigned bank);
    int (*program)(void *context, unsigned bank, uint32_t offset, const uint8_t *data, uint32_t n);
    int (*read)(void *context, unsigned bank, uint32_t offset, uint8_t *data, uint32_t n);
} pm3r_flash;

#endif
