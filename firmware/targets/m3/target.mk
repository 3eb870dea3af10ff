# firmware/targets/m3/target.mk: Cortex-M3, no FPU: the fixed-point core, and the float core in
# soft float for comparison (firmware/README.md "Targets" says what each key means).
TARGET_NAME := Cortex-M3
TARGET_CFLAGS := -mcpu=cortex-m3 -mthumb -mfloat-abi=soft
TARGET_QEMU_MACHINE := mps2-an385
TARGET_CPU_HZ := 25000000
TARGET_VARIANTS := q31 f32
TARGET_DRIVE := q31
TARGET_VECRUN_BATCH := 64
TARGET_GOALS := full=5000 fast=3500 flash=12288 ram=1024 cycle=7000
