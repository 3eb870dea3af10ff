# tests/hil/san.mk: the reference library and pm3r-drive built once more under ASan and UBSan
# (into build/san-hil/), and `make test-hil-san`: one HIL test (coning through three f32 drives)
# by the route of test-hil, with PM3R_REF_LIB and PM3R_DRIVE pointing at those builds.
# The library is loaded by Python (ctypes), so the sanitizer runtimes must be in the process
# from its start: LD_PRELOAD of gcc's libasan and libubsan, and leak detection off (Python's
# own allocations outlive it). The VM takes only PM3R_* variables from this shell, hence the
# settings go on the guest's command line (/usr/bin/env ...). A sanitizer report aborts the
# process that has it: the test (the library) or a drive (it then stops answering) fails.
SAN_HIL_DIR := $(BUILD)/san-hil
SAN_REF_LIB := $(SAN_HIL_DIR)/libpm3r_ref.so
SAN_DRIVE_BIN := $(SAN_HIL_DIR)/pm3r-drive
SAN_REF_OBJ := $(patsubst host/src/%.cpp,$(SAN_HIL_DIR)/obj/%.o,$(REF_SRC))
SAN_HIL_OUT := $(BUILD)/hil-san-test
SAN_HIL_TEST := tests/hil/test_trajectories.py::test_trajectory_through_three_drives[coning-f32]
SAN_PRELOAD = $(shell $(CC) -print-file-name=libasan.so):$(shell $(CC) -print-file-name=libubsan.so)
SAN_ENV = LD_PRELOAD=$(SAN_PRELOAD) ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

$(SAN_HIL_DIR)/obj/%.o: host/src/%.cpp $(BUILD)/.deps-host tests/hil/san.mk
	@mkdir -p $(@D)
	$(CXX) $(REF_CXXFLAGS) -O1 $(SANITIZE) -c $< -o $@
$(SAN_REF_LIB): $(SAN_REF_OBJ)
	$(CXX) -shared $(SANITIZE) -o $@ $^
$(SAN_DRIVE_BIN): firmware/port/linux/pm3r_drive_main.c $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(SAN_REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -O1 $(SANITIZE) $< $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) -L$(SAN_HIL_DIR) \
	  -lpm3r_ref -Wl,-rpath,'$$ORIGIN' -lm -o $@

.PHONY: san-hil test-hil-san
san-hil: $(SAN_REF_LIB) $(SAN_DRIVE_BIN)

test-hil-san: $(BUILD)/.deps-venv $(BUILD)/.deps-hil $(SAN_REF_LIB) $(SAN_DRIVE_BIN)
	@rm -rf $(SAN_HIL_OUT) && mkdir -p $(SAN_HIL_OUT)
	PM3R_REF_LIB=$(CURDIR)/$(SAN_REF_LIB) PM3R_DRIVE=$(CURDIR)/$(SAN_DRIVE_BIN) \
	  PM3R_HIL_RESULTS=$(CURDIR)/$(SAN_HIL_OUT)/results.jsonl \
	  $(PY) -m pm3r_hil vm --native-if-possible --rwdir $(SAN_HIL_OUT) --timeout 600 -- \
	  /usr/bin/env $(SAN_ENV) $(CURDIR)/$(PY) -m pytest -c $(HIL_CONFIG) --rootdir=. -p no:cacheprovider \
	  -q -rfE '$(SAN_HIL_TEST)'
