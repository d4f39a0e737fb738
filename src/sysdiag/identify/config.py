"""The ``identify:`` config section: structure, orders, delays, estimator and preprocessing."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from sysdiag.config.base import StrictModel

Order = Annotated[int, Field(ge=0)]
OrderOrList = Order | list[Order]
Range = tuple[Order, Order]

STRUCTURES = ("arx", "armax", "oe", "bj", "poly", "iv", "n4sid", "moesp", "rls", "auto")
#: Candidate families of the automatic mode (``identify.structure: auto``).
AUTO_CANDIDATES = ("arx", "oe", "armax", "bj", "moesp")
#: Keys that, given without a structure, keep the old default structure ARX (a command line
#: such as ``identify --na 4 --nb 4`` or ``--grid`` means an ARX model, not the automatic mode).
ARX_KEYS = ("na", "nb", "nc", "nd", "nf", "grid")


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
    nd: Range | None = None
    nf: Range | None = None
    nk: Range | None = None
    criterion: Literal["aic", "aicc", "bic", "fpe", "validation"] | None = None
    """None: ``aicc`` for ARX and IV, ``bic`` for the PEM structures (whose grids hold many
    nested models, where AICc over-fits one time in five)."""
    validation_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.3
    """Fraction of the record (its end) held out when ``criterion`` is ``validation``."""


class AutoConfig(StrictModel):
    """The automatic mode (``identify.structure: auto``): candidates, hold-out, time budget."""

    candidates: list[Literal[AUTO_CANDIDATES]] | None = None  # type: ignore[valid-type]
    """Families tried (None: all of ``AUTO_CANDIDATES``)."""
    holdout: Annotated[float, Field(gt=0, lt=1)] = 0.3
    """Fraction of a single record (its end) held out for the choice; with several records the
    last one is held out instead."""
    budget_s: Annotated[float, Field(gt=0)] = 30.0
    """Wall-clock seconds for the search (the refit of the winner on all the data comes after);
    candidates not started in time are listed as skipped."""
    tolerance: Annotated[float, Field(ge=0, lt=1)] = 0.02
    """The winner is the smallest candidate whose held-out RMS is within this fraction of the
    best one."""
    max_order: Annotated[int, Field(ge=1, le=20)] = 6
    """Largest order of the PEM and subspace candidates (ARX: twice this)."""


class IdentifyConfig(StrictModel):
    """Options of ``sysdiag identify``.

    Orders: ``na``, ``nc``, ``nd`` apply to every output; ``nb``, ``nf``, ``nk`` are one integer
    for all inputs or a list with one entry per input. ``order`` is the state dimension of a
    subspace model (None: chosen from the singular values).
    """

    structure: Literal[STRUCTURES] = "auto"  # type: ignore[valid-type]
    """``auto`` (the default when neither a structure nor an order is given): choose the
    structure and orders on held-out data, see :mod:`sysdiag.identify.auto`."""
    na: Order | None = None
    nb: OrderOrList | None = None
    nc: Order | None = None
    nd: Order | None = None
    nf: OrderOrList | None = None
    nk: OrderOrList | None = None
    order: Annotated[int, Field(ge=1)] | None = None
    block_rows: Annotated[int, Field(ge=1)] | None = None
    """Subspace block rows ``s`` (None: ``ceil(2 ln N)``, at least ``ceil(order / ny) + 1``;
    see :func:`sysdiag.identify.subspace.estimators.choose_block_rows`)."""
    stabilize: bool = False
    """Subspace models: reflect poles outside the unit circle to ``1 / conj(p)`` and refit
    ``B, D`` (recorded in ``info["stabilized"]``); without it such a model is kept with a
    warning."""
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
    auto: AutoConfig = AutoConfig()

    @model_validator(mode="before")
    @classmethod
    def _orders_mean_arx(cls, data: Any) -> Any:
        """Orders or a grid given without a structure keep meaning ARX (the old default)."""
        if isinstance(data, dict) and "structure" not in data:
            if any(data.get(k) is not None for k in ARX_KEYS):
                data = {**data, "structure": "arx"}
        return data
