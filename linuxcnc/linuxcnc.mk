# linuxcnc/: LinuxCNC drives the pm3r table (docs/linuxcnc.md).
#   pm3r_can.comp   the HAL realtime component (halcompile preprocesses it; built here, not
#                   installed: LinuxCNC loads it from build/linuxcnc/modules)
#   pm3r_cnc.c      its logic, plain C (setpoints, statuses, enable, faults, feedback)
#   gen_config.py   the machine configuration from a machine file (INI values from its limits)
#   run.py          LinuxCNC headless with three drives and the plant: `make linuxcnc`
#   headless.py     LinuxCNC's DISPLAY for those runs (under /usr/bin/python3, LinuxCNC's modules)
#   stubs/          the typed part of those modules (hal, linuxcnc) for mypy (make lint-python)
# The module links the float core (with its forward kinematics), the drives' machine loader
# and the protocol C generated from the DBC, every object built position-independent.
CNC_DIR := $(BUILD)/linuxcnc
CNC_OBJ := $(CNC_DIR)/obj
CNC_MOD := $(CNC_DIR)/modules/pm3r_can.so
CNC_DEPS := $(BUILD)/.deps-linuxcnc $(BUILD)/.deps-host
CNC_INC := -Ilinuxcnc -Ifirmware/include -Ifirmware/src/core -Ifirmware/src/app -Ifirmware/port/linux \
  -Ihost/include -I$(PROTO_DIR)
CNC_CFLAGS := $(CWARN) -O2 -g -fPIC -fno-math-errno $(CNC_INC) -DPM3R_DRIVE_HAVE_Q31=0 -MMD -MP
# What Makefile.modinc (halcompile --print-modinc) gives a uspace module: the RTAPI defines.
CNC_RTFLAGS := -O2 -g -fPIC -I/usr/include/linuxcnc -DRTAPI -D_GNU_SOURCE -Drealtime -D__MODULE__ \
  -DSIM -DUSPACE -fno-fast-math -fno-unsafe-math-optimizations -Wall -Werror -Ilinuxcnc
CNC_CORE := pm3r_fk_f32 pm3r_init_f32 pm3r_kin_f32 pm3r_ff_f32 pm3r_status
# The drives' machine loader checks a machine as the drive does (pm3r_param.c through
# pm3r_drive.c), so the module links the drive application's float side with it (no q31:
# PM3R_DRIVE_HAVE_Q31=0, its objects left out).
CNC_APP := $(filter-out %_q31,$(notdir $(basename $(wildcard firmware/src/app/*.c)))) pm3r_linux_params
CNC_OBJS := $(addprefix $(CNC_OBJ)/,$(addsuffix .o,pm3r_cnc pm3r_hal $(CNC_CORE) $(CNC_APP) pm3r_can \
  pm3r_machine_table))

$(CNC_OBJ)/%.o: linuxcnc/%.c $(CNC_DEPS) | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
$(CNC_OBJ)/%.o: firmware/src/core/%.c $(CNC_DEPS)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
$(CNC_OBJ)/%.o: firmware/src/app/%.c $(CNC_DEPS) | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
$(CNC_OBJ)/%.o: firmware/port/linux/%.c $(CNC_DEPS) | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
$(CNC_OBJ)/pm3r_can.o: $(PROTO_DIR)/pm3r_can.c $(CNC_DEPS)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
$(CNC_OBJ)/pm3r_machine_table.o: $(MACHINE_TABLE) $(CNC_DEPS)
	@mkdir -p $(@D)
	$(CC) $(CNC_CFLAGS) -c $< -o $@
# The component: halcompile writes the C (pins, parameters, rtapi_app_main) from the .comp.
$(CNC_DIR)/gen/pm3r_can_comp.c: linuxcnc/pm3r_can.comp $(CNC_DEPS)
	@mkdir -p $(@D)
	cp $< $(@D)/pm3r_can.comp
	cd $(@D) && halcompile --preprocess pm3r_can.comp
	mv $(@D)/pm3r_can.c $@
$(CNC_OBJ)/pm3r_can_comp.o: $(CNC_DIR)/gen/pm3r_can_comp.c linuxcnc/pm3r_hal.h | $(PROTO_HDR)
	@mkdir -p $(@D)
	$(CC) $(CNC_RTFLAGS) -c $< -o $@
# Linked as Makefile.modinc links a uspace module: only the symbols the module exports
# (.rtapi_export) are global; the reference's parameter parser (C++) comes with libstdc++.
$(CNC_MOD): $(CNC_OBJ)/pm3r_can_comp.o $(CNC_OBJS) $(REF_DIR)/obj/params.o
	@mkdir -p $(@D)
	ld -d -r -o $(CNC_DIR)/pm3r_can.tmp $(CNC_OBJ)/pm3r_can_comp.o
	objcopy -j .rtapi_export -O binary $(CNC_DIR)/pm3r_can.tmp $(CNC_DIR)/pm3r_can.sym
	(echo '{ global : '; tr -s '\0' < $(CNC_DIR)/pm3r_can.sym | xargs -r0 printf '%s;\n' | grep .; \
	  echo 'local : * ; };') > $(CNC_DIR)/pm3r_can.ver
	$(CXX) -shared -Bsymbolic -Wl,--version-script,$(CNC_DIR)/pm3r_can.ver -o $@ $^ -lm
	rm -f $(CNC_DIR)/pm3r_can.tmp $(CNC_DIR)/pm3r_can.sym
	@# a shared object links with undefined symbols; rtapi_app provides hal_* and rtapi_*, and
	@# any other of the project's own would fail only at loadrt
	@if nm -D --undefined-only $@ | grep -w -e 'pm3r_[a-z0-9_]*'; then \
	  echo "$@: the project's symbols above are not linked in (linuxcnc/linuxcnc.mk, CNC_APP)" >&2; \
	  rm -f $@; exit 1; fi

.PHONY: linuxcnc-module
linuxcnc-module: $(CNC_MOD)

-include $(wildcard $(CNC_OBJ)/*.d)

# CI's stages (Makefile: deps, test-build): the linuxcnc packages with the other groups, the
# module with the other programs.
deps: $(BUILD)/.deps-linuxcnc
test-build: $(CNC_MOD)

# `make linuxcnc [GCODE=FILE]`: LinuxCNC headless runs the program (default the built-in
# linuxcnc/programs/pm3r_demo.ngc, after an MDI jog) through the three drives in the test bed's
# guest, once in open loop (every status on the bus then checked against the reference at the
# setpoints the drives decoded, and the table printed) and twice in closed loop on pm3r-plant,
# feedforward off then on at the feed override CNC_FF_FEED (the following error of each
# printed). Output in build/linuxcnc/run/.
CNC_RUN := $(CNC_DIR)/run
CNC_MACHINE ?= host/params/default.json
CNC_RUNPY = $(CURDIR)/$(PY) linuxcnc/run.py --machine $(CURDIR)/$(CNC_MACHINE)
# The feed override of the closed-loop runs with the feedforward off and on: in the guest the
# drives' loops are slow (docs/linuxcnc.md, "Running it"), and at full feed the run without
# feedforward reached the drives' following-error limit.
CNC_FF_FEED := 0.4
.PHONY: linuxcnc
linuxcnc: $(CNC_MOD) $(DRIVE_BIN) $(PLANT_BIN) $(BUILD)/.deps-venv $(BUILD)/.deps-linuxcnc $(BUILD)/.deps-hil
	rm -rf $(CNC_RUN)
	$(VENV)/bin/pm3r-hil vm --rwdir $(CNC_RUN) -- /bin/sh -c '\
	  $(CNC_RUNPY) --out $(CURDIR)/$(CNC_RUN)/program $(if $(GCODE),--gcode $(abspath $(GCODE))); \
	  $(CNC_RUNPY) --out $(CURDIR)/$(CNC_RUN)/ff --closed-loop \
	    --run ff=off,feed=$(CNC_FF_FEED) --run ff=on,feed=$(CNC_FF_FEED) \
	    $(if $(GCODE),--gcode $(abspath $(GCODE)))'
	$(PY) -m pm3r_hil.check.cnc --log $(CNC_RUN)/program/bus.log --params $(CNC_MACHINE) \
	  --json $(CNC_RUN)/program/check.json
	$(PY) linuxcnc/run.py --judge $(CNC_RUN)/program $(CNC_RUN)/ff

# tests/unit/test_cnc.c builds the component's logic into itself.
$(UT_DIR)/plain/test_cnc $(UT_DIR)/san/test_cnc $(UT_DIR)/clang/test_cnc: linuxcnc/pm3r_cnc.c linuxcnc/pm3r_cnc.h

# The scenarios of docs/linuxcnc.md in the test bed's guest, open loop, one LinuxCNC session
# (a session's start and end cost LinuxCNC's launcher 20 s or more in the guest): the program to
# completion with every status checked, then the program again with an E-stop in the middle
# (the drives stopped within three servo periods, no setpoint after the press).
TEST_TARGETS += test-linuxcnc
.PHONY: test-linuxcnc test-linuxcnc-closed
test-linuxcnc: $(CNC_MOD) $(DRIVE_BIN) $(PLANT_BIN) $(BUILD)/.deps-venv $(BUILD)/.deps-linuxcnc $(BUILD)/.deps-hil
	rm -rf $(CNC_DIR)/test
	$(VENV)/bin/pm3r-hil vm --rwdir $(CNC_DIR)/test -- \
	  $(CNC_RUNPY) --out $(CURDIR)/$(CNC_DIR)/test/program --run once --run estop=3
	$(PY) -m pm3r_hil.check.cnc --log $(CNC_DIR)/test/program/bus.log --params $(CNC_MACHINE)
	$(PY) linuxcnc/run.py --judge $(CNC_DIR)/test/program

# The closed-loop scenarios, not in make test: they do not pass in the guest on this machine
# (docs/linuxcnc.md, "Not done yet"). On pm3r-plant, the program with the feedforward off, then
# on, at the feed override CNC_FF_FEED (the following error of each), then once more at full
# feed with slider 2 jammed 3 s into it (amp-fault, the stream stopped).
test-linuxcnc-closed: $(CNC_MOD) $(DRIVE_BIN) $(PLANT_BIN) $(BUILD)/.deps-venv $(BUILD)/.deps-linuxcnc $(BUILD)/.deps-hil
	rm -rf $(CNC_DIR)/test-closed
	$(VENV)/bin/pm3r-hil vm --rwdir $(CNC_DIR)/test-closed -- \
	  $(CNC_RUNPY) --out $(CURDIR)/$(CNC_DIR)/test-closed/closed --closed-loop --jam 2@usr1 \
	    --run ff=off,feed=$(CNC_FF_FEED) --run ff=on,feed=$(CNC_FF_FEED) --run ff=on,jam=3
	$(PY) linuxcnc/run.py --judge $(CNC_DIR)/test-closed/closed
