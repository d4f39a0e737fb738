"""The ``identify:`` config section: structure, orders, delays, estimator and preprocessing."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from sysdiag.config.base import StrictModel

Order = Annotated[int, Field(ge=0)]
OrderOrList = Order | list[Order]
Range = tuple[Order, Order]

STRUCTURES = (
    "arx",
    "armax",
    "oe",
    "bj",
    "poly",
    "iv",
    "n4sid",
    "moesp",
    "rls",
    "auto",
    "tf",
    "greybox",
)
#: Candidate families of the automatic mode (``identify.structure: auto``).
AUTO_CANDIDATES = ("arx", "oe", "armax", "bj", "moesp")
#: Keys that, given without a structure, keep the old default structure ARX (a command line
#: such as ``identify --na 4 --nb 4`` or ``--grid`` means an ARX model, not the automatic mode).
ARX_KEYS = ("na", "nb", "nc", "nd", "nf", "grid")


class PreprocessConfig(StrictModel):
    """Done to the data before estimation and recorded in the model."""

    remove_mean: bool = True
    """Remove the estimation data's means (pooled over several records) and store them in the
    model as its offsets, which simulation and prediction then apply (see
    :mod:`sysdiag.identify.preprocess`). False: a model of the absolute signals (zero offsets)."""
    detrend: bool = False
    """Remove each record's linear trend instead of the means (the model's offsets are the
    means; another record has its own trend removed)."""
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
    scheme: Literal["penalised", "holdout"] = "penalised"
    """How candidates are scored (see :mod:`sysdiag.identify.auto_score`): ``penalised``
    (fitted on all the data, free-run NRMSE times the BIC factor) or ``holdout`` (fitted on
    the rest, free-run NRMSE on the held-out part, the winner refitted)."""
    holdout: Annotated[float, Field(gt=0, lt=1)] = 0.3
    """``scheme: holdout``: fraction of a single record (its end) held out for the choice;
    with several records the last one is held out instead."""
    budget_s: Annotated[float, Field(gt=0)] = 30.0
    """Wall-clock seconds for the search (the refit of the winner on all the data comes after);
    candidates not started in time are listed as skipped."""
    tolerance: Annotated[float, Field(ge=0, lt=1)] = 0.05
    """The winner is the smallest candidate whose score is within this fraction of the best
    one (5 %: on the CD player arm, two ARX candidates 2.7 % apart in score were 1.8 times
    apart on the test half; benchmarks/README.md, "Real-data sweep")."""
    max_order: Annotated[int, Field(ge=1, le=20)] = 6
    """Largest order of the PEM and subspace candidates (ARX: twice this)."""


class FrfFitConfig(StrictModel):
    """Fitting a model to a frequency response (``identify frf.csv``), see
    :mod:`sysdiag.identify.frf_fit`."""

    fmin: Annotated[float, Field(ge=0)] | None = None
    """Lowest frequency used, Hz (None: the FRF's first)."""
    fmax: Annotated[float, Field(gt=0)] | None = None
    """Highest frequency used, Hz (None: the FRF's last)."""
    weighting: Literal["auto", "variance", "uniform", "relative"] = "auto"
    """Weights of the nonlinear least-squares step: ``variance`` (one over the FRF's variance,
    from its ``std_mag`` column or from coherence and averages), ``uniform`` (absolute
    error), ``relative`` (error relative to ``|H|``); ``auto``: ``variance`` when the FRF
    has one, else ``relative``."""
    sk_iterations: Annotated[int, Field(ge=1)] = 20
    """Sanathanan-Koerner iterations before the nonlinear step."""
    domain: Literal["auto", "sampled", "continuous"] = "auto"
    """A continuous model (``structure: tf`` or ``greybox``) is compared with the FRF as its
    ZOH/FOH discretisation (``sampled``: the FRF of sampled data or of a discrete model) or as
    ``G(j w)`` itself (``continuous``: an analyser's FRF); ``auto``: sampled when the FRF
    records a sample time."""


class GreyboxParameter(StrictModel):
    """One named physical parameter of a grey-box model."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")]
    value: float
    """Initial value (the value, when fixed)."""
    unit: str = ""
    min: float | None = None
    max: float | None = None
    fixed: bool = False


class GreyboxConfig(StrictModel):
    """The ``identify.model`` block: a continuous model written as expressions of named
    parameters (see :mod:`sysdiag.identify.greybox.model`). Give ``A, B, C`` (and
    optionally ``D``) as lists of rows of expressions, or ``num`` and ``den`` (descending
    powers of ``s``)."""

    parameters: list[GreyboxParameter] = Field(min_length=1)
    A: list[list[str | float]] | None = None
    B: list[list[str | float]] | None = None
    C: list[list[str | float]] | None = None
    D: list[list[str | float]] | None = None
    num: list[str | float] | None = None
    den: list[str | float] | None = None
    states: list[str] | None = None
    """Names of the states (documentation only)."""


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
    starts: Literal["auto", "single", "all"] = "auto"
    """PEM start points: ``single`` (the ``init`` one), ``all`` (ARX, IV, Steiglitz-McBride and
    subspace starts, the lowest loss kept), ``auto`` (all of them for output-error type
    structures of order 3 or more, where the default start can end in a local minimum; see
    :func:`sysdiag.identify.pem.estimator.fit_pem`)."""
    bootstrap: Annotated[int, Field(ge=0)] = 100
    """Subspace models: residual-bootstrap replicates of the parameter covariance (0: none);
    see :mod:`sysdiag.identify.subspace.covariance`."""
    bootstrap_seed: int = 0
    forgetting: Annotated[float, Field(gt=0, le=1)] = 1.0
    rls_method: Literal["rls", "kalman", "rpem"] = "rls"
    drift: Annotated[float, Field(ge=0)] = 0.0
    """Random-walk variance of the parameters (Kalman-filter form of RLS)."""
    np: Order | None = None
    """Continuous transfer function (``structure: tf``): number of poles."""
    nz: Order | None = None
    """Continuous transfer function: number of zeros (default 0)."""
    delay: bool = False
    """Continuous transfer function: estimate the input delay (seconds, any fraction of a
    sample; zero-order hold only)."""
    hold: Literal["zoh", "foh"] = "zoh"
    """Inter-sample behaviour of the input of a continuous model: held (zero-order hold) or
    linearly interpolated (first-order hold)."""
    srivc_iterations: Annotated[int, Field(ge=1)] = 30
    """Largest number of SRIVC iterations before the PEM refinement."""
    filter_cutoff: Annotated[float, Field(gt=0)] | None = None
    """SRIVC's initial state-variable filter ``(s + lambda)^n``, lambda in rad/s (None: from
    a discrete ARX model's poles)."""
    frf: FrfFitConfig = FrfFitConfig()
    model: GreyboxConfig | None = None
    """Grey-box model (``structure: greybox``)."""
    preprocess: PreprocessConfig = PreprocessConfig()
    grid: GridConfig | None = None
    auto: AutoConfig = AutoConfig()

    @model_validator(mode="before")
    @classmethod
    def _orders_mean_arx(cls, data: Any) -> Any:
        """Orders or a grid given without a structure keep meaning ARX (the old default)."""
        if isinstance(data, dict) and "structure" not in data:
            if data.get("np") is not None:  # poles of a continuous transfer function
                return {**data, "structure": "tf"}
            if any(data.get(k) is not None for k in ARX_KEYS):
                data = {**data, "structure": "arx"}
        return data
