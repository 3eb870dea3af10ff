# host/: the reference model (C++17, Eigen 3), as a shared library with a C ABI, and pm3r-ref.
REF_DIR := $(BUILD)/host
REF_LIB := $(REF_DIR)/libpm3r_ref.so
REF_CLI := $(REF_DIR)/pm3r-ref
REF_SRC := $(filter-out host/src/cli.cpp,$(wildcard host/src/*.cpp))
# pm3r-plant's portable core and options (host/src/plant/, C ABI host/include/pm3r_plant.h).
REF_SRC += host/src/plant/plant.cpp host/src/plant/options.cpp
REF_OBJ := $(patsubst host/src/%.cpp,$(REF_DIR)/obj/%.o,$(REF_SRC))
REF_CXXFLAGS := $(CXXWARN) -O2 -g -fPIC -Ihost/include -Ihost/src -I/usr/include/eigen3 -MMD -MP

$(REF_DIR)/obj/%.o: host/src/%.cpp $(BUILD)/.deps-host
	@mkdir -p $(@D)
	$(CXX) $(REF_CXXFLAGS) -c $< -o $@

$(REF_LIB): $(REF_OBJ)
	$(CXX) -shared -o $@ $^

# The parameter library (host/include/pm3r_params.h): the parser and the rules that need no
# model, in the reference library and on their own for pm3r-drive (link with -lstdc++).
PARAMS_LIB := $(REF_DIR)/libpm3r_params.a
$(PARAMS_LIB): $(REF_DIR)/obj/params.o
	@rm -f $@
	$(AR) rcs $@ $^

$(REF_CLI): host/src/cli.cpp $(REF_LIB)
	$(CXX) $(REF_CXXFLAGS) $< -o $@ -L$(REF_DIR) -lpm3r_ref -Wl,-rpath,'$$ORIGIN'

-include $(REF_OBJ:.o=.d)

# pm3r-plant: the simulated machine on its own CAN FD bus (docs/plant.md). Its core is in the
# library with the plant bus code generated from firmware/protocol/pm3r_plant.dbc (into
# $(PROTO_DIR), firmware/app.mk); main.cpp adds the socket, the clock and the log.
PLANT_BIN := $(REF_DIR)/pm3r-plant
PLANT_CAN_OBJ := $(REF_DIR)/obj/protocol/pm3r_plant_can.o
$(REF_DIR)/obj/plant/%.o: REF_CXXFLAGS += -I$(PROTO_DIR)
$(filter $(REF_DIR)/obj/plant/%.o,$(REF_OBJ)): | $(PROTO_HDR)
$(PLANT_CAN_OBJ): $(PROTO_DIR)/pm3r_plant_can.c $(PROTO_DIR)/pm3r_plant_can.h
	@mkdir -p $(@D)
	$(CC) $(CWARN) -O2 -g -fPIC -c $< -o $@
$(REF_LIB): $(PLANT_CAN_OBJ)
$(PLANT_BIN): host/src/plant/main.cpp $(REF_LIB)
	$(CXX) $(REF_CXXFLAGS) -I$(PROTO_DIR) $< -o $@ -L$(REF_DIR) -lpm3r_ref -Wl,-rpath,'$$ORIGIN'
.PHONY: plant
plant: $(PLANT_BIN)
# tests/python/test_plant_cli.py and tests/hil/test_plant_bus.py run it.
test-python test-hil-1 test-hil-2: $(PLANT_BIN)

.PHONY: host sim
host: $(REF_LIB) $(REF_CLI) $(PLANT_BIN)

SIM_DIR := $(BUILD)/sim
sim: $(REF_CLI) $(BUILD)/.deps-venv
	@mkdir -p $(SIM_DIR)
	$(REF_CLI) simulate --params host/params/default.json --trajectory coning --out $(SIM_DIR)/results.csv --summary $(SIM_DIR)/energy.json
	$(PY) -m pm3r_hil plot --results $(SIM_DIR)/results.csv --summary $(SIM_DIR)/energy.json --params host/params/default.json --out $(SIM_DIR)/plots
	@echo "make sim: results, energy summary and plots in $(SIM_DIR)/"
