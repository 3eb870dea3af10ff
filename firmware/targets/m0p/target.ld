/* Cortex-M0+ on QEMU's microbit (BBC micro:bit v1, nRF51822, a Cortex-M0: ARMv6-M code runs
 * unchanged on it): 256 KiB of flash at 0, 16 KiB of RAM at 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 16K
}
PM3R_STACK_SIZE = 4K;
INCLUDE common/sections.ld
