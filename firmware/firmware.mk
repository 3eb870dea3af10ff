# firmware/: the portable core, built for the host (tests) and for Cortex-M targets.
# Core sources: firmware/src/core/*_f32.c (float), *_q31.c (fixed point), the rest shared.
# Listed, not globbed: a source that goes missing is an error here, never a smaller build.
FW_CORE_SRC := $(addprefix firmware/src/core/,pm3r_ff_f32.c pm3r_ff_q31.c pm3r_fk_f32.c pm3r_init_f32.c \
  pm3r_init_q31.c pm3r_kin_f32.c pm3r_kin_q31.c pm3r_math_q31.c pm3r_status.c)
$(foreach f,$(FW_CORE_SRC),$(if $(wildcard $(f)),,$(error firmware/firmware.mk: $(f) is listed in FW_CORE_SRC but missing)))
FW_HOST_DIR := $(BUILD)/fw-host
FW_HOST_LIB := $(FW_HOST_DIR)/plain/libpm3r_core.a
FW_HOST_LIB_SAN := $(FW_HOST_DIR)/san/libpm3r_core.a
FW_HOST_CFLAGS := $(CWARN) -g -Ifirmware/include -Ifirmware/src/core -MMD -MP -fno-math-errno

$(FW_HOST_DIR)/plain/%.o: firmware/src/core/%.c $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(FW_HOST_CFLAGS) -O2 -c $< -o $@
$(FW_HOST_DIR)/san/%.o: firmware/src/core/%.c $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(FW_HOST_CFLAGS) -O1 $(SANITIZE) -c $< -o $@

$(FW_HOST_LIB): $(patsubst firmware/src/core/%.c,$(FW_HOST_DIR)/plain/%.o,$(FW_CORE_SRC))
	@rm -f $@
	$(AR) rcs $@ $^
$(FW_HOST_LIB_SAN): $(patsubst firmware/src/core/%.c,$(FW_HOST_DIR)/san/%.o,$(FW_CORE_SRC))
	@rm -f $@
	$(AR) rcs $@ $^

-include $(wildcard $(FW_HOST_DIR)/*/*.d)

# ---------------------------------------------------------------------------------------------
# Cortex-M images (`make firmware`): see firmware/README.md.
# A target is CPU_VARIANT: the core variant (f32 float, q31 fixed point) built for one CPU. Each
# CPU is a folder firmware/targets/CPU/ holding target.mk (its compiler flags, QEMU machine,
# SysTick clock, core variants, drive image variant and goals) and target.ld (its memory map):
# the CPUs and the targets are those folders, nothing else lists them.
#   m4f  Cortex-M4F, hard float     QEMU mps2-an386   f32 (the float core as shipped)
#   m3   Cortex-M3, no FPU          QEMU mps2-an385   q31, and f32 in soft float to compare
#   m0p  Cortex-M0+, no FPU         QEMU microbit     q31, and f32 in soft float to compare
# For each target: build/fw/TARGET/libpm3r_core.a (the shipped library), vecrun_TARGET.elf (the
# QEMU test and timing application, linked against that very archive) and sizeprobe_TARGET.elf
# (the core alone, to measure it). Every target is built: none is dropped for a missing source.
FW_DIR := $(BUILD)/fw
FW_CC := arm-none-eabi-gcc
FW_AR := arm-none-eabi-ar
FW_SIZE := arm-none-eabi-size
# -Os, not -O2: as fast or faster on M4F and M0+, a fifth slower on M3 (q31), and a third to
# three fifths of the code; measurements in firmware/README.md. `make firmware FW_OPT=-O2` for
# the other (everything, the core included, is rebuilt with it); FW_OPT_CPU for one CPU.
FW_OPT ?= -Os
FW_TARGET_DIRS := $(sort $(dir $(wildcard firmware/targets/*/target.mk)))
FW_CPUS := $(patsubst firmware/targets/%/,%,$(FW_TARGET_DIRS))
$(if $(FW_CPUS),,$(error firmware/firmware.mk: no firmware/targets/*/target.mk))
# The keys every target.mk sets (TARGET_DRIVE may be empty: no drive image for that CPU;
# TARGET_DRIVE_KNOTS, the drive image's setpoint buffer, empty for pm3r_drive.h's default).
FW_TARGET_KEYS := NAME CFLAGS QEMU_MACHINE CPU_HZ VARIANTS VECRUN_BATCH
define FW_LOAD_TARGET
$(foreach k,$(FW_TARGET_KEYS) DRIVE DRIVE_KNOTS,TARGET_$(k) :=
)
include firmware/targets/$(1)/target.mk
$$(foreach k,$(FW_TARGET_KEYS),$$(if $$(TARGET_$$(k)),,$$(error firmware/targets/$(1)/target.mk: TARGET_$$(k) is not set)))
$$(if $$(filter-out f32 q31,$$(TARGET_VARIANTS) $$(TARGET_DRIVE)),$$(error firmware/targets/$(1)/target.mk: variants are f32 and q31))
$$(if $$(wildcard firmware/targets/$(1)/target.ld),,$$(error firmware/targets/$(1)/target.ld is missing))
FW_CPU_$(1) := $$(TARGET_CFLAGS)
FW_LDS_$(1) := $(1)/target.ld
FW_BOARD_$(1) := $$(TARGET_QEMU_MACHINE)
FW_BATCH_$(1) := $$(TARGET_VECRUN_BATCH)
FW_HZ_$(1) := $$(TARGET_CPU_HZ)
FW_VARIANTS_$(1) := $$(TARGET_VARIANTS)
FW_DRIVE_$(1) := $$(TARGET_DRIVE)
FW_KNOTS_$(1) := $$(TARGET_DRIVE_KNOTS)
FW_OPT_$(1) ?= $$(FW_OPT)
endef
$(foreach c,$(FW_CPUS),$(eval $(call FW_LOAD_TARGET,$(c))))
FW_TARGET_MKS := $(addsuffix target.mk,$(FW_TARGET_DIRS))
FW_ALL_TARGETS := $(foreach c,$(FW_CPUS),$(addprefix $(c)_,$(FW_VARIANTS_$(c))))
# Flags of every target object. The core's objects also write their stack use (.su) and call
# graph with stack use (.ci), which tools/fw_report.py reads.
FW_CFLAGS := $(CWARN) -g -ffunction-sections -fdata-sections -fno-common \
  -fno-math-errno -Ifirmware/include -Ifirmware/src/core -MMD -MP
FW_CORE_CFLAGS := $(FW_CFLAGS) -fstack-usage -fcallgraph-info=su
FW_APP_CFLAGS := $(FW_CFLAGS) -Ifirmware/targets/common
# The QEMU test applications (tests/qemu/apps/: vecrun, sizeprobe, smoke), not the drive.
FW_TESTAPP_DIR := tests/qemu/apps
FW_TESTAPP_CFLAGS := $(FW_APP_CFLAGS) -I$(FW_TESTAPP_DIR)/common
FW_LDFLAGS := -nostartfiles -Wl,--gc-sections -Wl,--fatal-warnings -Lfirmware/targets

fw_cpu = $(word 1,$(subst _, ,$(1)))
fw_variant = $(word 2,$(subst _, ,$(1)))
FW_CORE_SHARED := $(filter-out %_f32.c %_q31.c,$(FW_CORE_SRC))
FW_CORE_SRC_f32 := $(filter %_f32.c,$(FW_CORE_SRC))
FW_CORE_SRC_q31 := $(filter %_q31.c,$(FW_CORE_SRC))
FW_TARGETS := $(FW_ALL_TARGETS)

FW_COMMON_SRC := firmware/targets/common/startup.c firmware/targets/common/semihost.c

# One file per CPU holding its compiler flags, rewritten only when they change (make
# FW_OPT=-O2 ...): every object depends on it, so no object built with other flags survives.
fw_flags = $(FW_CPU_$(1)) $(FW_OPT_$(1)) $(FW_CORE_CFLAGS) $(FW_TESTAPP_CFLAGS)
$(foreach c,$(FW_CPUS),$(shell mkdir -p $(FW_DIR) && echo '$(call fw_flags,$(c))' | cmp -s - $(FW_DIR)/flags-$(c) || echo '$(call fw_flags,$(c))' > $(FW_DIR)/flags-$(c)))

# Per CPU: startup and semihosting glue, and the smoke test application (no core).
define FW_CPU_RULES
$(FW_DIR)/$(1)/common/%.o: firmware/targets/common/%.c $(BUILD)/.deps-firmware firmware/firmware.mk $(FW_DIR)/flags-$(1)
	@mkdir -p $$(@D)
	$(FW_CC) $(FW_CPU_$(1)) $(FW_OPT_$(1)) $(FW_APP_CFLAGS) -c $$< -o $$@
$(FW_DIR)/$(1)/smoke/smoke.o: $(FW_TESTAPP_DIR)/smoke/smoke.c $(BUILD)/.deps-firmware firmware/firmware.mk $(FW_DIR)/flags-$(1)
	@mkdir -p $$(@D)
	$(FW_CC) $(FW_CPU_$(1)) $(FW_OPT_$(1)) $(FW_TESTAPP_CFLAGS) -c $$< -o $$@
$(FW_DIR)/smoke_$(1).elf: $(FW_DIR)/$(1)/smoke/smoke.o $(FW_DIR)/$(1)/common/rdimon_main.o \
    $(patsubst firmware/targets/common/%.c,$(FW_DIR)/$(1)/common/%.o,$(FW_COMMON_SRC)) \
    firmware/targets/$(FW_LDS_$(1)) firmware/targets/common/sections.ld
	$(FW_CC) $(FW_CPU_$(1)) $(FW_OPT_$(1)) --specs=rdimon.specs $(FW_LDFLAGS) -T $(FW_LDS_$(1)) \
	  -Wl,-Map=$$@.map $$(filter %.o,$$^) -o $$@
endef
$(foreach c,$(FW_CPUS),$(eval $(call FW_CPU_RULES,$(c))))

# Per target: the core library, vecrun and sizeprobe.
define FW_TARGET_RULES
FW_CORE_OBJ_$(1) := $(patsubst firmware/src/core/%.c,$(FW_DIR)/$(1)/core/%.o,$(FW_CORE_SHARED) $(FW_CORE_SRC_$(call fw_variant,$(1))))
$(FW_DIR)/$(1)/core/%.o: firmware/src/core/%.c $(BUILD)/.deps-firmware firmware/firmware.mk $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_CORE_CFLAGS) -c $$< -o $$@
$(FW_DIR)/$(1)/libpm3r_core.a: $$(FW_CORE_OBJ_$(1))
	@rm -f $$@
	$(FW_AR) rcs $$@ $$^
$(FW_DIR)/$(1)/app/%.o: $(FW_TESTAPP_DIR)/vecrun/%.c $(BUILD)/.deps-firmware firmware/firmware.mk $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_TESTAPP_CFLAGS) $(if $(filter q31,$(call fw_variant,$(1))),-DPM3R_VARIANT_Q31) \
	  -DVECRUN_BATCH=$(FW_BATCH_$(call fw_cpu,$(1))) -c $$< -o $$@
$(FW_DIR)/$(1)/app/sizeprobe.o: $(FW_TESTAPP_DIR)/sizeprobe/sizeprobe.c $(BUILD)/.deps-firmware firmware/firmware.mk $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_TESTAPP_CFLAGS) $(if $(filter q31,$(call fw_variant,$(1))),-DPM3R_VARIANT_Q31) -c $$< -o $$@
$(FW_DIR)/vecrun_$(1).elf: $(FW_DIR)/$(1)/app/vecrun.o $(FW_DIR)/$(1)/app/vecrun_null.o \
    $(FW_DIR)/$(call fw_cpu,$(1))/common/rdimon_main.o \
    $(patsubst firmware/targets/common/%.c,$(FW_DIR)/$(call fw_cpu,$(1))/common/%.o,$(FW_COMMON_SRC)) \
    $(FW_DIR)/$(1)/libpm3r_core.a firmware/targets/$(FW_LDS_$(call fw_cpu,$(1))) firmware/targets/common/sections.ld
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) --specs=rdimon.specs $(FW_LDFLAGS) \
	  -T $(FW_LDS_$(call fw_cpu,$(1))) -Wl,-Map=$$@.map $$(filter %.o %.a,$$^) -lm -o $$@
$(FW_DIR)/sizeprobe_$(1).elf: $(FW_DIR)/$(1)/app/sizeprobe.o \
    $(patsubst firmware/targets/common/%.c,$(FW_DIR)/$(call fw_cpu,$(1))/common/%.o,$(FW_COMMON_SRC)) \
    $(FW_DIR)/$(1)/libpm3r_core.a firmware/targets/$(FW_LDS_$(call fw_cpu,$(1))) firmware/targets/common/sections.ld
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_LDFLAGS) -T $(FW_LDS_$(call fw_cpu,$(1))) \
	  -Wl,-Map=$$@.map $$(filter %.o %.a,$$^) -lm -o $$@
endef
$(foreach t,$(FW_TARGETS),$(eval $(call FW_TARGET_RULES,$(t))))

FW_SMOKE_ELFS := $(foreach c,$(FW_CPUS),$(FW_DIR)/smoke_$(c).elf)
FW_ELFS := $(foreach t,$(FW_TARGETS),$(FW_DIR)/vecrun_$(t).elf $(FW_DIR)/sizeprobe_$(t).elf)

.PHONY: firmware
firmware: $(FW_SMOKE_ELFS) $(FW_ELFS)
	@$(FW_SIZE) $(FW_SMOKE_ELFS) $(FW_ELFS)
	@python3 tools/fw_report.py --build $(FW_DIR) --targets "$(FW_TARGETS)"

-include $(wildcard $(FW_DIR)/*/*/*.d)

# ---------------------------------------------------------------------------------------------
# QEMU runs (`make test-qemu`, part of `make test`) and instruction counts (`make
# firmware-icount`). tests/qemu/test_qemu (cmocka) proves the harness on the smoke images, then
# runs each vecrun image on the reference's vectors of every built-in trajectory and judges the
# outputs with the shared comparator (tests/support/vectors.h).
QEMU_TEST := $(BUILD)/tests/qemu/test_qemu
QEMU_WORK := $(CURDIR)/$(BUILD)/qemu
QEMU_TEST_SRC := tests/qemu/test_qemu.c tests/qemu/qemu_run.c tests/qemu/qemu_vectors.c
QEMU_SUPPORT_SRC := $(wildcard tests/support/*.c)
# Sampling rate of the trajectories (Hz): 6,630 steps per image, about 10 s for all the runs.
QEMU_RATE := 500
$(QEMU_TEST): $(QEMU_TEST_SRC) $(wildcard tests/qemu/*.h) $(QEMU_SUPPORT_SRC) \
    $(wildcard tests/support/*.h) $(FW_HOST_LIB) $(REF_LIB) $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O2 -Itests/qemu $(QEMU_TEST_SRC) $(QEMU_SUPPORT_SRC) $(APP_HOST_LIB) \
	  $(FW_HOST_LIB) $(UT_LIBS) -o $@

fw_board = $(FW_BOARD_$(call fw_cpu,$(1)))
QEMU_SMOKES := $(foreach c,$(FW_CPUS),$(CURDIR)/$(FW_DIR)/smoke_$(c).elf:$(FW_BOARD_$(c)))
QEMU_VECRUNS := $(foreach t,$(FW_TARGETS),$(CURDIR)/$(FW_DIR)/vecrun_$(t).elf:$(call fw_board,$(t)):$(call fw_variant,$(t)))

.PHONY: test-qemu firmware-icount
test-qemu: $(QEMU_TEST) $(FW_SMOKE_ELFS) $(FW_ELFS)
	$(QEMU_TEST) --top $(CURDIR) --work $(QEMU_WORK) --rate $(QEMU_RATE) \
	  $(addprefix --smoke ,$(QEMU_SMOKES)) $(addprefix --vecrun ,$(QEMU_VECRUNS))
TEST_TARGETS += test-qemu

firmware-icount: $(QEMU_TEST) $(FW_ELFS)
	@$(QEMU_TEST) --top $(CURDIR) --work $(QEMU_WORK) --rate $(QEMU_RATE) --write f32 --write q31
	@python3 tools/fw_icount.py --vectors $(QEMU_WORK) $(QEMU_VECRUNS)
