# firmware/targets/m4f/target.mk: Cortex-M4F, hard float (one folder per target; firmware/README.md
# "Targets" says what each key means). Read by firmware/firmware.mk, firmware/app.mk and
# tools/fw_targets.py (for fw_report.py, fw_icount.py, bench_run.py): plain `KEY := value` lines.
TARGET_NAME := Cortex-M4F
TARGET_CFLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
TARGET_QEMU_MACHINE := mps2-an386
TARGET_CPU_HZ := 25000000
TARGET_VARIANTS := f32
TARGET_DRIVE := f32
TARGET_VECRUN_BATCH := 64
# Goals, for the first variant: QEMU instructions per core step, core flash (bytes, with the
# library code it pulls in), static data plus worst stack (bytes), one whole control cycle of
# the drive image (instructions).
TARGET_GOALS := full=1500 fast=1000 flash=16384 ram=2048 cycle=2500
