/* Cortex-M3 on QEMU's mps2-an385 (ARM MPS2 AN385): 4 MiB of flash-like memory at 0, 4 MiB of
 * SRAM at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}
PM3R_STACK_SIZE = 16K;
INCLUDE common/sections.ld
