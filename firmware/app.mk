# firmware/app.mk: the drive application and its ports (included from the top Makefile after
# firmware/firmware.mk, whose variables it reuses, and before tests/tests.mk, which links the
# host archive into every unit test).
#   firmware/protocol/pm3r.dbc   the CAN protocol; $(PROTO_DIR)/pm3r_can.{c,h} are generated
#                                from it at build time (below), likewise pm3r_plant_can.{c,h}
#   firmware/src/app/            the portable drive application (pm3r/pm3r_drive.h)
#   build/gen/pm3r_machine_table.c  the built-in machines, generated from host/params/*.json
#   firmware/port/linux/         SocketCAN port and the pm3r-drive program (`make drive`)
#   firmware/port/cortexm/       mailbox port and the Cortex-M drive images (`make firmware`)
APP_SRC := $(wildcard firmware/src/app/*.c) $(PROTO_DIR)/pm3r_can.c
APP_GEN_DIR := $(BUILD)/gen
MACHINE_JSON := $(wildcard host/params/*.json)
MACHINE_TABLE := $(APP_GEN_DIR)/pm3r_machine_table.c
# Both cores are built into the host drive (firmware.mk lists their sources); a build without
# the q31 core (PM3R_DRIVE_HAVE_Q31=0, as the M4F image) refuses --variant q31 with "not built".
APP_HAVE_Q31 := 1
APP_INC := -Ifirmware/include -Ifirmware/src/app -I$(PROTO_DIR)
APP_HOST_DIR := $(BUILD)/app-host
APP_HOST_CFLAGS := $(CWARN) -g $(APP_INC) -Ihost/include -DPM3R_DRIVE_HAVE_Q31=$(APP_HAVE_Q31) -MMD -MP
# Into the host archive: the application, the generated code, the machine table and the Linux
# port's pieces that need no socket to be tested (not its main).
APP_HOST_SRC := $(APP_SRC) $(filter-out %/pm3r_drive_main.c,$(wildcard firmware/port/linux/*.c)) \
  firmware/port/cortexm/pm3r_mailbox.c firmware/port/cortexm/pm3r_param_flash.c $(PROTO_DIR)/pm3r_plant_can.c
APP_HOST_OBJ_NAMES := $(notdir $(APP_HOST_SRC:.c=.o)) pm3r_machine_table.o
APP_HOST_LIB := $(APP_HOST_DIR)/plain/libpm3r_drive.a
APP_HOST_LIB_SAN := $(APP_HOST_DIR)/san/libpm3r_drive.a
DRIVE_BIN := $(BUILD)/drive/pm3r-drive
# What the unit tests (tests/tests.mk) add to their flags: the app's private headers, the same
# q31 switch as the archive, and where pm3r-drive is.
APP_UT_CFLAGS := -Ifirmware/src/app -I$(PROTO_DIR) -Ifirmware/port/linux \
  -Ifirmware/port/cortexm -DPM3R_DRIVE_HAVE_Q31=$(APP_HAVE_Q31) -DPM3R_DRIVE_BIN='"$(CURDIR)/$(DRIVE_BIN)"' \
  -DPM3R_PROTO_DIR='"$(CURDIR)/$(PROTO_DIR)"'

$(MACHINE_TABLE): tools/gen_machine.py tools/machine_schema.py $(MACHINE_JSON)
	@mkdir -p $(@D)
	python3 tools/gen_machine.py --out $@ $(MACHINE_JSON)

# The pack/unpack C of each DBC, written by cantools from the venv (make installs it): the DBC
# is the one source, the C a build product like the machine table (docs/design.md).
$(PROTO_DIR)/pm3r_can.c $(PROTO_DIR)/pm3r_can.h &: firmware/protocol/pm3r.dbc tools/gen_pm3r_can.py \
    $(BUILD)/.deps-venv
	$(PY) tools/gen_pm3r_can.py --protocol pm3r --out $(PROTO_DIR)
$(PROTO_DIR)/pm3r_plant_can.c $(PROTO_DIR)/pm3r_plant_can.h &: firmware/protocol/pm3r_plant.dbc \
    tools/gen_pm3r_can.py $(BUILD)/.deps-venv
	$(PY) tools/gen_pm3r_can.py --protocol pm3r_plant --out $(PROTO_DIR)

vpath %.c firmware/src/app firmware/port/linux firmware/port/cortexm
# The sources include the generated headers: they exist before the first compile (-MMD tracks
# them from then on).
$(addprefix $(APP_HOST_DIR)/plain/,$(APP_HOST_OBJ_NAMES)) \
  $(addprefix $(APP_HOST_DIR)/san/,$(APP_HOST_OBJ_NAMES)): | $(PROTO_HDR)
$(APP_HOST_DIR)/plain/%.o: $(PROTO_DIR)/%.c $(BUILD)/.deps-host firmware/app.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(APP_HOST_DIR)/san/%.o: $(PROTO_DIR)/%.c $(BUILD)/.deps-host firmware/app.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SANITIZE) -c $< -o $@
$(APP_HOST_DIR)/plain/%.o: %.c $(BUILD)/.deps-host firmware/app.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(APP_HOST_DIR)/san/%.o: %.c $(BUILD)/.deps-host firmware/app.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SANITIZE) -c $< -o $@
$(APP_HOST_DIR)/plain/pm3r_machine_table.o: $(MACHINE_TABLE) $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(APP_HOST_DIR)/san/pm3r_machine_table.o: $(MACHINE_TABLE) $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SANITIZE) -c $< -o $@

$(APP_HOST_LIB): $(addprefix $(APP_HOST_DIR)/plain/,$(APP_HOST_OBJ_NAMES))
	@rm -f $@
	$(AR) rcs $@ $^
$(APP_HOST_LIB_SAN): $(addprefix $(APP_HOST_DIR)/san/,$(APP_HOST_OBJ_NAMES))
	@rm -f $@
	$(AR) rcs $@ $^

# pm3r-drive: the drive as a Linux program on SocketCAN. It links the parameter library
# (host/host.mk, not the reference model) to read a --params file that is not one of the
# built-in machines.
$(DRIVE_BIN): firmware/port/linux/pm3r_drive_main.c $(APP_HOST_LIB) $(FW_HOST_LIB) $(PARAMS_LIB)
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O2 $< $(APP_HOST_LIB) $(FW_HOST_LIB) $(PARAMS_LIB) -lstdc++ -lm -o $@

.PHONY: drive protocol-gen params-gen
drive: $(DRIVE_BIN)

# Rewrites the files generated from the machine schema (tools/gen_params.py; commit them with
# it): the parameter structs and tables of host, firmware and the Python binding.
params-gen:
	python3 tools/gen_params.py

# Writes $(PROTO_DIR)/pm3r_can.{c,h} and pm3r_plant_can.{c,h} from their DBCs (every build
# that needs them does it too).
protocol-gen: $(PROTO_HDR)

# The unit tests run pm3r-drive (test_drive_cli) and regenerate the protocol code in memory with
# cantools from the venv (test_protocol_regen).
test-unit: $(BUILD)/.deps-venv $(DRIVE_BIN)
# tests/python/test_protocol_c_roundtrip.py compiles the generated C.
test-python: $(PROTO_HDR)

-include $(wildcard $(APP_HOST_DIR)/*/*.d)

# ---------------------------------------------------------------------------------------------
# The Cortex-M drive images (firmware/port/cortexm/pm3r_drive_image.c), one per CPU whose
# firmware/targets/CPU/target.mk names a TARGET_DRIVE variant:
#   drive_m4f_f32.elf  float core, hard float      QEMU mps2-an386
#   drive_m3_q31.elf   fixed-point core, no float  QEMU mps2-an385
#   drive_m0p_q31.elf  fixed-point core, no float  QEMU microbit (an M0: ARMv6-M, 16 KiB RAM)
# each linked like firmware.mk's images against the very archive it ships
# (build/fw/TARGET/libpm3r_core.a) and its CPU's startup and semihosting objects. The q31 images
# leave the float core out (PM3R_DRIVE_HAVE_F32=0), so nothing float can reach their control
# cycle (tools/fw_nofloat.py proves it on the linked image). No CAN controller under QEMU: their
# main plays the bus through the mailbox port, on the setpoints of tools/gen_drive_frames.py.
# `make test-drive-qemu` runs them and judges their statuses against the reference
# (tests/qemu/test_qemu.c --drive).
DRIVE_ALL_TARGETS := $(foreach c,$(FW_CPUS),$(if $(FW_DRIVE_$(c)),$(c)_$(FW_DRIVE_$(c))))
DRIVE_TARGETS := $(filter $(DRIVE_ALL_TARGETS),$(FW_TARGETS))
DRIVE_FRAMES_C := $(APP_GEN_DIR)/pm3r_drive_frames.c
APP_FW_SRC := $(APP_SRC) $(wildcard firmware/port/cortexm/*.c)

$(DRIVE_FRAMES_C): tools/gen_drive_frames.py
	@mkdir -p $(@D)
	python3 tools/gen_drive_frames.py --out $@

# Per drive target: objects, image. The flags file of its CPU makes a change of flags rebuild.
define DRIVE_RULES
DRIVE_DIR_$(1) := $(FW_DIR)/$(1)/drive
DRIVE_OBJ_$(1) := $$(addprefix $$(DRIVE_DIR_$(1))/,$$(notdir $$(APP_FW_SRC:.c=.o)) pm3r_machine_table.o pm3r_drive_frames.o)
DRIVE_CFLAGS_$(1) := $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_APP_CFLAGS) $(APP_INC) \
  -Ifirmware/port/cortexm -DPM3R_DRIVE_HAVE_Q31=$(if $(filter q31,$(call fw_variant,$(1))),1,0) \
  -DPM3R_DRIVE_HAVE_F32=$(if $(filter f32,$(call fw_variant,$(1))),1,0) \
  -DPM3R_DRIVE_IMAGE_VARIANT=$(if $(filter q31,$(call fw_variant,$(1))),PM3R_DRIVE_Q31,PM3R_DRIVE_F32) \
  -DPM3R_DRIVE_IMAGE_NAME='"drive_$(1)"' -DPM3R_DRIVE_IMAGE_CPU_HZ=$(FW_HZ_$(call fw_cpu,$(1)))u \
  $(if $(FW_KNOTS_$(call fw_cpu,$(1))),-DPM3R_DRIVE_KNOTS=$(FW_KNOTS_$(call fw_cpu,$(1)))u)
$$(DRIVE_DIR_$(1))/%.o: %.c $(BUILD)/.deps-firmware firmware/app.mk $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $$(DRIVE_CFLAGS_$(1)) -c $$< -o $$@
$$(DRIVE_DIR_$(1))/%.o: $(PROTO_DIR)/%.c $(BUILD)/.deps-firmware firmware/app.mk $(FW_DIR)/flags-$(call fw_cpu,$(1))
	$(FW_CC) $$(DRIVE_CFLAGS_$(1)) -c $$< -o $$@
$$(DRIVE_OBJ_$(1)): | $(PROTO_HDR)
$$(DRIVE_DIR_$(1))/pm3r_machine_table.o: $(MACHINE_TABLE) $(BUILD)/.deps-firmware $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $$(DRIVE_CFLAGS_$(1)) -c $$< -o $$@
$$(DRIVE_DIR_$(1))/pm3r_drive_frames.o: $(DRIVE_FRAMES_C) $(BUILD)/.deps-firmware $(FW_DIR)/flags-$(call fw_cpu,$(1))
	@mkdir -p $$(@D)
	$(FW_CC) $$(DRIVE_CFLAGS_$(1)) -c $$< -o $$@
$(FW_DIR)/drive_$(1).elf: $$(DRIVE_OBJ_$(1)) \
    $(patsubst firmware/targets/common/%.c,$(FW_DIR)/$(call fw_cpu,$(1))/common/%.o,$(FW_COMMON_SRC)) \
    $(FW_DIR)/$(1)/libpm3r_core.a firmware/targets/$(FW_LDS_$(call fw_cpu,$(1))) firmware/targets/common/sections.ld
	$(FW_CC) $(FW_CPU_$(call fw_cpu,$(1))) $(FW_OPT_$(call fw_cpu,$(1))) $(FW_LDFLAGS) -T $(FW_LDS_$(call fw_cpu,$(1))) \
	  -Wl,-Map=$$@.map $$(filter %.o %.a,$$^) -lm -o $$@
	@$(FW_SIZE) $$@
-include $$(wildcard $$(DRIVE_DIR_$(1))/*.d)
endef
$(foreach t,$(DRIVE_TARGETS),$(eval $(call DRIVE_RULES,$(t))))

DRIVE_ELFS := $(foreach t,$(DRIVE_TARGETS),$(FW_DIR)/drive_$(t).elf)
# The M4F image, by its old name (tests/bench/bench.mk).
DRIVE_ELF := $(filter %/drive_m4f_f32.elf,$(DRIVE_ELFS))
# ELF:BOARD:VARIANT of each, for test_qemu --drive and the bench.
DRIVE_RUNS := $(foreach t,$(DRIVE_TARGETS),$(CURDIR)/$(FW_DIR)/drive_$(t).elf:$(call fw_board,$(t)):$(call fw_variant,$(t)))

ifneq ($(DRIVE_TARGETS),)
firmware: $(DRIVE_ELFS)

.PHONY: test-drive-qemu
test-drive-qemu: $(QEMU_TEST) $(DRIVE_ELFS)
	$(QEMU_TEST) --top $(CURDIR) --work $(QEMU_WORK) $(addprefix --drive ,$(DRIVE_RUNS))
	python3 tools/fw_nofloat.py $(foreach t,$(filter %_q31,$(DRIVE_TARGETS)),$(FW_DIR)/drive_$(t).elf)

TEST_TARGETS += test-drive-qemu
endif

# test_qemu judges the drive images' statuses at the table's setpoints.
QEMU_TEST_SRC += tests/qemu/qemu_drive.c $(DRIVE_FRAMES_C)
$(QEMU_TEST): tests/qemu/qemu_drive.c $(DRIVE_FRAMES_C)

# tests/support/fake_port.c, linked into every test program, drives the app: the QEMU test too.
$(QEMU_TEST): $(APP_HOST_LIB)
