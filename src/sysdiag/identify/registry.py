"""One entry point for every estimator: ``fit(datas, cfg) -> FitResult``.

:data:`ESTIMATORS` maps each structure to its estimator; an entry imports its estimator module
on demand, so that a command only loads the numerics it uses. A new estimator is one function
and one entry of the table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sysdiag.data import IOData, check_records, data_digest
from sysdiag.errors import InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.preprocess import estimation_residual_mean, preprocess_records
from sysdiag.model.types import Model

if TYPE_CHECKING:
    from sysdiag.identify.recursive.trajectory import RecursiveTrajectory

ProgressFn = Callable[[int, int | None], None]


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit` returns: the model and what the estimation made on the side.

    Attributes
    ----------
    model : Model
        The estimate, with ``preprocessing`` and the data digests recorded.
    grid : list of dict or None
        Order selection (``cfg.grid`` set): one row per candidate, see
        :func:`sysdiag.identify.order.select_order`.
    trajectory : RecursiveTrajectory or None
        Recursive estimation (structure ``"rls"``): the estimate after every sample.
    """

    model: Model
    grid: list[dict] | None = None
    trajectory: RecursiveTrajectory | None = None


#: ``estimator(records, cfg, progress, threads)``; ``threads`` (BLAS threads, None: the
#: estimator's default) matters to estimators that set their own BLAS limit (PEM).
Estimator = Callable[[list[IOData], IdentifyConfig, ProgressFn | None, int | None], FitResult]


def _arx(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.arx import fit_arx

    return FitResult(fit_arx(records, cfg))


def _iv(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.iv import fit_iv

    return FitResult(fit_iv(records, cfg))


def _pem(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.pem.estimator import fit_pem

    return FitResult(fit_pem(records, cfg, progress=progress, threads=threads))


def _subspace(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.subspace.estimators import fit_subspace

    return FitResult(fit_subspace(records, cfg, progress=progress))


def _recursive(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.recursive.estimators import fit_recursive

    if len(records) != 1:
        raise InputDataError(f"recursive estimation takes one record, got {len(records)}")
    model, trajectory = fit_recursive(records[0], cfg, progress=progress)
    return FitResult(model, trajectory=trajectory)


def _auto(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.auto import fit_auto

    return FitResult(fit_auto(records, cfg, progress=progress, threads=threads))


def _order_grid(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.order import select_order

    model, rows = select_order(records, cfg)
    return FitResult(model, grid=rows)


def _tf(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.continuous.srivc import fit_tf

    return FitResult(fit_tf(records, cfg, progress=progress))


def _greybox(
    records: list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None, threads: int | None
) -> FitResult:
    from sysdiag.identify.greybox.model import fit_greybox

    return FitResult(fit_greybox(records, cfg, progress=progress))


#: The estimator of every structure (``cfg.grid`` set: order selection instead).
ESTIMATORS: dict[str, Estimator] = {
    "arx": _arx,
    "iv": _iv,
    "armax": _pem,
    "oe": _pem,
    "bj": _pem,
    "poly": _pem,
    "n4sid": _subspace,
    "moesp": _subspace,
    "rls": _recursive,
    "auto": _auto,
    "tf": _tf,
    "greybox": _greybox,
}


def fit(
    datas: IOData | list[IOData],
    cfg: IdentifyConfig,
    progress: ProgressFn | None = None,
    threads: int | None = None,
) -> FitResult:
    """Preprocess the records and estimate the configured structure.

    Parameters
    ----------
    datas : IOData or list of IOData
        One record, or several experiments of the same system (same channels and ``ts``).
    cfg : IdentifyConfig
        Structure, orders, estimator options, preprocessing, optional order grid.
    progress : callable, optional
        ``progress(done, total)`` for long estimations.
    threads : int, optional
        BLAS threads of the estimation, whatever the structure (``sysdiag identify
        --threads``). Default: the BLAS libraries' own setting, except that PEM uses
        ``sysdiag.identify.pem.estimator.BLAS_THREADS``.

    Returns
    -------
    FitResult
        The model (``preprocessing``, ``offsets``, ``info["n_records"]`` and
        ``info["data_sha256"]`` recorded), with the order-selection table or the recursive
        trajectory when the estimation made one.

    Raises
    ------
    InputDataError
        No record, a record without input or output channel, or records whose channel
        counts or sample times differ.
    """
    records = datas if isinstance(datas, list) else [datas]
    _check_compatible(records)
    processed, steps, offsets = preprocess_records(records, cfg.preprocess)
    estimator = _order_grid if cfg.grid is not None else ESTIMATORS.get(cfg.structure)
    if estimator is None:  # pragma: no cover - the config schema restricts structure
        raise InputDataError(f"unknown structure {cfg.structure!r}")
    if threads is None:
        result = estimator(processed, cfg, progress, None)
    else:
        from threadpoolctl import threadpool_limits

        threads = max(1, int(threads))
        with threadpool_limits(limits=threads, user_api="blas"):
            result = estimator(processed, cfg, progress, threads)
    model = result.model
    model.preprocessing = {"steps": steps[0] if len(steps) == 1 else steps}
    model.offsets = offsets
    model.fit["residual_mean"] = estimation_residual_mean(model, processed)
    model.info.setdefault("n_records", len(records))
    model.info["data_sha256"] = [data_digest(r) for r in records]
    return result


def _check_compatible(records: list[IOData]) -> None:
    if not records:
        raise InputDataError("no dataset given")
    for k, rec in enumerate(records):
        if rec.u.shape[1] == 0:
            raise InputDataError(f"dataset {k + 1}: has no input channel to identify from")
        if rec.y.shape[1] == 0:
            raise InputDataError(f"dataset {k + 1}: has no output channel to identify")
    check_records(records, [f"dataset {k + 1}" for k in range(len(records))])
