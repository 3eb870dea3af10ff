# tests/bench/: `make bench`, the performance figures side by side in one run, into build/bench/
# (report.md, report.json and every raw result); `make test-bench-smoke` (part of make test)
# runs the same code on small inputs in seconds so that it cannot rot. Included from the top
# Makefile after the other fragments, whose variables it reuses:
#   tests/bench/bench_host.c   host timing, callgrind counts and accuracy (C, -O2, linked like
#                              the unit tests against the cores' host archive and the reference)
#   tools/bench_run.py         runs every part and writes the report: its parts are tools/bench/
#                              (collect.py the collectors, goals.py the goals and the judging,
#                              render.py the Markdown, common.py what they share)
#   tools/bench_realtime.py    the real-time part (collect and render; the bus's raw capacity)
#   tools/bench_canload.py     CAN FD bus load from the DBC
#   tests/bench/closed_loop_sim.c  the closed loop without CAN (drive application + plant core,
#                              one thread per drive): the cross-check of the closed-loop runs
#                              over the bus (they must agree to 1%) and the identification part
BENCH_DIR := $(BUILD)/bench
BENCH_HOST := $(BUILD)/tests/bench/bench_host
BENCH_SUPPORT := tests/support/vectors.c tests/support/params_f32.c tests/support/params_q31.c
BENCH_PY := tools/bench_run.py $(wildcard tools/bench/*.py) tools/bench_realtime.py tools/bench_canload.py tools/fw_targets.py $(wildcard tests/bench/*.py)
# The drive program and image come from firmware/app.mk when it defines them; the HIL part and
# the drive image's sizes are reported as not measured otherwise.
BENCH_DRIVE := $(DRIVE_BIN)
BENCH_DRIVE_ELF := $(DRIVE_ELF)
# Every drive image (firmware/app.mk: M4F float, M3 and M0+ fixed point), measured each.
BENCH_DRIVE_RUNS := $(addprefix --drive-run ,$(DRIVE_RUNS))
# Seconds of the coning trajectory streamed in lockstep through the bridge (1 kHz): a few
# seconds of streaming in the guest, plus its boot.
BENCH_HIL_DURATION ?= 2
# Closed loop over the bus (pm3r-hil compare, 8 + 10 + 8 runs of 10,000 lockstep cycles per
# second of trajectory, about a millisecond each in the guest): seconds of trajectory per run and
# the control cycle (the goals' 10 kHz).
BENCH_CL_DURATION ?= 1
BENCH_CL_CYCLE_RATE ?= 10000
BENCH_RUN = PM3R_REF_LIB=$(CURDIR)/$(REF_LIB) MPLCONFIGDIR=$(CURDIR)/$(BENCH_DIR)/mplconfig \
  $(PY) tools/bench_run.py --bench-host $(BENCH_HOST) --fw-build $(FW_DIR) \
  $(addprefix --vecrun ,$(QEMU_VECRUNS))

BENCH_CL_SIM := $(BUILD)/tests/bench/closed_loop_sim
# It builds its frames with the unit tests' frame builders (tests/support/fake_port.c).
$(BENCH_CL_SIM): tests/bench/closed_loop_sim.c tests/support/fake_port.c tests/support/fake_port.h \
    $(APP_HOST_LIB) $(FW_HOST_LIB) $(REF_LIB) $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CC) $(APP_HOST_CFLAGS) -Ifirmware/port/linux -Itests/support -O2 $< tests/support/fake_port.c \
	  $(APP_HOST_LIB) $(FW_HOST_LIB) \
	  -L$(REF_DIR) -lpm3r_ref -Wl,-rpath,$(CURDIR)/$(REF_DIR) -lpthread -lm -o $@
# The HIL identification test measures the following error with it (tests/hil/test_identification.py).
test-hil-1 test-hil-2: $(BENCH_CL_SIM)

$(BENCH_HOST): tests/bench/bench_host.c $(BENCH_SUPPORT) $(wildcard tests/support/*.h) $(GOALS_HDR) \
    $(APP_HOST_LIB) $(FW_HOST_LIB) $(REF_LIB) $(BUILD)/.deps-host $(BUILD)/.deps-bench
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O2 $< $(BENCH_SUPPORT) $(APP_HOST_LIB) $(FW_HOST_LIB) -L$(REF_DIR) -lpm3r_ref \
	  -Wl,-rpath,$(CURDIR)/$(REF_DIR) -lm -o $@

# Vector files for vecrun icount, in the bench's own folder (test-qemu's stay untouched).
bench_vectors = mkdir -p $(1) && $(QEMU_TEST) --top $(CURDIR) --work $(CURDIR)/$(1) \
  --rate $(QEMU_RATE) --write f32 --write q31 >/dev/null

.PHONY: bench test-bench-smoke lint-bench
bench: $(BENCH_HOST) $(QEMU_TEST) $(FW_ELFS) $(BENCH_DRIVE) $(BENCH_DRIVE_ELF) $(DRIVE_ELFS) $(REF_LIB) \
    $(BUILD)/.deps-bench $(BUILD)/.deps-venv $(BUILD)/.deps-hil $(PLANT_BIN) $(BENCH_CL_SIM) $(REF_CLI)
	@$(call bench_vectors,$(BENCH_DIR)/vectors)
	$(BENCH_RUN) --out $(BENCH_DIR) --vectors $(BENCH_DIR)/vectors \
	  $(if $(BENCH_DRIVE_ELF),--drive-elf $(BENCH_DRIVE_ELF)) $(BENCH_DRIVE_RUNS) $(if $(BENCH_DRIVE),--drive $(BENCH_DRIVE)) \
	  --hil-duration $(BENCH_HIL_DURATION) --plant $(PLANT_BIN) --cl-duration $(BENCH_CL_DURATION) \
	  --cl-cycle-rate $(BENCH_CL_CYCLE_RATE) --cl-sim $(BENCH_CL_SIM) --ref-cli $(REF_CLI)

lint-bench: $(BUILD)/.deps-venv
	$(VENV)/bin/ruff check --config $(HIL_CONFIG) $(BENCH_PY)
	$(VENV)/bin/ruff format --check --config $(HIL_CONFIG) $(BENCH_PY)
	$(VENV)/bin/mypy --config-file $(HIL_CONFIG) --cache-dir $(BUILD)/mypy-cache-bench $(BENCH_PY)

# Every part but the runs over the bus (the HIL suite has them, and the short cross-check of
# the bus against closed_loop_sim: tests/hil/test_closed_loop.py), on small inputs: 20 Hz
# sampling, 3 samples, 100 calls per path under QEMU; then the bit-counting and report tests
# against what it wrote (tests/bench/test_commission.py's pm3r-ident takes its excitation from
# pm3r-ref, hence $(REF_CLI)).
test-bench-smoke: lint-bench $(BENCH_HOST) $(QEMU_TEST) $(FW_ELFS) $(BENCH_DRIVE_ELF) $(DRIVE_ELFS) $(REF_LIB) \
    $(BUILD)/.deps-bench $(BENCH_CL_SIM) $(REF_CLI)
	@$(call bench_vectors,$(BENCH_DIR)/smoke/vectors)
	$(BENCH_RUN) --out $(BENCH_DIR)/smoke --vectors $(BENCH_DIR)/smoke/vectors \
	  $(if $(BENCH_DRIVE_ELF),--drive-elf $(BENCH_DRIVE_ELF)) $(BENCH_DRIVE_RUNS) --rate 20 --reps 3 --warmup 1 \
	  --icount-calls 100 --skip hil="not run by the smoke test" --skip realtime="not run by the smoke test" \
	  --skip closed-loop="not run by the smoke test" \
	  --skip commissioning="not run by the smoke test (tests/bench/test_commission.py runs it short)" >/dev/null
	BENCH_SMOKE_DIR=$(CURDIR)/$(BENCH_DIR)/smoke PM3R_CL_SIM=$(CURDIR)/$(BENCH_CL_SIM) $(PY) -m pytest -q -c $(HIL_CONFIG) --rootdir=. \
	  -p no:cacheprovider tests/bench
TEST_TARGETS += test-bench-smoke
