# tests/hil/san.mk: the reference library, pm3r-drive and pm3r-plant built once more under ASan
# and UBSan (into build/san-hil/; part of test-build, so CI builds them in parallel with the
# rest; the library and the plant at the -O2 of their plain builds, for Eigen's speed under
# UBSan, the drive on the app's and core's sanitized archives of the unit tests), and the sanitizer pass of the HIL session: a few HIL tests run with those builds, in
# the same guest boot as the main pass (tests/hil/passes.py runs both; make test-hil).
# The library is loaded by Python (ctypes), so the sanitizer runtimes must be in the process
# from its start: LD_PRELOAD of gcc's libasan and libubsan, and leak detection off (Python's
# own allocations outlive it). Every report goes to a log file (log_path) and ends the process
# that has it (halt_on_error); passes.py counts the reports after the pass, and any report or
# failed test fails make test-hil. build/hil-test/san/sanitizer.json has the figures (make bench
# reports them).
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
SAN_PRELOAD = $(shell $(CC) -print-file-name=libasan.so):$(shell $(CC) -print-file-name=libubsan.so)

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
SAN_HIL_ENV = PM3R_REF_LIB=$(CURDIR)/$(SAN_REF_LIB) PM3R_DRIVE=$(CURDIR)/$(SAN_DRIVE_BIN) \
  PM3R_PLANT=$(CURDIR)/$(SAN_PLANT_BIN) LD_PRELOAD=$(SAN_PRELOAD) \
  ASAN_OPTIONS=detect_leaks=0:halt_on_error=1:abort_on_error=1:log_path=$(SAN_HIL_LOGS)/asan \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1:log_path=$(SAN_HIL_LOGS)/ubsan
# What hil/hil.mk's test-hil hands tests/hil/passes.py (quoted: node ids have brackets), in a
# file (passes.py @FILE, one argument a line), so that the brackets and '=' of node ids and
# settings need no quoting through make, pm3r-hil vm and the guest's shell.
HIL_SAN_ARGS = --san-out $(CURDIR)/$(HIL_TEST_OUT)/san $(foreach t,$(HIL_SAN_TESTS),--san-test '$(t)') \
  $(if $(HIL_SAN_TESTS),$(foreach e,$(SAN_HIL_ENV),--san-env '$(e)'))

$(SAN_HIL_DIR)/obj/%.o: host/src/%.cpp $(BUILD)/.deps-host tests/hil/san.mk | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CXX) $(REF_CXXFLAGS) -I$(PROTO_DIR) $(SANITIZE) -c $< -o $@
$(SAN_PLANT_CAN_OBJ): $(PROTO_DIR)/pm3r_plant_can.c $(PROTO_DIR)/pm3r_plant_can.h
	@mkdir -p $(@D)
	$(CC) $(CWARN) -O1 -g -fPIC $(SANITIZE) -c $< -o $@
$(SAN_REF_LIB): $(SAN_REF_OBJ) $(SAN_PLANT_CAN_OBJ)
	$(CXX) -shared $(SANITIZE) -o $@ $^
$(SAN_DRIVE_BIN): firmware/port/linux/pm3r_drive_main.c $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(SAN_REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SANITIZE) $< $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) -L$(SAN_HIL_DIR) \
	  -lpm3r_ref -Wl,-rpath,'$$ORIGIN' -lm -o $@
$(SAN_PLANT_BIN): host/src/plant/main.cpp $(SAN_REF_LIB)
	$(CXX) $(REF_CXXFLAGS) -I$(PROTO_DIR) $(SANITIZE) $< -o $@ -L$(SAN_HIL_DIR) -lpm3r_ref \
	  -Wl,-rpath,'$$ORIGIN'

.PHONY: san-hil test-hil-san
san-hil: $(SAN_REF_LIB) $(SAN_DRIVE_BIN) $(SAN_PLANT_BIN)
test-build test-hil: san-hil

# The whole HIL suite under the sanitizers (long: several times the main pass; the guest's boot
# once), or a part of it: make test-hil-san SAN_HIL_ALL=tests/hil/test_x.py.
SAN_HIL_ALL ?= tests/hil
test-hil-san: HIL_SAN_TESTS = $(SAN_HIL_ALL)
test-hil-san: $(HIL_DEPS) san-hil
	@rm -rf $(HIL_TEST_OUT)/san && mkdir -p $(HIL_TEST_OUT)/san
	@printf '%s\n' $(HIL_SAN_ARGS) > $(HIL_TEST_OUT)/san/passes.args
	$(PY) -m pm3r_hil vm --native-if-possible --rwdir $(HIL_TEST_OUT) --timeout 3600 -- \
	  $(CURDIR)/$(PY) tests/hil/passes.py @$(CURDIR)/$(HIL_TEST_OUT)/san/passes.args -- $(HIL_PYTEST_OPTIONS) --
