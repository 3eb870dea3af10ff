/* fake_flash.h: a host fake of the Cortex-M port's flash (firmware/port/cortexm/pm3r_flash.h)
 * that can cut the power at any write step. Steps: an erase is one step, a program one step per
 * PM3R_FLASH_UNIT. The step the power goes at does harm, as a real one may: an erase cut leaves
 * the bank's first half erased and the rest as it was, a program cut leaves that unit with
 * random bits cleared (flash only clears bits). From then on every call fails. Programming a
 * unit that is not erased fails (a driver bug, which the tests must not hide). */
#ifndef FAKE_FLASH_H
#define FAKE_FLASH_H

#include <stdint.h>

#include "pm3r_flash.h"

#define FAKE_FLASH_BANK_BYTES 1024u

typedef struct fake_flash {
    uint8_t bank[2][FAKE_FLASH_BANK_BYTES];
    long steps;   /* write steps done (or begun) so far */
    long cut_at;  /* the step the power goes at (0: the first); -1 never */
    int dead;     /* the power went */
    uint32_t rng; /* the cut's random bits */
} fake_flash;

/* Both banks erased, no cut; *out set to use it. */
void fake_flash_init(fake_flash *f, pm3r_flash *out);

/* Power back (a reboot): calls work again, the banks as the cut left them; no cut planned. */
void fake_flash_power_on(fake_flash *f);

#endif
