# tests/fuzz/: coverage-guided fuzzing with libFuzzer (clang), under ASan and UBSan. Included from
# the top Makefile after firmware/app.mk and host/host.mk, whose source lists it reuses.
#   tests/fuzz/fuzz_<target>.c     one harness per input path (tests/fuzz/README.md)
#   tests/fuzz/corpus/<target>/    the committed seeds (tests/fuzz/make_seeds.py writes them)
#   tests/fuzz/regress/<target>/   every input that once failed, replayed by make test
# `make fuzz FUZZ_S=60` fuzzes each harness that long into build/fuzz/ and writes
# build/fuzz/report.json (executions, seconds, crashes per harness); `make test-fuzz` (part of
# make test) replays the seeds and the regressions and fuzzes each harness FUZZ_TEST_S seconds.
FUZZ_DIR := $(BUILD)/fuzz
FUZZ_S ?= 60
FUZZ_TEST_S ?= 5
FUZZ_CC := clang
FUZZ_CXX := clang++
FUZZ_TARGETS := drive core params trajectory plant
FUZZ_SAN := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
# Instrumented for coverage but not linked with libFuzzer's main: the product's objects.
FUZZ_CFLAGS := $(CWARN) -g -O1 $(FUZZ_SAN) -fsanitize=fuzzer-no-link -fno-math-errno \
  $(APP_INC) -Ifirmware/src/core -Ihost/include -Itests/support -Itests/fuzz \
  -DPM3R_DRIVE_HAVE_Q31=$(APP_HAVE_Q31) -MMD -MP
FUZZ_CXXFLAGS := $(CXXWARN) -g -O1 $(FUZZ_SAN) -fsanitize=fuzzer-no-link -Ihost/include -Ihost/src \
  -I/usr/include/eigen3 -I$(PROTO_DIR) -MMD -MP
FUZZ_FW_SRC := $(FW_CORE_SRC) $(APP_SRC) tests/support/fake_port.c
FUZZ_FW_OBJ := $(addprefix $(FUZZ_DIR)/obj/fw/,$(notdir $(FUZZ_FW_SRC:.c=.o))) $(FUZZ_DIR)/obj/fw/pm3r_machine_table.o
# The reference library's objects, with the plant bus code its plant core packs frames with.
# The identification code (regressor, excitation design) is reached by no harness: it goes in as
# the plain build compiled it (gcc, host/host.mk; the two slowest files of the project, so not
# compiled again here, as tests/hil/san.mk does), linked last, so that shared templates come
# from the instrumented objects. clang still checks the two files' warnings, without making
# code (-fsyntax-only: 17 s of CPU here against 55 s for clang -O1 objects).
FUZZ_REF_PLAIN_SRC := host/src/regressor.cpp host/src/excitation.cpp
FUZZ_REF_OBJ := $(patsubst host/src/%.cpp,$(FUZZ_DIR)/obj/host/%.o,$(filter-out $(FUZZ_REF_PLAIN_SRC),$(REF_SRC))) \
  $(FUZZ_DIR)/obj/fw/pm3r_plant_can.o $(patsubst host/src/%.cpp,$(REF_DIR)/obj/%.o,$(FUZZ_REF_PLAIN_SRC))
FUZZ_REF_PLAIN_CHECKED := $(patsubst host/src/%.cpp,$(FUZZ_DIR)/obj/host-plain/%.checked,$(FUZZ_REF_PLAIN_SRC))
FUZZ_BINS := $(addprefix $(FUZZ_DIR)/bin/fuzz_,$(FUZZ_TARGETS))
FUZZ_DEPS := $(BUILD)/.deps-fuzz $(BUILD)/.deps-host

$(FUZZ_DIR)/obj/fw/%.o: %.c $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@
$(FUZZ_DIR)/obj/fw/%.o: firmware/src/core/%.c $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@
$(FUZZ_DIR)/obj/fw/%.o: $(PROTO_DIR)/%.c $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@
$(FUZZ_FW_OBJ) $(FUZZ_REF_OBJ): | $(PROTO_HDR)
$(FUZZ_DIR)/obj/fw/%.o: tests/support/%.c $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@
$(FUZZ_DIR)/obj/fw/pm3r_machine_table.o: $(MACHINE_TABLE) $(FUZZ_DEPS)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@
$(FUZZ_DIR)/obj/host/%.o: host/src/%.cpp $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CXX) $(FUZZ_CXXFLAGS) -c $< -o $@
$(FUZZ_DIR)/obj/host-plain/%.checked: host/src/%.cpp $(FUZZ_DEPS) tests/fuzz/fuzz.mk
	@mkdir -p $(@D)
	$(FUZZ_CXX) $(CXXWARN) -Ihost/include -Ihost/src -I/usr/include/eigen3 -MMD -MP -MF $(@:.checked=.d) -MT $@ \
	  -fsyntax-only $<
	@touch $@

# The firmware harnesses link the core and the app; the host ones the reference's objects.
$(FUZZ_DIR)/bin/fuzz_drive $(FUZZ_DIR)/bin/fuzz_core: $(FUZZ_DIR)/bin/fuzz_%: tests/fuzz/fuzz_%.c \
    tests/fuzz/fuzz_common.h $(FUZZ_FW_OBJ)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -fsanitize=fuzzer $< $(FUZZ_FW_OBJ) -lm -o $@
$(FUZZ_DIR)/bin/fuzz_params $(FUZZ_DIR)/bin/fuzz_trajectory $(FUZZ_DIR)/bin/fuzz_plant: $(FUZZ_DIR)/bin/fuzz_%: tests/fuzz/fuzz_%.c \
    tests/fuzz/fuzz_common.h $(FUZZ_REF_OBJ) $(FUZZ_REF_PLAIN_CHECKED)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $(FUZZ_DIR)/obj/fuzz_$*.o
	$(FUZZ_CXX) $(FUZZ_SAN) -fsanitize=fuzzer $(FUZZ_DIR)/obj/fuzz_$*.o $(FUZZ_REF_OBJ) -lm -o $@

.PHONY: fuzz fuzz-build test-fuzz
fuzz-build: $(FUZZ_BINS)

fuzz: $(FUZZ_BINS)
	python3 tests/fuzz/fuzz_run.py --bin $(FUZZ_DIR)/bin --work $(FUZZ_DIR) --seconds $(FUZZ_S) \
	  --report $(FUZZ_DIR)/report.json $(FUZZ_TARGETS)

test-fuzz: $(FUZZ_BINS)
	python3 tests/fuzz/fuzz_run.py --bin $(FUZZ_DIR)/bin --work $(FUZZ_DIR)/test --seconds $(FUZZ_TEST_S) --fresh \
	  --report $(FUZZ_DIR)/test/report.json $(FUZZ_TARGETS)

TEST_TARGETS += test-fuzz
-include $(wildcard $(FUZZ_DIR)/obj/*/*.d $(FUZZ_DIR)/obj/*.d)
