# Sample runs: one folder per scenario, each with a Makefile driving the pipeline one command a
# target. `make -C sample_runs nozzle` runs the nozzle end to end.
SCENARIOS := nozzle trms

.PHONY: all $(SCENARIOS) clean
all: $(SCENARIOS)

$(SCENARIOS):
	$(MAKE) -C $@

clean:
	for s in $(SCENARIOS); do $(MAKE) -C $$s clean; done
