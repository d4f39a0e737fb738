"""Estimators for long records, streamed block by block with memory flat in the record length.

A record longer than :data:`sysdiag.artifacts.stream.LONG_RECORD_SAMPLES` is identified here
(``identify`` opens it as a block source and dispatches to :func:`fit_streamed`) when its
structure has a streamed path:
ARX (:mod:`.arx`, one or two passes), OE with one input per output (:mod:`.oe`, one pass
per Steiglitz-McBride and Gauss-Newton iteration) and N4SID/MOESP (:mod:`.subspace`, four
passes). Each gives the model the in-memory estimator gives (the reference, equal to
rounding), with the same preprocessing record, offsets,
``fit["residual_mean"]`` and data digests as :func:`sysdiag.identify.registry.fit`.
Other structures and preprocessing steps read the record into memory up to
:data:`IN_MEMORY_MAX_SAMPLES` samples (:func:`route`), and are refused beyond it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sysdiag.errors import ConfigError
from sysdiag.identify.config import IdentifyConfig

#: Structures with a streamed estimator.
STREAMED_STRUCTURES = ("arx", "oe", "n4sid", "moesp")
#: Samples per block of a streamed pass (2^18: 2 MB a channel; with the reader's checks and
#: copies a SISO pass holds about 50 MB at a time, against 180 MB for 2^20 samples, and larger
#: blocks are no faster).
BLOCK_SAMPLES = 1 << 18
#: Largest record (total samples over the files) that a structure without a streamed path
#: still reads into memory; beyond it ``identify`` refuses (exit 2). A 2e7-sample record
#: peaked at 2 GB in the in-memory ARX fit.
IN_MEMORY_MAX_SAMPLES = 20_000_000


def streamed_problem(cfg: IdentifyConfig, n_inputs: int | None = None) -> str | None:
    """Why `cfg` has no streamed path (a phrase naming the structure or option), or None."""
    if cfg.grid is not None:
        return "an order search (identify.grid)"
    if cfg.structure not in STREAMED_STRUCTURES:
        return f"structure '{cfg.structure}'"
    pre = cfg.preprocess
    if pre.detrend:
        return "identify.preprocess.detrend"
    if pre.prefilter is not None:
        return "identify.preprocess.prefilter"
    if pre.decimate > 1:
        return "identify.preprocess.decimate"
    if cfg.structure == "oe" and n_inputs is not None and n_inputs > 1:
        return f"structure 'oe' with {n_inputs} inputs"
    if cfg.structure == "oe" and cfg.init == "iv":
        return "identify.init 'iv' for structure 'oe'"
    return None


def route(
    cfg: IdentifyConfig,
    n_inputs: int,
    total_samples: int,
    long_samples: int,
    estimate_delays: bool = False,
) -> str:
    """``"stream"`` or ``"memory"`` for records of which at least one is long.

    Parameters
    ----------
    cfg : IdentifyConfig
        The configuration.
    n_inputs : int
        Inputs of the records.
    total_samples : int
        Samples of all records.
    long_samples : int
        The length above which a record is streamed (for the message).
    estimate_delays : bool
        ``identify --estimate-delays`` (in memory only).

    Returns
    -------
    str
        ``"stream"`` (:func:`fit_streamed`) or ``"memory"`` (no streamed path, but the records
        fit: the in-memory estimator).

    Raises
    ------
    ConfigError
        No streamed path and more than :data:`IN_MEMORY_MAX_SAMPLES` samples (exit 2), naming
        what has no streamed path and the limits.
    """
    problem = streamed_problem(cfg, n_inputs)
    if problem is None and estimate_delays:
        problem = "--estimate-delays"
    if problem is None:
        return "stream"
    if total_samples <= IN_MEMORY_MAX_SAMPLES:
        return "memory"
    raise ConfigError(
        f"identify: {problem} has no streamed path, and the records hold {total_samples:.3g} "
        f"samples (streamed above {long_samples:.3g}, read into memory up to "
        f"{IN_MEMORY_MAX_SAMPLES:.3g})",
        hint=f"use structure {' or '.join(STREAMED_STRUCTURES)} (one input for oe) without "
        "detrend, prefilter, decimation or grid, or cut the record",
    )


def fit_streamed(
    sources: Sequence,
    cfg: IdentifyConfig,
    progress: Callable | None = None,
    threads: int | None = None,
):
    """Estimate the configured structure from long records without reading them whole.

    Parameters
    ----------
    sources : sequence of BlockSource
        The records (several = multi-experiment), each read through a block source
        (:class:`sysdiag.artifacts.stream.RecordStream`; its block size is the pass's).
    cfg : IdentifyConfig
        A structure of :data:`STREAMED_STRUCTURES` (see :func:`streamed_problem`).
    progress : callable, optional
        ``progress(done, total)`` (OE: after every Gauss-Newton iteration).
    threads : int, optional
        BLAS threads (default: ARX the libraries' own, OE
        :data:`sysdiag.identify.pem.estimator.BLAS_THREADS`).

    Returns
    -------
    FitResult
        As :func:`sysdiag.identify.registry.fit` returns; ``model.info["streamed"]`` holds
        the block size and the number of passes.

    Raises
    ------
    ConfigError
        The structure or preprocessing has no streamed path.
    """
    from threadpoolctl import threadpool_limits

    from sysdiag.identify.registry import FitResult
    from sysdiag.identify.streamed.passes import StreamedRecords

    records = StreamedRecords(sources)
    problem = streamed_problem(cfg, records.nu)
    if problem is not None:
        raise ConfigError(f"identify: {problem} has no streamed path for long records")
    remove_mean = cfg.preprocess.remove_mean
    if cfg.structure == "oe":
        from sysdiag.identify.pem.estimator import BLAS_THREADS
        from sysdiag.identify.streamed.oe import fit_oe_streamed

        limit = BLAS_THREADS if threads is None else max(1, int(threads))
        with threadpool_limits(limits=limit, user_api="blas"):
            model, res_mean, first = fit_oe_streamed(records, cfg, remove_mean, progress)
    elif cfg.structure in ("n4sid", "moesp"):
        from sysdiag.identify.streamed.subspace import fit_subspace_streamed

        limit = None if threads is None else max(1, int(threads))
        with threadpool_limits(limits=limit, user_api="blas"):
            model, res_mean, first = fit_subspace_streamed(records, cfg, remove_mean, progress)
    else:
        from sysdiag.identify.streamed.arx import fit_arx_streamed

        if threads is None:
            model, res_mean, first = fit_arx_streamed(records, cfg, remove_mean)
        else:
            with threadpool_limits(limits=max(1, int(threads)), user_api="blas"):
                model, res_mean, first = fit_arx_streamed(records, cfg, remove_mean)
    ny = records.ny
    means = first.pooled_means()
    mu, my = means[ny:], means[:ny]
    if remove_mean:
        steps = [{"remove_mean": {"u": mu.tolist(), "y": my.tolist()}} for _ in records.streams]
        offsets = {"u": mu.tolist(), "y": my.tolist()}
    else:
        steps = [{} for _ in records.streams]
        offsets = {"u": [0.0] * records.nu, "y": [0.0] * ny}
    model.preprocessing = {"steps": steps[0] if len(steps) == 1 else steps}
    model.offsets = offsets
    finite = all(v == v and abs(v) != float("inf") for v in res_mean)
    model.fit["residual_mean"] = [float(v) for v in res_mean] if finite else None
    model.info.setdefault("n_records", len(records.streams))
    model.info["data_sha256"] = list(first.digests)
    model.info["streamed"] = {"block_samples": records.block_samples, "passes": records.passes}
    return FitResult(model)
