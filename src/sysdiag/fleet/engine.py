"""Running one task a unit on Dask (``dask.distributed``), or in this process.

* ``workers=N`` (N >= 1) starts a local cluster of ``N`` worker processes, one thread each
  (the Nanny limits each process's BLAS threads to one), for the length of the run;
* ``scheduler="tcp://host:port"`` sends the tasks to an existing cluster, whose workers must
  have sysdiag installed and see the same files (the tasks read their own records and write
  their own artifacts: only paths and small result rows go through the scheduler);
* ``workers=0`` runs the tasks one after another in this process, without Dask.

A task reports its own errors as a result (a unit's error row). What the engine sees is a
task lost with its workers: a worker that dies mid-task has its tasks rerun on the others by
the scheduler; a task that killed workers ``distributed.scheduler.allowed-failures`` times is
given to ``on_lost``, which turns it into that unit's error row.

Dask is imported only when a run starts.
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from sysdiag.errors import UsageError

#: Seconds to wait for an existing scheduler to answer.
CONNECT_TIMEOUT_S = 20


def default_workers() -> int:
    """Worker processes of a local cluster by default: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_lost: Callable[[Any, BaseException], Any] | None = None,
    name: str = "sysdiag-fleet",
) -> list:
    """``[fn(item) for item in items]`` on Dask, in the order of ``items``.

    Parameters
    ----------
    fn : callable
        A module-level function (the workers import it by name).
    items : sequence
        One small, picklable argument per task.
    workers : int, optional
        Worker processes of a local cluster (default :func:`default_workers`, at most one a
        task); 0 runs in this process without Dask.
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:port``); ``workers`` is then ignored.
    progress : callable, optional
        ``progress(done, total)`` after each finished task.
    on_lost : callable, optional
        ``on_lost(item, exc)`` gives the result of a task that could not be run (its workers
        died); without it the exception propagates.
    name : str
        Prefix of the task keys.

    Returns
    -------
    list
        The results, in the order of ``items``.

    Raises
    ------
    UsageError
        The scheduler cannot be reached.
    """
    items = list(items)
    total = len(items)
    if total == 0:
        return []
    if scheduler is None and workers == 0:
        return _run_here(fn, items, progress)
    from dask.distributed import Client

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise UsageError(
                f"--scheduler {scheduler}: cannot connect ({' '.join(str(exc).split())[:200]})",
                hint="start one with `dask scheduler` and `dask worker ADDRESS`",
            ) from exc
        with client:
            return _run_on(client, fn, items, progress, on_lost, name)
    n = min(int(workers or default_workers()), total)
    with _local_cluster(n) as cluster, Client(cluster, set_as_default=False) as client:
        return _run_on(client, fn, items, progress, on_lost, name)


def _local_cluster(n: int):
    from dask.distributed import LocalCluster

    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        scheduler_port=0,
        silence_logs=logging.CRITICAL,  # a worker closing races its heartbeat: noise
    )


def _run_here(fn, items, progress) -> list:
    results = []
    for done, item in enumerate(items, 1):
        results.append(fn(item))
        if progress is not None:
            progress(done, len(items))
    return results


def _run_on(client, fn, items, progress, on_lost, name) -> list:
    from dask.distributed import as_completed

    run = uuid.uuid4().hex[:8]  # keys unique on a shared scheduler, across runs
    keys = [f"{name}-{run}-{i}" for i in range(len(items))]
    futures = client.map(fn, items, key=keys, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    results: list = [None] * len(items)
    for done, future in enumerate(as_completed(futures, loop=client.loop), 1):
        i = index[future.key]
        try:
            results[i] = future.result()
        except Exception as exc:
            if on_lost is None:
                raise
            results[i] = on_lost(items[i], exc)
        if progress is not None:
            progress(done, len(items))
    return results
