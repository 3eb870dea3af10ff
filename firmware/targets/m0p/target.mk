# firmware/targets/m0p/target.mk: Cortex-M0+ (ARMv6-M, no FPU, no 32x32->64 multiply), run on
# QEMU's micro:bit, an M0 with the same instruction set (firmware/README.md "Targets").
TARGET_NAME := Cortex-M0+
# -masm-syntax-unified: inline asm in unified syntax on Thumb-1 too (as on ARMv7-M).
TARGET_CFLAGS := -mcpu=cortex-m0plus -mthumb -mfloat-abi=soft -masm-syntax-unified
TARGET_QEMU_MACHINE := microbit
TARGET_CPU_HZ := 16000000
TARGET_VARIANTS := q31 f32
TARGET_DRIVE := q31
# 16 setpoints buffered, not pm3r_drive.h's 32: with 32 the image's static data and its 4 KiB
# stack exceed the 16 KiB of RAM (by 128 bytes, with the parameter service's set and the QEMU
# store's two banks in RAM). A host may then lead this drive by at most 14 periods.
TARGET_DRIVE_KNOTS := 16
# vecrun's batch of records in RAM (the micro:bit has 16 KiB).
TARGET_VECRUN_BATCH := 4
# Goals (firmware/README.md "Targets"); soft_speedup: the q31 full path at least this many
# times faster than the float core in soft float.
TARGET_GOALS := full=25000 flash=16384 ram=2048 soft_speedup=5
