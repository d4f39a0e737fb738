"""Fleet diagnosis: every unit of a fleet identified against its own baseline and diagnosed, one
task a unit, on Dask (a local cluster by default, an existing scheduler when given).

* :mod:`~sysdiag.fleet.manifest`: the CSV/YAML manifest (unit, baseline, new records, config);
* :mod:`~sysdiag.fleet.tasks`: one unit's identify + diagnose as a function of file paths;
* :mod:`~sysdiag.fleet.engine`: running the tasks (``dask.distributed``, imported on use);
* :mod:`~sysdiag.fleet.stats`: chance alarms for the fleet size, Sidak / Benjamini-Hochberg
  fleet-wide rates, ranking by the size of the change;
* :mod:`~sysdiag.fleet.design`: a simulated fleet with injected faults of known size.

The runner is :mod:`sysdiag.pipeline.fleet`; the commands ``sysdiag fleet ...``.
"""
