# A fleet of 200 simulated nozzle units (configs/nozzle.yaml's plant, each unit's m, k, c spread
# by 5 %), 20 of them with an injected fault of known kind and size (stiffness, mass, damping,
# sensor bias, sensor gain): each unit identified against its own baseline record and diagnosed
# on its test-day record, on a local Dask cluster (WORKERS=N to choose its size, SCHEDULER=
# tcp://host:port for an existing cluster), then checked against the truth. A rerun skips the
# units whose artifacts are up to date.
ROOT    := $(abspath ../..)
SYSDIAG ?= $(shell command -v sysdiag 2>/dev/null || echo $(ROOT)/.venv/bin/sysdiag)
PYTHON  ?= $(shell test -x $(ROOT)/.venv/bin/python && echo $(ROOT)/.venv/bin/python || echo python3)
CONFIG  := $(ROOT)/configs/nozzle.yaml
RUNS    := runs
UNITS   ?= 200
FAULTS  ?= 20
SEED    ?= 1
ENGINE  := $(if $(SCHEDULER),--scheduler $(SCHEDULER),$(if $(WORKERS),--workers $(WORKERS)))

.PHONY: all simulate identify diagnose check clean
all: simulate diagnose check

simulate: $(RUNS)/fleet/manifest.csv

$(RUNS)/fleet/manifest.csv: $(CONFIG)
	$(SYSDIAG) fleet simulate -c $(CONFIG) --units $(UNITS) --faults $(FAULTS) --seed $(SEED) \
	    -o $(RUNS)/fleet $(ENGINE)

identify: $(RUNS)/fleet/manifest.csv
	$(SYSDIAG) fleet identify $(RUNS)/fleet/manifest.csv -c $(CONFIG) -o $(RUNS)/out $(ENGINE)

# Exit 1 is the expected verdict (the fleet has faulty units); anything else stops make.
diagnose: $(RUNS)/fleet/manifest.csv
	status=0; $(SYSDIAG) fleet diagnose $(RUNS)/fleet/manifest.csv -c $(CONFIG) -o $(RUNS)/out \
	    $(ENGINE) || status=$$?; \
	echo "fleet diagnose: exit $$status (1 expected: faults found)"; test $$status -eq 1

check: $(RUNS)/out/fleet.h5
	$(PYTHON) check_fleet.py $(RUNS)/fleet/truth.csv $(RUNS)/out/fleet.h5

clean:
	rm -rf $(RUNS)
