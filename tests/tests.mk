# tests/: every tests/unit/test_*.c is a cmocka program, built twice (plain -O2 and under
# ASan/UBSan) against the host build of the firmware core, tests/support/*.c and the reference.
UT_DIR := $(BUILD)/tests
UT_SRC := $(wildcard tests/unit/test_*.c)
UT_SUPPORT := $(wildcard tests/support/*.c)
UT_NAMES := $(patsubst tests/unit/%.c,%,$(UT_SRC))
UT_CFLAGS := $(CWARN) -g -Ifirmware/include -Ihost/include -Itests/support -DPM3R_TOP='"$(CURDIR)"' $(APP_UT_CFLAGS)
UT_LIBS := -L$(REF_DIR) -lpm3r_ref -Wl,-rpath,$(CURDIR)/$(REF_DIR) -lcmocka -lm

$(UT_DIR)/plain/%: tests/unit/%.c $(UT_SUPPORT) $(wildcard tests/support/*.h) $(APP_HOST_LIB) $(FW_HOST_LIB) $(REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O2 $< $(UT_SUPPORT) $(APP_HOST_LIB) $(FW_HOST_LIB) $(UT_LIBS) -o $@

$(UT_DIR)/san/%: tests/unit/%.c $(UT_SUPPORT) $(wildcard tests/support/*.h) $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(REF_LIB)
	@mkdir -p $(@D)
	$(CC) $(UT_CFLAGS) -O1 $(SANITIZE) $< $(UT_SUPPORT) $(APP_HOST_LIB_SAN) $(FW_HOST_LIB_SAN) $(UT_LIBS) -o $@

UT_BINS := $(addprefix $(UT_DIR)/plain/,$(UT_NAMES)) $(addprefix $(UT_DIR)/san/,$(UT_NAMES))

.PHONY: test-unit
test-unit: $(UT_BINS)
	@set -eo pipefail; for t in $(UT_BINS); do echo "== $$t"; $$t 2>&1 | python3 tests/cmocka_skips.py $$t; done

TEST_TARGETS += test-unit
