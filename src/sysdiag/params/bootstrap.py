"""Percentile intervals of any data-driven estimate by resampling contiguous segments."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import EstimationError, InputDataError, SysdiagError
from sysdiag.params.result import PhysicalParameters

#: Give up when more than this fraction of the replicates fail.
MAX_FAILED_FRACTION = 0.5


def bootstrap_intervals(
    fn: Callable[[IOData | list[IOData]], PhysicalParameters],
    data: IOData,
    n_boot: int = 200,
    segments: int = 10,
    seed: int = 0,
    level: float = 0.95,
) -> PhysicalParameters:
    """Percentile intervals by resampling contiguous segments of a record.

    The record is cut into `segments` contiguous pieces; each replicate draws `segments`
    pieces with replacement (``numpy.random.default_rng(seed)``) and passes them to `fn` as a
    list of records (multi-experiment data: no artificial joints).

    `fn` must not depend on the state at the start of each piece. The time-data templates of
    this module qualify (they only drop the filter edges of each piece). A dynamic model fitted
    from zero initial conditions per record (``fit_pem``) does not: the unmodelled start-up
    transients of the pieces inflate and bias the spread (by a factor 30 to 70 on the nozzle
    SDOF with 2 to 5 s pieces); use the model's delta-method intervals there.

    Parameters
    ----------
    fn : callable
        ``fn(records) -> PhysicalParameters``; must accept one IOData (the point estimate on
        the whole record) and a list of IOData (the replicates), e.g. ``lambda r:
        sdof_from_model(fit_pem(r, cfg))`` or :func:`rigid_stage_from_data`.
    data : IOData
        The record.
    n_boot : int, optional
        Replicates.
    segments : int, optional
        Pieces per record.
    seed : int, optional
        Random seed.
    level : float, optional
        Confidence level of the percentile intervals.

    Returns
    -------
    PhysicalParameters
        The point estimate ``fn(data)`` with ``std`` the bootstrap standard deviation and
        ``ci95`` the percentile interval at `level`; ``info["bootstrap"]`` holds the
        settings and the number of failed replicates.

    Raises
    ------
    InputDataError
        Fewer than two segments or replicates.
    EstimationError
        More than half of the replicates fail.
    """
    if segments < 2 or n_boot < 2:
        raise InputDataError("the bootstrap needs at least 2 segments and 2 replicates")
    base = fn(data)
    edges = np.linspace(0, data.n_samples, segments + 1).astype(int)
    pieces = [data.select(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    rng = np.random.default_rng(seed)
    names = list(base.parameters)
    draws, failed = [], 0
    for _ in range(n_boot):
        idx = rng.integers(0, segments, size=segments)
        try:
            res = fn([pieces[k] for k in idx])
            draws.append([res.value(n) for n in names])
        except (SysdiagError, np.linalg.LinAlgError, ValueError):
            failed += 1
    if failed > MAX_FAILED_FRACTION * n_boot:
        raise EstimationError(
            f"bootstrap: {failed} of {n_boot} replicates failed",
            hint="use fewer, longer segments",
        )
    arr = np.asarray(draws)
    lo, hi = 50.0 * (1 - level), 50.0 * (1 + level)
    out = PhysicalParameters(template=base.template, checks=list(base.checks), info=dict(base.info))
    for k, n in enumerate(names):
        p = dict(base.parameters[n])
        col = arr[:, k]
        p["std"] = float(np.std(col, ddof=1))
        p["ci95"] = [float(np.percentile(col, lo)), float(np.percentile(col, hi))]
        p["method"] = f"{p['method']} + segment bootstrap"
        out.parameters[n] = p
    out.info["bootstrap"] = {
        "n_boot": n_boot,
        "segments": segments,
        "seed": seed,
        "level": level,
        "failed": failed,
        "interval": "percentile",
    }
    if failed:
        out.checks.append(f"bootstrap: {failed} of {n_boot} replicates failed and were dropped")
    return out
