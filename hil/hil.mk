# hil/: the Python package pm3r_hil: `pm3r-hil run` (the hardware-in-the-loop check of the three
# drives over CAN), `pm3r-hil vm` (a command inside a User-mode Linux guest with vcan, for kernels
# without CAN) and `pm3r-hil plot` (figures of a reference simulation).
# Installed editable into $(VENV) by tools/ensure-deps.sh venv ($(BUILD)/.deps-venv). Ruff, mypy
# and pytest read their settings from hil/pyproject.toml. tests/python is the host suite (make
# test-python); tests/hil runs the real drives over real SocketCAN (make test-hil), in two
# guests at once here.
HIL_CONFIG := hil/pyproject.toml
# Every Python file of tools/ (they import each other by their bare names, as scripts do) and of
# its packages (tools/bench/).
HIL_TOOLS_PY := $(sort $(wildcard tools/*.py tools/*/*.py))
# linuxcnc/: the LinuxCNC scripts (headless.py runs under /usr/bin/python3 with LinuxCNC's own
# modules, typed for mypy by linuxcnc/stubs) and those stubs.
HIL_CNC_PY := $(sort $(wildcard linuxcnc/*.py))
HIL_PY_PATHS := hil/src tests/python tests/hil $(HIL_TOOLS_PY) tests/conftest.py \
  tests/cmocka_skips.py tests/fuzz/fuzz_run.py tests/fuzz/make_seeds.py $(HIL_CNC_PY) linuxcnc/stubs
HIL_OUT := $(BUILD)/hil
HIL_TEST_OUT := $(BUILD)/hil-test
PYTEST := $(PY) -m pytest -c $(HIL_CONFIG) --rootdir=. -p no:cacheprovider
# What the HIL runs need: the venv (python-can, cantools), the guest's Debian packages (group
# hil: user-mode-linux; unused where the kernel has vcan), the reference library, the drive
# program, the plant (closed loop) and pm3r-ref (pm3r-ident's excitation,
# tests/hil/test_identification.py).
HIL_DEPS := $(BUILD)/.deps-venv $(BUILD)/.deps-hil $(REF_LIB) $(DRIVE_BIN) $(PLANT_BIN) $(REF_CLI)
HIL_ENV := PM3R_REF_LIB=$(CURDIR)/$(REF_LIB) PM3R_DRIVE=$(CURDIR)/$(DRIVE_BIN) \
  PM3R_PLANT=$(CURDIR)/$(PLANT_BIN) PM3R_REF_CLI=$(CURDIR)/$(REF_CLI)
# make hil's closed-loop comparison: seconds of coning per run (the open-loop check streams its
# natural 2 s), at the drives' 10 kHz control cycle in lockstep, in the guest as on native vcan.
HIL_CL_DURATION ?= 1
# What make test-hil runs: the whole suite, or a file or node id (HIL_TESTS=tests/hil/test_vcan.py).
HIL_TESTS ?= tests/hil
HIL_PYTEST_OPTIONS := -c $(HIL_CONFIG) --rootdir=. -p no:cacheprovider -q -rfE

.PHONY: hil ident test-python lint-python test-hil
# The main job: coning through three float drives over vcan (native, else in the guest); prints
# the table, writes report.json, the CAN logs and the plots into build/hil/run/; then the
# closed-loop comparison through pm3r-plant at 10 kHz, feedforward off and on
# (build/hil/coning-ff-*/, the table of following error and ratio per axis,
# build/hil/compare.json), one guest boot in all. The closed-loop runs start from rest (coning
# faded in over 0.2 s: compare's --from-rest) and their ratio is the whole run's.
hil: $(HIL_DEPS)
	$(HIL_ENV) $(PY) -m pm3r_hil compare -v --trajectory coning --variant f32 --out $(HIL_OUT) \
	  --duration $(HIL_CL_DURATION)

# pm3r-ident's default path on the default machine against the 20 % mismatched plant
# (docs/identification.md): excitation, closed loop over vcan (native, else in the guest), fit;
# the machine file and report.json in build/ident/. IDENT_ARGS adds options (--duration 2
# --harmonics 3 for a shorter run).
IDENT_OUT := $(BUILD)/ident
IDENT_ARGS ?=
ident: $(HIL_DEPS)
	@mkdir -p $(IDENT_OUT)
	$(HIL_ENV) $(VENV)/bin/pm3r-ident --params host/params/default.json \
	  --plant-params host/params/ident_true.json --out $(IDENT_OUT)/identified.json \
	  --report $(IDENT_OUT)/report.json --work $(IDENT_OUT)/work $(IDENT_ARGS)

lint-python: $(BUILD)/.deps-venv
	$(VENV)/bin/ruff check --config $(HIL_CONFIG) $(HIL_PY_PATHS)
	$(VENV)/bin/ruff format --check --config $(HIL_CONFIG) $(HIL_PY_PATHS)
	$(VENV)/bin/mypy --config-file $(HIL_CONFIG) --cache-dir $(BUILD)/mypy-cache hil/src/pm3r_hil tests/python $(HIL_TOOLS_PY)
	$(VENV)/bin/mypy --config-file $(HIL_CONFIG) --cache-dir $(BUILD)/mypy-cache tests/hil
	$(VENV)/bin/mypy --config-file $(HIL_CONFIG) --cache-dir $(BUILD)/mypy-cache tests/conftest.py tests/cmocka_skips.py tests/fuzz/fuzz_run.py tests/fuzz/make_seeds.py
	$(VENV)/bin/mypy --config-file $(HIL_CONFIG) --cache-dir $(BUILD)/mypy-cache $(HIL_CNC_PY)

# The suite also runs the real pm3r-ref (tests/python/test_reference_cli.py), hence $(REF_CLI);
# test_protocol_c_roundtrip.py compiles the generated protocol C ($(BUILD)/.deps-host).
test-python: lint-python $(REF_CLI) $(REF_LIB) $(BUILD)/.deps-host $(BUILD)/.deps-hil
	PM3R_REF_CLI=$(CURDIR)/$(REF_CLI) PM3R_REF_LIB=$(CURDIR)/$(REF_LIB) PM3R_REF_PARAMS=$(CURDIR)/host/params/default.json \
	  $(PYTEST) -q tests/python

# The HIL session in two guests at once (or on native vcan with --native-if-possible): a guest
# is one CPU (User-mode Linux has no SMP) and the machine has two. Shard 1 runs the files of
# HIL_SHARD_1, shard 2 the rest of tests/hil (a new file lands there: none is left out) and the
# sanitizer pass (tests/hil/san.mk: HIL_SAN_ARGS), whose tests shard 1 only deselects; the two
# halves balanced by the files' measured times (docs/testbed.md). Each guest has its own vcan0
# and vcan1, /tmp and build/uml/guest-* folder. Each shard's numbers go to
# $(HIL_TEST_OUT)/N/results.jsonl, joined into $(HIL_TEST_OUT)/results.jsonl (make bench reads
# it) when both passed. The limit: several times a shard's measured time in the guest on a
# loaded machine. A HIL_TESTS other than tests/hil runs in one guest (shard 2). Linting is
# test-python's (make test runs both).
HIL_SHARD_1 := tests/hil/test_identification.py tests/hil/test_commission.py tests/hil/test_installed.py \
  tests/hil/test_trajectories.py
HIL_SHARD_TESTS_1 := $(if $(filter tests/hil,$(HIL_TESTS)),$(HIL_SHARD_1))
HIL_SHARD_TESTS_2 := $(HIL_TESTS) $(if $(filter tests/hil,$(HIL_TESTS)),$(addprefix --ignore=,$(HIL_SHARD_1)))
HIL_SHARDS := $(if $(HIL_SHARD_TESTS_1),1) 2
HIL_SHARD_ARGS_1 = $(HIL_SAN_TEST_ARGS) --san-elsewhere
HIL_SHARD_ARGS_2 = $(HIL_SAN_ARGS)
.PHONY: hil-test-out $(addprefix test-hil-,1 2)
hil-test-out:
	@rm -rf $(HIL_TEST_OUT) && mkdir -p $(addprefix $(HIL_TEST_OUT)/,$(HIL_SHARDS))
test-hil-1 test-hil-2: test-hil-%: $(HIL_DEPS) hil-test-out
	@printf '%s\n' $(HIL_SHARD_ARGS_$*) > $(HIL_TEST_OUT)/$*/passes.args
	$(HIL_ENV) PM3R_HIL_RESULTS=$(CURDIR)/$(HIL_TEST_OUT)/$*/results.jsonl \
	  $(PY) -m pm3r_hil vm --native-if-possible --rwdir $(HIL_TEST_OUT) --timeout 1500 -- \
	  $(CURDIR)/$(PY) tests/hil/passes.py @$(CURDIR)/$(HIL_TEST_OUT)/$*/passes.args -- $(HIL_PYTEST_OPTIONS) -- \
	  --durations=0 $(HIL_SHARD_TESTS_$*)
test-hil: $(addprefix test-hil-,$(HIL_SHARDS))
	@cat $(wildcard $(addsuffix /results.jsonl,$(addprefix $(HIL_TEST_OUT)/,$(HIL_SHARDS)))) /dev/null \
	  > $(HIL_TEST_OUT)/results.jsonl

TEST_TARGETS += test-python test-hil

# The fault scenarios (pm3r_hil.faults.scenarios): a relay between the bridge's vcan0 and the drives'
# vcan2 drops, duplicates, swaps, delays and alters frames; every scenario in one guest boot (or
# none on native vcan), the table on stdout and $(FAULTS_OUT)/report.json. The fast subset runs
# in the HIL suite (tests/hil/test_faults.py).
FAULTS_OUT := $(BUILD)/faults
.PHONY: faults
faults: $(HIL_DEPS)
	@rm -rf $(FAULTS_OUT) && mkdir -p $(FAULTS_OUT)
	$(HIL_ENV) $(PY) -m pm3r_hil vm --native-if-possible --channel vcan0 --channel vcan2 \
	  --rwdir $(FAULTS_OUT) --timeout 900 -- \
	  $(CURDIR)/$(PY) -m pm3r_hil.faults.scenarios --out $(CURDIR)/$(FAULTS_OUT) --drive $(CURDIR)/$(DRIVE_BIN)
