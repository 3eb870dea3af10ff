# firmware/app.mk: the drive application and its ports (included from the top Makefile after
# firmware/firmware.mk, whose variables it reuses, and before tests/tests.mk, which links the
# host archive into every unit test).
#   firmware/protocol/pm3r.dbc   the CAN protocol; firmware/src/protocol/pm3r_can.{c,h} are
#                                generated from it (`make protocol-gen`) and committed
#   firmware/src/app/            the portable drive application (pm3r/pm3r_drive.h)
#   build/gen/pm3r_machine_table.c  the built-in machines, generated from host/params/*.json
#   firmware/port/linux/         SocketCAN port and the pm3r-drive program (`make drive`)
#   firmware/port/cortexm/       mailbox port and the Cortex-M4F drive image (`make firmware`)
APP_SRC := $(wildcard firmware/src/app/*.c) firmware/src/protocol/pm3r_can.c
APP_GEN_DIR := $(BUILD)/gen
MACHINE_JSON := $(wildcard host/params/*.json)
MACHINE_TABLE := $(APP_GEN_DIR)/pm3r_machine_table.c
# The q31 core is built in when its sources exist (firmware.mk's list); otherwise the drive
# refuses --variant q31 with "not built".
APP_HAVE_Q31 := $(if $(FW_CORE_SRC_q31),1,0)
APP_INC := -Ifirmware/include -Ifirmware/src/app -Ifirmware/src/protocol
APP_HOST_DIR := $(BUILD)/app-host
APP_HOST_CFLAGS := $(CWARN) -g $(APP_INC) -Ihost/include -DPM3R_DRIVE_HAVE_Q31=$(APP_HAVE_Q31) -MMD -MP
# Into the host archive: the application, the generated code, the machine table and the Linux
# port's pieces that need no socket to be tested (not its main).
APP_HOST_SRC := $(APP_SRC) $(filter-out %/pm3r_drive_main.c,$(wildcard firmware/port/linux/*.c)) \
  firmware/port/cortexm/pm3r_mailbox.c firmware/src/protocol/pm3r_plant_can.c
APP_HOST_OBJ_NAMES := $(notdir $(APP_HOST_SRC:.c=.o)) pm3r_machine_table.o
APP_HOST_LIB := $(APP_HOST_DIR)/plain/libpm3r_drive.a
APP_HOST_LIB_SAN := $(APP_HOST_DIR)/san/libpm3r_drive.a
DRIVE_BIN := $(BUILD)/drive/pm3r-drive
# What the unit tests (tests/tests.mk) add to their flags: the app's private headers, the same
# q31 switch as the archive, and where pm3r-drive is.
APP_UT_CFLAGS := -Ifirmware/src/app -Ifirmware/src/protocol -Ifirmware/port/linux \
  -Ifirmware/port/cortexm -DPM3R_DRIVE_HAVE_Q31=$(APP_HAVE_Q31) -DPM3R_DRIVE_BIN='"$(CURDIR)/$(DRIVE_BIN)"'

$(MACHINE_TABLE): tools/gen_machine.py $(MACHINE_JSON)
	@mkdir -p $(@D)
	python3 tools/gen_machine.py --out $@ $(MACHINE_JSON)

vpath %.c firmware/src/app firmware/src/protocol firmware/port/linux firmware/port/cortexm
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

# pm3r-drive: the drive as a Linux program on SocketCAN. It links the reference library only
# to load a --params file that is not one of the built-in machines.
$(DRIVE_BIN): firmware/port/linux/pm3r_drive_main.c $(APP_HOST_LIB) $(FW_HOST_LIB) $(REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O2 $< $(APP_HOST_LIB) $(FW_HOST_LIB) -L$(REF_DIR) -lpm3r_ref \
	  -Wl,-rpath,'$$ORIGIN/../host' -lm -o $@

.PHONY: drive protocol-gen
drive: $(DRIVE_BIN)

# Rewrites firmware/src/protocol/pm3r_can.{c,h} and pm3r_plant_can.{c,h} from their DBCs
# (commit them with it).
protocol-gen: $(BUILD)/.deps-venv
	$(PY) tools/gen_pm3r_can.py

# The unit tests run pm3r-drive (test_drive_cli) and regenerate the protocol code with
# cantools from the venv (test_protocol_regen).
test-unit: $(BUILD)/.deps-venv $(DRIVE_BIN)

-include $(wildcard $(APP_HOST_DIR)/*/*.d)

# ---------------------------------------------------------------------------------------------
# The Cortex-M4F drive image (float core), linked like firmware.mk's images against the very
# archive it ships (build/fw/m4f_f32/libpm3r_core.a) and its startup and semihosting objects.
# No CAN controller under QEMU: its main runs a loopback self-test through the mailbox port
# (firmware/port/cortexm/README in pm3r_port_cortexm.h). `make test-drive-qemu` runs it.
ifneq ($(filter m4f_f32,$(FW_TARGETS)),)
APP_FW_DIR := $(FW_DIR)/m4f_f32/drive
APP_FW_SRC := $(APP_SRC) $(wildcard firmware/port/cortexm/*.c)
APP_FW_OBJ := $(addprefix $(APP_FW_DIR)/,$(notdir $(APP_FW_SRC:.c=.o)) pm3r_machine_table.o)
# The M4F images' optimisation (firmware.mk: FW_OPT_m4f, or FW_OPT), and its flags file so that
# a change of flags rebuilds these objects too.
APP_FW_OPT := $(or $(FW_OPT_m4f),$(FW_OPT))
APP_FW_FLAGS_FILE := $(wildcard $(FW_DIR)/flags-m4f)
APP_FW_CFLAGS := $(FW_CPU_m4f) $(APP_FW_OPT) $(FW_APP_CFLAGS) $(APP_INC) -Ifirmware/port/cortexm -DPM3R_DRIVE_HAVE_Q31=0
DRIVE_ELF := $(FW_DIR)/drive_m4f_f32.elf

$(APP_FW_DIR)/%.o: %.c $(BUILD)/.deps-firmware firmware/app.mk $(APP_FW_FLAGS_FILE)
	@mkdir -p $(@D)
	$(FW_CC) $(APP_FW_CFLAGS) -c $< -o $@
$(APP_FW_DIR)/pm3r_machine_table.o: $(MACHINE_TABLE) $(BUILD)/.deps-firmware $(APP_FW_FLAGS_FILE)
	@mkdir -p $(@D)
	$(FW_CC) $(APP_FW_CFLAGS) -c $< -o $@

$(DRIVE_ELF): $(APP_FW_OBJ) \
    $(patsubst firmware/targets/common/%.c,$(FW_DIR)/m4f/common/%.o,$(FW_COMMON_SRC)) \
    $(FW_DIR)/m4f_f32/libpm3r_core.a firmware/targets/$(FW_LDS_m4f) firmware/targets/common/sections.ld
	$(FW_CC) $(FW_CPU_m4f) $(APP_FW_OPT) $(FW_LDFLAGS) -T $(FW_LDS_m4f) -Wl,-Map=$@.map \
	  $(filter %.o %.a,$^) -lm -o $@
	@$(FW_SIZE) $@

firmware: $(DRIVE_ELF)

.PHONY: test-drive-qemu
test-drive-qemu: $(DRIVE_ELF)
	bash tools/qemu-run.sh $(FW_BOARD_m4f) $(DRIVE_ELF) 60

TEST_TARGETS += test-drive-qemu
-include $(wildcard $(APP_FW_DIR)/*.d)
endif

# tests/support/fake_port.c, linked into every test program, drives the app: the QEMU test too.
$(QEMU_TEST): $(APP_HOST_LIB)
