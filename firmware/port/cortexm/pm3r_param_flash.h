/* pm3r_param_flash.h: the Cortex-M port's store of the parameter set in force (pm3r_param.h),
 * in two flash banks behind pm3r_flash.h, so that a drive boots with the set last pushed.
 *
 * Each bank holds one record: a 16-byte header ("PM3R", a sequence number, the set's scalar
 * count, its ID), the set (PM3R_PARAM_SET_BYTES: the machine and the servo gains), and a CRC-32 of header and set, padded to
 * the programming unit with 0xFF. A record is valid when its magic and count are this
 * drive's, its CRC-32 matches and the set's CRC is its ID. A store writes the bank that does
 * not hold the newest valid record (erase, then program in order, the CRC last) with the next
 * sequence number; the other bank is not touched, so a power cut at any step leaves the old
 * record, or the new one once its CRC is written: the boot (pm3r_param_flash_load) takes the
 * valid record with the newer sequence number, never a mix of two, and finds the old one when
 * the new one is incomplete. */
#ifndef PM3R_PARAM_FLASH_H
#define PM3R_PARAM_FLASH_H

#include <stddef.h>
#include <stdint.h>

#include "pm3r/pm3r_drive.h"
#include "pm3r_flash.h"

/* The record's size in flash, bytes (a bank must hold at least this). */
#define PM3R_PARAM_FLASH_RECORD_BYTES \
    ((16u + PM3R_PARAM_SET_BYTES + 4u + PM3R_FLASH_UNIT - 1u) / PM3R_FLASH_UNIT * PM3R_FLASH_UNIT)

typedef struct pm3r_param_flash {
    const pm3r_flash *flash;
    int newest_bank;   /* the bank of the newest valid record, -1 if neither holds one */
    uint32_t newest_seq;
} pm3r_param_flash;

/* Reads both banks: 1 with *out, the gains of *gains and *id the newest valid record's set, 0
 * when neither holds a valid one (or the flash cannot be read: the drive then keeps its
 * compiled machine and gains). The set also meets the rules (pm3r_param_check,
 * pm3r_param_check_gains), else it is not taken. */
int pm3r_param_flash_load(pm3r_param_flash *s, const pm3r_flash *flash, pm3r_machine *out,
                          pm3r_drive_config *gains, uint32_t *id);

/* pm3r_port.store.write with context a pm3r_param_flash that pm3r_param_flash_load set up:
 * writes the set as the next record. 0, or -1 when the flash failed (the old record stays). */
int pm3r_param_flash_store(void *context, const uint8_t *set, size_t n, uint32_t id);

#endif
