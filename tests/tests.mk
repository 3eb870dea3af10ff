# tests/: every tests/unit/test_*.c is a cmocka program, built with gcc twice (plain -O2 and under
# ASan/UBSan: make test-unit) and with clang once (make test-unit-clang, below), against the host
# build of the firmware core, tests/support/*.c and the reference.
UT_DIR := $(BUILD)/tests
UT_SRC := $(wildcard tests/unit/test_*.c)
UT_SUPPORT := $(wildcard tests/support/*.c)
UT_NAMES := $(patsubst tests/unit/%.c,%,$(UT_SRC))
UT_CFLAGS := $(CWARN) -g -Ifirmware/include -Ihost/include -Itests/support -I$(BUILD)/gen -DPM3R_TOP='"$(CURDIR)"' $(APP_UT_CFLAGS)
UT_LIBS := -L$(REF_DIR) -lpm3r_ref -Wl,-rpath,$(CURDIR)/$(REF_DIR) -lcmocka -lm

# tests/support/*.c compiled once per build (plain, sanitized), not once per program: 30
# programs each compiled the four files again, twice (CI's build time).
UT_PLAIN_SUPPORT_OBJ := $(patsubst tests/support/%.c,$(UT_DIR)/plain-obj/support/%.o,$(UT_SUPPORT))
UT_SAN_SUPPORT_OBJ := $(patsubst tests/support/%.c,$(UT_DIR)/san-obj/support/%.o,$(UT_SUPPORT))
.SECONDARY: $(UT_PLAIN_SUPPORT_OBJ) $(UT_SAN_SUPPORT_OBJ)
$(UT_PLAIN_SUPPORT_OBJ) $(UT_SAN_SUPPORT_OBJ): | $(PROTO_HDR)
$(UT_DIR)/plain-obj/support/%.o: tests/support/%.c $(GOALS_HDR) tests/tests.mk
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -MMD -MP -O2 -c $< -o $@
$(UT_DIR)/san-obj/support/%.o: tests/support/%.c $(GOALS_HDR) tests/tests.mk
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -MMD -MP -O1 $(SANITIZE) -c $< -o $@
-include $(wildcard $(UT_DIR)/plain-obj/support/*.d $(UT_DIR)/san-obj/support/*.d)

$(UT_DIR)/plain/%: tests/unit/%.c $(UT_PLAIN_SUPPORT_OBJ) $(wildcard tests/support/*.h) $(GOALS_HDR) $(APP_HOST_LIB) $(FW_HOST_LIB) $(REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O2 $< $(UT_PLAIN_SUPPORT_OBJ) $(APP_HOST_LIB) $(FW_HOST_LIB) $(UT_LIBS) -o $@

$(UT_DIR)/san/%: tests/unit/%.c $(UT_SAN_SUPPORT_OBJ) $(wildcard tests/support/*.h) $(GOALS_HDR) $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O1 $(SANITIZE) $< $(UT_SAN_SUPPORT_OBJ) $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(UT_LIBS) -o $@

# tests/support/vectors.c's tolerances, from the one table of tolerances and goals (the bridge and
# the bench read it through pm3r_hil.check.goals).
$(GOALS_HDR): $(GOALS_TABLE) tools/gen_goals.py hil/src/pm3r_hil/check/goals.py $(BUILD)/.deps-venv
	$(PY) tools/gen_goals.py --out $@
# The QEMU test links tests/support/*.c too (firmware/firmware.mk).
$(QEMU_TEST): $(GOALS_HDR)

UT_BINS := $(addprefix $(UT_DIR)/plain/,$(UT_NAMES)) $(addprefix $(UT_DIR)/san/,$(UT_NAMES))

.PHONY: test-unit
test-unit: $(UT_BINS) $(DRIVE_BIN)
	@set -eo pipefail; for t in $(UT_BINS); do echo "== $$t"; $$t 2>&1 | python3 tests/cmocka_skips.py $$t; done

TEST_TARGETS += test-unit

# The same programs built with clang (plain -O2, CWARN), against clang builds of the core and the
# drive application, so that the C builds and stays warning-free with a second compiler. The
# reference library (C++, a C ABI) is linked as gcc built it. clang comes with the fuzz group.
UT_CLANG := clang
UT_CLANG_DEPS := $(BUILD)/.deps-fuzz $(BUILD)/.deps-host tests/tests.mk
UT_CLANG_OBJ := $(UT_DIR)/clang-obj
UT_CLANG_FW_LIB := $(UT_CLANG_OBJ)/libpm3r_core.a
UT_CLANG_APP_LIB := $(UT_CLANG_OBJ)/libpm3r_drive.a

$(UT_CLANG_OBJ)/core/%.o: firmware/src/core/%.c $(UT_CLANG_DEPS)
	@mkdir -p $(@D)
	$(UT_CLANG) $(FW_HOST_CFLAGS) -O2 -c $< -o $@
$(UT_CLANG_OBJ)/app/%.o: %.c $(UT_CLANG_DEPS)
	@mkdir -p $(@D)
	$(UT_CLANG) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(UT_CLANG_OBJ)/app/%.o: $(PROTO_DIR)/%.c $(UT_CLANG_DEPS)
	@mkdir -p $(@D)
	$(UT_CLANG) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(UT_CLANG_OBJ)/app/pm3r_machine_table.o: $(MACHINE_TABLE) $(UT_CLANG_DEPS)
	@mkdir -p $(@D)
	$(UT_CLANG) $(APP_HOST_CFLAGS) -O2 -c $< -o $@
$(UT_CLANG_FW_LIB): $(patsubst firmware/src/core/%.c,$(UT_CLANG_OBJ)/core/%.o,$(FW_CORE_SRC))
	@rm -f $@
	$(AR) rcs $@ $^
$(UT_CLANG_APP_LIB): $(addprefix $(UT_CLANG_OBJ)/app/,$(APP_HOST_OBJ_NAMES))
	@rm -f $@
	$(AR) rcs $@ $^

# tests/support/*.c compiled once, not once per program: this group's build time counts in CI.
UT_CLANG_SUPPORT_OBJ := $(patsubst tests/support/%.c,$(UT_CLANG_OBJ)/support/%.o,$(UT_SUPPORT))
# Kept between builds, not deleted as intermediates of the programs.
.SECONDARY: $(UT_CLANG_SUPPORT_OBJ)
$(UT_CLANG_SUPPORT_OBJ) $(addprefix $(UT_CLANG_OBJ)/app/,$(APP_HOST_OBJ_NAMES)): | $(PROTO_HDR)
$(UT_CLANG_SUPPORT_OBJ): $(GOALS_HDR)
$(UT_CLANG_OBJ)/support/%.o: tests/support/%.c $(UT_CLANG_DEPS)
	@mkdir -p $(@D)
	$(UT_CLANG) $(UT_CFLAGS) -MMD -MP -O2 -c $< -o $@

$(UT_DIR)/clang/%: tests/unit/%.c $(wildcard tests/support/*.h) $(UT_CLANG_SUPPORT_OBJ) $(UT_CLANG_APP_LIB) \
    $(UT_CLANG_FW_LIB) $(REF_LIB)
	@mkdir -p $(@D)
	$(UT_CLANG) $(UT_CFLAGS) -O2 $< $(UT_CLANG_SUPPORT_OBJ) $(UT_CLANG_APP_LIB) $(UT_CLANG_FW_LIB) \
	  $(UT_LIBS) -o $@

UT_CLANG_BINS := $(addprefix $(UT_DIR)/clang/,$(UT_NAMES))

.PHONY: test-unit-clang
test-unit-clang: $(UT_CLANG_BINS) $(BUILD)/.deps-venv $(DRIVE_BIN)
	@set -eo pipefail; for t in $(UT_CLANG_BINS); do echo "== $$t"; $$t 2>&1 | python3 tests/cmocka_skips.py $$t; done

TEST_TARGETS += test-unit-clang
-include $(wildcard $(UT_CLANG_OBJ)/*/*.d)
