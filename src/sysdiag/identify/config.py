"""The ``identify:`` config section: structure, orders, delays, estimator and preprocessing."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel

Order = Annotated[int, Field(ge=0)]
OrderOrList = Order | list[Order]
Range = tuple[Order, Order]

STRUCTURES = ("arx", "armax", "oe", "bj", "poly", "iv", "n4sid", "moesp", "rls")


class PreprocessConfig(StrictModel):
    """Done to the data before estimation and recorded in the model."""

    remove_mean: bool = False
    detrend: bool = False
    prefilter: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(gt=0)]] | None = None
    """Band-pass (low, high) in Hz applied to input and output alike (low 0 = low-pass)."""
    decimate: Annotated[int, Field(ge=1)] = 1


class GridConfig(StrictModel):
    """Order/delay search: inclusive ``[min, max]`` ranges and the selection criterion."""

    na: Range | None = None
    nb: Range | None = None
    nc: Range | None = None
    nk: Range | None = None
    criterion: Literal["aic", "aicc", "bic", "fpe", "validation"] = "aicc"
    validation_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.3
    """Fraction of the record (its end) held out when ``criterion`` is ``validation``."""


class IdentifyConfig(StrictModel):
    """Options of ``sysdiag identify``.

    Orders: ``na``, ``nc``, ``nd`` apply to every output; ``nb``, ``nf``, ``nk`` are one integer
    for all inputs or a list with one entry per input. ``order`` is the state dimension of a
    subspace model (None: chosen from the singular values).
    """

    structure: Literal[STRUCTURES] = "arx"  # type: ignore[valid-type]
    na: Order | None = None
    nb: OrderOrList | None = None
    nc: Order | None = None
    nd: Order | None = None
    nf: OrderOrList | None = None
    nk: OrderOrList | None = None
    order: Annotated[int, Field(ge=1)] | None = None
    block_rows: Annotated[int, Field(ge=1)] | None = None
    ridge: Annotated[float, Field(ge=0)] = 0.0
    max_iter: Annotated[int, Field(ge=1)] = 100
    tol: Annotated[float, Field(gt=0)] = 1e-8
    allow_unconverged: bool = False
    """Write (exit 0, with a warning) a PEM estimate that stopped without converging
    (``max_iter`` reached or the search stalled); by default that is an estimation failure."""
    init: Literal["auto", "iv", "smb", "arx"] = "auto"
    forgetting: Annotated[float, Field(gt=0, le=1)] = 1.0
    rls_method: Literal["rls", "kalman", "rpem"] = "rls"
    drift: Annotated[float, Field(ge=0)] = 0.0
    """Random-walk variance of the parameters (Kalman-filter form of RLS)."""
    preprocess: PreprocessConfig = PreprocessConfig()
    grid: GridConfig | None = None
