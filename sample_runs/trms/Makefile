# The twin-rotor MIMO system of the Proc IMechE 2002 paper, pitch axis: the identified 4th-order
# model of its eq. 11 at Ts = 0.2 s, excited by a 60 s PRBS, validated on a 3211 and a doublet.
ROOT    := $(abspath ../..)
SYSDIAG ?= $(shell command -v sysdiag 2>/dev/null || echo $(ROOT)/.venv/bin/sysdiag)
CONFIG  := $(ROOT)/configs/trms.yaml
RUNS    := runs

.PHONY: all acquire identify params validate shape report clean
all: acquire identify params validate shape report

acquire: $(RUNS)/estimation.h5 $(RUNS)/valid_3211.h5 $(RUNS)/valid_doublet.h5

$(RUNS):
	mkdir -p $@

$(RUNS)/estimation.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e estimation -o $@

$(RUNS)/valid_3211.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e validation_3211 -o $@

$(RUNS)/valid_doublet.h5: $(CONFIG) | $(RUNS)
	$(SYSDIAG) acquire -c $(CONFIG) -e validation_doublet -o $@

identify: $(RUNS)/model.json $(RUNS)/model_arx.json

$(RUNS)/model.json: $(RUNS)/estimation.h5 $(CONFIG)
	$(SYSDIAG) identify $(RUNS)/estimation.h5 -c $(CONFIG) -o $@

# The paper's first candidate, for comparison: ARX(2,2,1) is biased by the coloured noise.
$(RUNS)/model_arx.json: $(RUNS)/estimation.h5 $(CONFIG)
	$(SYSDIAG) identify $(RUNS)/estimation.h5 -c $(CONFIG) --structure arx --na 2 --nb 2 --nc 0 \
	    --nk 1 -o $@

params: $(RUNS)/modal.json

$(RUNS)/modal.json: $(RUNS)/model.json $(CONFIG)
	$(SYSDIAG) extract-params $(RUNS)/model.json -c $(CONFIG) --template modal -o $@ \
	    --plot $(RUNS)

VALID := $(RUNS)/estimation.h5 $(RUNS)/valid_3211.h5 $(RUNS)/valid_doublet.h5

validate: $(RUNS)/validation.json $(RUNS)/validation_arx.json

# ARMAX(4,4,1,1) passes whiteness and independence (exit 0).
$(RUNS)/validation.json: $(RUNS)/model.json $(VALID) $(CONFIG)
	$(SYSDIAG) validate $(RUNS)/model.json $(VALID) -c $(CONFIG) -o $@ --plot $(RUNS)/validation

# ARX(2,2,1) fails whiteness, as in the paper: exit 1 is the expected verdict here, so make
# carries on (the leading '-'); the artifact is written before the verdict.
$(RUNS)/validation_arx.json: $(RUNS)/model_arx.json $(VALID) $(CONFIG)
	-$(SYSDIAG) validate $(RUNS)/model_arx.json $(VALID) -c $(CONFIG) -o $@

shape: $(RUNS)/shaped.csv

# ZV, ZVD, ZVDD and EI shapers for the identified 0.34 Hz mode on the doublet.
$(RUNS)/shaped.csv: $(RUNS)/model.json $(CONFIG)
	$(SYSDIAG) shape $(RUNS)/model.json --command doublet -c $(CONFIG) -o $@ \
	    --report $(RUNS)/shaping.json --plot $(RUNS)/shaping

# One self-contained HTML page of the run (verdicts, model, Bode, parameters, plots), rewritten
# after every other target.
report: acquire identify params validate shape
	$(SYSDIAG) report $(RUNS) -o $(RUNS)/report.html -q

clean:
	rm -rf $(RUNS)
