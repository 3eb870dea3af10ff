# tests/hil/san.mk: the reference library, pm3r-drive and pm3r-plant built once more under
# UBSan (into build/san-hil/; part of test-build, so CI builds them in parallel with the rest; the
# library and the plant at the -O2 of their plain builds, for Eigen's speed under UBSan, the
# drive on UBSan builds of the app and core of its own), and the sanitizer pass of the HIL
# session: a few HIL tests run with those builds, in the same guest boot as the main pass
# (tests/hil/passes.py runs both; make test-hil).
# UBSan only, not ASan: the bus is in a User-mode Linux guest here, whose processes have 512 GB
# of address space (TASK_SIZE 0x7fc0000000), and ASan's x86-64 shadow alone needs the range from
# 0x7fff8000 to 0x10007fff7fff: every ASan program aborts there ("Shadow memory range interleaves
# with an existing memory mapping"). ASan covers the same C code in the unit tests (test-unit's
# sanitized programs) and the fuzzers; only the Linux port's socket code and the plant's main run
# under ASan nowhere (docs/testbed.md).
# Every report goes to a log file (log_path) and ends the process that has it (halt_on_error);
# passes.py counts the reports after the pass, and any report or failed test fails make
# test-hil. build/hil-test/san/sanitizer.json has the figures (make bench reports them).
SAN_HIL_SANITIZE := -fsanitize=undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
SAN_HIL_DIR := $(BUILD)/san-hil
SAN_REF_LIB := $(SAN_HIL_DIR)/libpm3r_ref.so
SAN_DRIVE_BIN := $(SAN_HIL_DIR)/pm3r-drive
SAN_PLANT_BIN := $(SAN_HIL_DIR)/pm3r-plant
# The identification code (the regressor and the excitation design: Eigen at its heaviest, each
# minutes of compiling under the sanitizers) goes in as the plain build compiled it: none of the
# sanitizer pass's tests reaches it (SAN_HIL_TESTS: no identification). Linked after the
# sanitized objects, so that the templates they share come from those.
SAN_REF_PLAIN_SRC := host/src/regressor.cpp host/src/excitation.cpp
SAN_REF_OBJ := $(patsubst host/src/%.cpp,$(SAN_HIL_DIR)/obj/%.o,$(filter-out $(SAN_REF_PLAIN_SRC),$(REF_SRC))) \
  $(patsubst host/src/%.cpp,$(REF_DIR)/obj/%.o,$(SAN_REF_PLAIN_SRC))
SAN_PLANT_CAN_OBJ := $(SAN_HIL_DIR)/obj/protocol/pm3r_plant_can.o
# The drive's own UBSan builds of the app and the core (the unit tests' sanitized archives have
# ASan in them too).
SAN_APP_DIR := $(SAN_HIL_DIR)/app
SAN_APP_LIB := $(SAN_APP_DIR)/libpm3r_drive.a
SAN_CORE_LIB := $(SAN_APP_DIR)/libpm3r_core.a
SAN_APP_OBJ := $(addprefix $(SAN_APP_DIR)/,$(APP_HOST_OBJ_NAMES))
SAN_CORE_OBJ := $(patsubst firmware/src/core/%.c,$(SAN_APP_DIR)/core/%.o,$(FW_CORE_SRC))

# The sanitizer pass of make test-hil, one test of each kind, each run there only (the main
# pass deselects them): a lockstep stream with the decomposition and a wrench (f32 drives), a
# closed loop through pm3r-plant with a jammed axis (the plant's fault, the drive's
# FOLLOWING_ERROR and hold), a fault scenario through the injector (an in-range bit flip) and the
# bad frames. The q31 drive runs sanitized in the unit tests and fuzz_drive (the same code; only
# the Linux port and main are the HIL pass's own). Run only with the whole suite (HIL_TESTS at
# its default); HIL_SAN_TESTS= turns it off.
SAN_HIL_TESTS := \
  tests/hil/test_wrench_decomp.py::test_the_decomposition_with_a_wrench \
  tests/hil/test_closed_loop.py::test_a_fault_of_one_axis_faults_its_drive_and_the_hold_runs_on_the_plant[jam] \
  tests/hil/test_faults.py::test_fault_scenario_survived[flip_in_range] \
  tests/hil/test_frame_checks.py::test_bad_length_and_out_of_range_setpoints_are_rejected
HIL_SAN_TESTS ?= $(if $(filter tests/hil,$(HIL_TESTS)),$(SAN_HIL_TESTS))
SAN_HIL_LOGS = $(CURDIR)/$(HIL_TEST_OUT)/san/logs
# The library's UBSan runtime comes with it when Python loads it (ctypes); no preload needed.
SAN_HIL_ENV = PM3R_REF_LIB=$(CURDIR)/$(SAN_REF_LIB) PM3R_DRIVE=$(CURDIR)/$(SAN_DRIVE_BIN) \
  PM3R_PLANT=$(CURDIR)/$(SAN_PLANT_BIN) \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1:log_path=$(SAN_HIL_LOGS)/ubsan
# What hil/hil.mk's test-hil hands tests/hil/passes.py (quoted: node ids have brackets), in a
# file (passes.py @FILE, one argument a line), so that the brackets and '=' of node ids and
# settings need no quoting through make, pm3r-hil vm and the guest's shell.
# The HIL guest that does not run the sanitizer pass gets the tests only, to deselect them.
HIL_SAN_TEST_ARGS = --san-out $(CURDIR)/$(HIL_TEST_OUT)/san $(foreach t,$(HIL_SAN_TESTS),--san-test '$(t)')
HIL_SAN_ARGS = $(HIL_SAN_TEST_ARGS) $(if $(HIL_SAN_TESTS),$(foreach e,$(SAN_HIL_ENV),--san-env '$(e)'))

$(SAN_HIL_DIR)/obj/%.o: host/src/%.cpp $(BUILD)/.deps-host tests/hil/san.mk | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CXX) $(REF_CXXFLAGS) -I$(PROTO_DIR) $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_PLANT_CAN_OBJ): $(PROTO_DIR)/pm3r_plant_can.c $(PROTO_DIR)/pm3r_plant_can.h
	@mkdir -p $(@D)
	$(CC) $(CWARN) -O1 -g -fPIC $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_REF_LIB): $(SAN_REF_OBJ) $(SAN_PLANT_CAN_OBJ)
	$(CXX) -shared $(SAN_HIL_SANITIZE) -o $@ $^
$(SAN_APP_OBJ): | $(PROTO_HDR)
$(SAN_APP_DIR)/%.o: $(PROTO_DIR)/%.c $(BUILD)/.deps-host tests/hil/san.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_APP_DIR)/%.o: %.c $(BUILD)/.deps-host tests/hil/san.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_APP_DIR)/pm3r_machine_table.o: $(MACHINE_TABLE) $(BUILD)/.deps-host tests/hil/san.mk
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_APP_DIR)/core/%.o: firmware/src/core/%.c $(BUILD)/.deps-host tests/hil/san.mk
	@mkdir -p $(@D)
	$(CC) $(FW_HOST_CFLAGS) -O1 $(SAN_HIL_SANITIZE) -c $< -o $@
$(SAN_APP_LIB): $(SAN_APP_OBJ)
	@rm -f $@
	$(AR) rcs $@ $^
$(SAN_CORE_LIB): $(SAN_CORE_OBJ)
	@rm -f $@
	$(AR) rcs $@ $^
-include $(wildcard $(SAN_APP_DIR)/*.d $(SAN_APP_DIR)/core/*.d)
$(SAN_DRIVE_BIN): firmware/port/linux/pm3r_drive_main.c $(SAN_APP_LIB) $(SAN_CORE_LIB) $(SAN_REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SAN_HIL_SANITIZE) $< $(SAN_APP_LIB) $(SAN_CORE_LIB) -L$(SAN_HIL_DIR) \
	  -lpm3r_ref -Wl,-rpath,'$$ORIGIN' -lm -o $@
$(SAN_PLANT_BIN): host/src/plant/main.cpp $(SAN_REF_LIB)
	$(CXX) $(REF_CXXFLAGS) -I$(PROTO_DIR) $(SAN_HIL_SANITIZE) $< -o $@ -L$(SAN_HIL_DIR) -lpm3r_ref \
	  -Wl,-rpath,'$$ORIGIN'

.PHONY: san-hil test-hil-san
san-hil: $(SAN_REF_LIB) $(SAN_DRIVE_BIN) $(SAN_PLANT_BIN)
test-build test-hil-2: san-hil

# The whole HIL suite under the sanitizers (long: several times the main pass; the guest's boot
# once), or a part of it: make test-hil-san SAN_HIL_ALL=tests/hil/test_x.py.
SAN_HIL_ALL ?= tests/hil
test-hil-san: HIL_SAN_TESTS = $(SAN_HIL_ALL)
test-hil-san: $(HIL_DEPS) san-hil
	@rm -rf $(HIL_TEST_OUT)/san && mkdir -p $(HIL_TEST_OUT)/san
	@printf '%s\n' $(HIL_SAN_ARGS) > $(HIL_TEST_OUT)/san/passes.args
	$(PY) -m pm3r_hil vm --native-if-possible --rwdir $(HIL_TEST_OUT) --timeout 3600 -- \
	  $(CURDIR)/$(PY) tests/hil/passes.py @$(CURDIR)/$(HIL_TEST_OUT)/san/passes.args -- $(HIL_PYTEST_OPTIONS) --
