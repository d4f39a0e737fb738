# Sample runs: one folder per scenario, each with a Makefile driving the pipeline one command a
# target. `make -C sample_runs nozzle` runs the nozzle end to end.
SCENARIOS := nozzle trms
# Not in `all`: `make -C sample_runs fleet` (200 units on a local Dask cluster) takes minutes.
EXTRAS := fleet

.PHONY: all $(SCENARIOS) $(EXTRAS) clean
all: $(SCENARIOS)

$(SCENARIOS) $(EXTRAS):
	$(MAKE) -C $@

clean:
	for s in $(SCENARIOS) $(EXTRAS); do $(MAKE) -C $$s clean; done
