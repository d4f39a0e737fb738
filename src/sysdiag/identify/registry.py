"""One entry point for every estimator: ``fit(datas, cfg) -> Model``.

Structures map to their estimator modules, imported on demand so that a command only loads the
numerics it uses.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.preprocess import preprocess
from sysdiag.model.types import Model

ProgressFn = Callable[[int, int | None], None]


def fit(
    datas: IOData | list[IOData], cfg: IdentifyConfig, progress: ProgressFn | None = None
) -> tuple[Model, dict]:
    """Preprocess the records and estimate the configured structure.

    Parameters
    ----------
    datas : IOData or list of IOData
        One record, or several experiments of the same system (same channels and ``ts``).
    cfg : IdentifyConfig
        Structure, orders, estimator options, preprocessing, optional order grid.
    progress : callable, optional
        ``progress(done, total)`` for long estimations.

    Returns
    -------
    Model
        The estimate, with ``preprocessing`` recorded.
    dict
        Extras for the command: ``grid`` (order-selection table rows) and ``trajectory``
        (recursive estimation) when applicable.
    """
    records = datas if isinstance(datas, list) else [datas]
    _check_compatible(records)
    processed, steps = [], []
    for rec in records:
        out, step = preprocess(rec, cfg.preprocess)
        processed.append(out)
        steps.append(step)
    extras: dict = {}
    structure = cfg.structure
    if cfg.grid is not None:
        from sysdiag.identify.order import select_order

        model, rows = select_order(processed, cfg)
        extras["grid"] = rows
    elif structure == "arx":
        from sysdiag.identify.arx import fit_arx

        model = fit_arx(processed, cfg)
    elif structure == "iv":
        from sysdiag.identify.iv import fit_iv

        model = fit_iv(processed, cfg)
    elif structure in ("armax", "oe", "bj", "poly"):
        from sysdiag.identify.pem.estimator import fit_pem

        model = fit_pem(processed, cfg, progress=progress)
    elif structure in ("n4sid", "moesp"):
        from sysdiag.identify.subspace.estimators import fit_subspace

        model = fit_subspace(processed, cfg, progress=progress)
    elif structure == "rls":
        from sysdiag.identify.recursive.estimators import fit_recursive

        if len(processed) != 1:
            raise InputDataError(f"recursive estimation takes one record, got {len(processed)}")
        model, trajectory = fit_recursive(processed[0], cfg, progress=progress)
        extras["trajectory"] = trajectory
    else:  # pragma: no cover - the config schema restricts structure
        raise InputDataError(f"unknown structure {structure!r}")
    model.preprocessing = {"steps": steps[0] if len(steps) == 1 else steps}
    model.info.setdefault("n_records", len(records))
    model.info["data_sha256"] = [_array_digest(r) for r in records]
    return model, extras


def _check_compatible(records: list[IOData]) -> None:
    if not records:
        raise InputDataError("no dataset given")
    first = records[0]
    for k, rec in enumerate(records):
        if rec.u.shape[1] == 0:
            raise InputDataError(f"dataset {k + 1}: has no input channel to identify from")
        if rec.y.shape[1] == 0:
            raise InputDataError(f"dataset {k + 1}: has no output channel to identify")
        if rec.u.shape[1] != first.u.shape[1] or rec.y.shape[1] != first.y.shape[1]:
            raise InputDataError(f"dataset {k + 1}: channels differ from dataset 1's")
        if abs(rec.ts - first.ts) > 1e-12 * first.ts:
            raise InputDataError(
                f"dataset {k + 1}: sample time {rec.ts} differs from dataset 1's {first.ts}"
            )


def _array_digest(data: IOData) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(data.u).tobytes())
    h.update(np.ascontiguousarray(data.y).tobytes())
    return h.hexdigest()
