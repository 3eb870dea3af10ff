/* Cortex-M4F on QEMU's mps2-an386 (ARM MPS2 AN386): 4 MiB of flash-like memory at 0, 4 MiB of
 * SRAM at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}
PM3R_STACK_SIZE = 16K;
INCLUDE common/sections.ld
