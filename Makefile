# pm3r: top-level build. `make hil` (the main job: a trajectory streamed over CAN to three drives
# and checked against the reference) and `make test` each install what they need first
# (tools/ensure-deps.sh), then run.
# Every output goes under build/. The parts live beside their sources:
#   host/host.mk          the Eigen reference library, its C ABI and the pm3r-ref CLI
#   firmware/firmware.mk  the portable core (float and fixed point), host and Cortex-M builds
#   firmware/app.mk       the drive application, its ports and pm3r-drive
#   hil/hil.mk            the Python package: the CAN bridge (pm3r-hil run), the VM, the plots
#   tests/tests.mk        cmocka suites, pytest, QEMU runs
SHELL := /bin/bash
.DEFAULT_GOAL := help
BUILD := build
VENV := .venv
PY := $(VENV)/bin/python
DEPS := tools/ensure-deps.sh
# The CAN pack/unpack C, generated at build time from firmware/protocol/*.dbc (firmware/app.mk).
PROTO_DIR := $(BUILD)/gen/protocol
PROTO_HDR := $(PROTO_DIR)/pm3r_can.h $(PROTO_DIR)/pm3r_plant_can.h
# The tolerances and goals' C header, generated from their one table (tests/tests.mk).
GOALS_TABLE := hil/src/pm3r_hil/data/goals.toml
GOALS_HDR := $(BUILD)/gen/pm3r_goals.h
# numpy's BLAS threads (identification fits, plots) cost more than they give on the small matrices
# here, and oversubscribe a machine that is running a VM and the drives beside them.
export OPENBLAS_NUM_THREADS ?= 1

# Warnings every C translation unit of the project is built with (host and targets alike).
CWARN := -std=c11 -Wall -Wextra -Wconversion -Wshadow -Wdouble-promotion -Werror
CXXWARN := -std=c++17 -Wall -Wextra -Wshadow -Werror
# Sanitizer build of the host test programs.
SANITIZE := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

# Dependency stamps: each group is checked once per build tree, again when the script changes.
$(BUILD)/.deps-%: $(DEPS)
	@mkdir -p $(BUILD)
	@bash $(DEPS) apt $*
	@touch $@
$(BUILD)/.deps-venv: $(DEPS) hil/requirements.txt hil/pyproject.toml
	@mkdir -p $(BUILD)
	@bash $(DEPS) venv
	@touch $@

# The wheels of pm3r-hil's dependencies at hil/requirements.txt's pins, and of its build backend:
# the install tests put ./hil into a fresh venv from them, offline (tests/conftest.py).
WHEELS := $(BUILD)/wheels
$(BUILD)/.deps-wheels: $(BUILD)/.deps-venv hil/requirements.txt hil/pyproject.toml
	@rm -rf $(WHEELS)
	$(PY) -m pip download -q --disable-pip-version-check -d $(WHEELS) -c hil/requirements.txt setuptools ./hil
	@touch $@

# The stamps are real files: keep make from deleting them as intermediates.
.PRECIOUS: $(BUILD)/.deps-%

TEST_TARGETS :=
include host/host.mk
include firmware/firmware.mk
include firmware/app.mk
include hil/hil.mk
include tests/tests.mk
include tests/bench/bench.mk
include tests/fuzz/fuzz.mk
include tests/hil/san.mk
include linuxcnc/linuxcnc.mk

.PHONY: help test clean deps test-build
help:
	@echo "make hil       the main job: coning through three float drives over vcan, checked (build/hil/run/)"
	@echo "make sim       simulate the default trajectory on the default machine into build/sim/"
	@echo "make plant     build/host/pm3r-plant, the simulated machine for closed-loop drives (docs/plant.md)"
	@echo "make test      run every test (cmocka, pytest, QEMU, HIL over vcan)"
	@echo "make firmware  cross-build the Cortex-M images and print their sizes"
	@echo "make bench     benchmarks into build/bench/"
	@echo "make linuxcnc  LinuxCNC headless drives the table through the three drives [GCODE=FILE] (docs/linuxcnc.md)"
	@echo "make clean     remove build/"

# CI's first two stages (.ci/run): every dependency group once, one at a time (apt-get holds one
# lock), then every program the suites run, built in parallel; `make test` then only runs them.
deps: $(addprefix $(BUILD)/.deps-,host firmware hil bench fuzz venv wheels)
test-build: $(UT_BINS) $(UT_CLANG_BINS) $(FUZZ_BINS) $(QEMU_TEST) $(FW_SMOKE_ELFS) $(FW_ELFS) $(DRIVE_ELFS) \
  $(REF_LIB) $(REF_CLI) $(PLANT_BIN) $(DRIVE_BIN) $(BENCH_HOST) $(BENCH_CL_SIM)

test-python test-hil-1 test-hil-2: $(BUILD)/.deps-wheels

# make test: every group of TEST_TARGETS, TEST_JOBS at a time, in a make of its own
# (TEST_GROUPS=1): the HIL suite runs in two guests at once, one CPU each (hil/hil.mk), and the
# other groups beside them. The longest start first (TEST_FIRST). Each group's output is
# printed whole when it ends (--output-sync), so that the groups' lines do not mix; a failing
# group stops the run (the groups already running finish; with make -k every group runs), and
# the last line names every group that failed. The whole output is also in $(TEST_LOG).
TEST_JOBS ?= 3
TEST_FIRST := test-hil test-linuxcnc test-python
TEST_ORDER = $(foreach t,$(TEST_FIRST),$(filter $t,$(TEST_TARGETS))) $(filter-out $(TEST_FIRST),$(TEST_TARGETS))
TEST_LOG := $(BUILD)/test.log
test: deps
	@set -o pipefail; mkdir -p $(BUILD); \
	if $(MAKE) --no-print-directory -j$(TEST_JOBS) --output-sync=target TEST_GROUPS=1 $(TEST_ORDER) 2>&1 | tee $(TEST_LOG); then \
	  echo "make test: all suites passed ($(words $(TEST_TARGETS)) groups)"; \
	else \
	  echo "make test: FAILED: $$(sed -n 's/^make\[[0-9]*\]: \*\*\* \[[^]]*: \([^]]*\)\] Error.*/\1/p' $(TEST_LOG) | sort -u | tr '\n' ' ')(the lines above have each group's output)"; \
	  exit 1; \
	fi

# Beside the guests: the groups that boot no guest and time nothing run under nice
# (TEST_NICE), so that the guests' drives, whose real-time tests allow 100 ms of silence in a
# guest (tests/hil/test_group_stop.py), get the CPU first. test-python boots guests of its own
# with a time limit (tests/python/test_guest.py), test-linuxcnc runs LinuxCNC in real time in
# one: neither is niced, and test-linuxcnc waits for the first HIL guest, so that at most two
# guests run at once.
TEST_NICE ?= 10
TEST_NOT_NICE := test-hil test-linuxcnc test-python
ifeq ($(TEST_GROUPS),1)
$(filter-out $(TEST_NOT_NICE),$(TEST_TARGETS)): SHELL := /usr/bin/nice
$(filter-out $(TEST_NOT_NICE),$(TEST_TARGETS)): .SHELLFLAGS := -n $(TEST_NICE) /bin/bash -c
$(filter test-linuxcnc,$(TEST_TARGETS)): | $(firstword $(addprefix test-hil-,$(HIL_SHARDS)))
endif

clean:
	rm -rf $(BUILD)
