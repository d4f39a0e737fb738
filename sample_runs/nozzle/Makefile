# The thruster nozzle of the ICCMS 2012 paper: a spring-mass-damper (m = 2 kg, k = 6000 N/m,
# c = 5 N s/m) driven by a random force, measured by an accelerometer (and a displacement variant).
ROOT    := $(abspath ../..)
SYSDIAG ?= $(shell command -v sysdiag 2>/dev/null || echo $(ROOT)/.venv/bin/sysdiag)
CONFIG  := $(ROOT)/configs/nozzle.yaml
CONFIG_X := $(ROOT)/configs/nozzle-displacement.yaml
RUNS    := runs

.PHONY: all acquire identify bode params diagnose pid report clean
all: acquire identify bode params diagnose pid report

acquire: $(RUNS)/data.h5 $(RUNS)/valid.h5 $(RUNS)/pulse.csv $(RUNS)/today.h5 $(RUNS)/data_disp.h5

$(RUNS):
	mkdir -p $@

$(RUNS)/data.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e estimation -o $@

$(RUNS)/valid.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e validation -o $@

$(RUNS)/pulse.csv: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e servo_pulse -o $@

$(RUNS)/today.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e stiffness_fault -o $@

$(RUNS)/data_disp.h5: $(CONFIG_X) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG_X) -e estimation -o $@

identify: $(RUNS)/model.json $(RUNS)/model_disp.json

$(RUNS)/model.json: $(RUNS)/data.h5 $(CONFIG)
	$(SYSDIAG) identify $(RUNS)/data.h5 -c $(CONFIG) -o $@ --export $(RUNS)/model.mat

$(RUNS)/model_disp.json: $(RUNS)/data_disp.h5 $(CONFIG_X)
	$(SYSDIAG) identify $(RUNS)/data_disp.h5 -c $(CONFIG_X) -o $@

bode: $(RUNS)/frf.csv

$(RUNS)/frf.csv: $(RUNS)/model.json $(RUNS)/data.h5 $(CONFIG)
	$(SYSDIAG) bode $(RUNS)/model.json --data $(RUNS)/data.h5 -c $(CONFIG) -o $@ \
	    --plot $(RUNS)

params: $(RUNS)/params.json $(RUNS)/params_disp.json

$(RUNS)/params.json: $(RUNS)/model.json $(CONFIG)
	$(SYSDIAG) extract-params $(RUNS)/model.json -c $(CONFIG) -o $@ --plot $(RUNS)

$(RUNS)/params_disp.json: $(RUNS)/model_disp.json $(CONFIG_X)
	$(SYSDIAG) extract-params $(RUNS)/model_disp.json -c $(CONFIG_X) -o $@

diagnose: $(RUNS)/diagnosis_healthy.json $(RUNS)/diagnosis_today.json

# A healthy day against the baseline: exit 0.
$(RUNS)/diagnosis_healthy.json: $(RUNS)/model.json $(RUNS)/valid.h5 $(CONFIG)
	$(SYSDIAG) diagnose --baseline $(RUNS)/model.json $(RUNS)/valid.h5 -c $(CONFIG) -o $@

# The faulty day (stiffness 1 % low): exit 1 is the expected verdict, so make carries on; the
# artifact names the fault and its size.
$(RUNS)/diagnosis_today.json: $(RUNS)/model.json $(RUNS)/today.h5 $(CONFIG)
	-$(SYSDIAG) diagnose --baseline $(RUNS)/model.json $(RUNS)/today.h5 -c $(CONFIG) -o $@ \
	    --plot $(RUNS)/diagnosis

pid: $(RUNS)/pid.json

# The nozzle on its servo-driven gimbal: PID tuned by the Ms-constrained optimiser, compared
# with SIMC, IMC and Ziegler-Nichols on the same plant.
$(RUNS)/pid.json: $(ROOT)/configs/nozzle-gimbal.yaml | $(RUNS)
	$(SYSDIAG) pid -c $(ROOT)/configs/nozzle-gimbal.yaml -o $@ --plot $(RUNS)/pid

# One self-contained HTML page of the run (verdicts, model, Bode, parameters, plots), rewritten
# after every other target.
report: acquire identify bode params diagnose pid
	$(SYSDIAG) report $(RUNS) -o $(RUNS)/report.html -q

clean:
	rm -rf $(RUNS)
