"""Recursive (sample-by-sample) estimation: RLS, its Kalman-filter form, and recursive OE/PEM.

``fit_recursive`` runs one of three recursions, chosen by ``IdentifyConfig.rls_method``:

``"rls"``
    Recursive least squares on the ARX (equation-error) regressor
    ``phi(t) = [-y(t-1) .. -y(t-na), u_j(t-nk_j) .. u_j(t-nk_j-nb_j+1)]`` with exponential
    forgetting ``lambda = forgetting``::

        eps = y(t) - phi^T theta,  theta += P phi eps / (lambda + phi^T P phi),
        P = (P - P phi phi^T P / (lambda + phi^T P phi)) / lambda

    With ``lambda = 1`` the estimate after ``t`` samples is exactly the regularised batch least
    squares ``argmin sum (y - phi^T theta)^2 + (theta - theta0)^T P0^-1 (theta - theta0)``.
    Unbiased only for equation-error noise: white output noise biases it like batch ARX.
``"kalman"``
    The Kalman filter for the parameters as a random walk ``theta(t+1) = theta(t) + w(t)``,
    ``Cov(w) = drift * I`` (``drift`` in squared parameter units per sample, every parameter
    alike), and ``y(t) = phi^T theta + e(t)``, ``Var(e) = R``: ``R`` is ``noise_variance`` when
    given, else the running estimate. ``P`` is kept relative to ``R`` (as in RLS) and gets
    ``drift / R`` added on its diagonal each sample; ``forgetting < 1`` is applied as well.
``"rpem"``
    Recursive prediction-error method for the output-error model
    ``y(t) = sum_j B_j(q) / F_j(q) u_j(t - nk_j) + e(t)`` (Ljung & Soderstrom's recursive OE),
    forgetting ``lambda``, with a stability projection: an update that would put a root of some
    ``F_j`` on or outside the unit circle is skipped. Unbiased under white output noise, where
    RLS on the ARX regressor is not. Two forms (``oe_form``):

    ``"prefiltered"`` (default for one input)
        The pseudo-linear (Steiglitz-McBride) form: the prediction error is the equation error
        prefiltered by the contracted current denominator ``C(q) = F(q / rho)``,
        ``eps = (F y - B u) / C``, which is the model's simulation error ``y - B/F u`` for
        ``C = F``; the regressor ``[u/C (lags), -y/C (lags)]`` is its gradient for a given
        ``C``, and the recursion is RLS on it with ``C`` following the estimate. The contraction
        ``rho`` (``contraction``, default ``DEFAULT_CONTRACTION``) makes the prefilter forget
        its state in a few dozen samples instead of the plant's own decay time, so that after a
        change of the plant the estimate settles on the forgetting window's time scale; its
        bias (the prefilter is not exactly ``F``) is below 0.01 % of the natural frequency on
        the nozzle at 40 dB SNR.
    ``"gradient"`` (used for several inputs)
        The textbook RPEM: the regressor holds the model's own simulated output, the gradient
        is that regressor filtered by ``1/F_j`` with the current ``F_j``, and after each
        accepted small step the simulated outputs the recursion still uses are corrected to
        first order (``w(t-k) += psi(t-k)^T delta``). Without that correction the recursion is
        unstable at ``lambda = 0.995`` on lightly damped, finely sampled plants such as the
        nozzle; with it, it is stable, but a plant change leaves a model-state error that
        decays only with the plant's own time constant (0.8 s for the nozzle), so the
        prefiltered form tracks faster.

All three start from rest (samples before the record are zero), from ``theta0`` (zero unless
given) and ``P0 = p0 * I``. With ``normalize`` (the default) the recursion runs on the input
and output divided by their RMS over the record, so that ``p0`` and the numerics do not depend
on the physical units; the results are converted back (``b`` scaled by ``rms(y)/rms(u_j)``,
``a`` and ``f`` unchanged, ``drift`` and ``theta0`` converted the same way). The noise variance
is the forgetting-weighted mean of ``lambda eps^2 / (lambda + phi^T P phi)``, ``eps`` the a
priori prediction error (the gradient ``psi`` in place of ``phi`` for ``rpem``), and
``theta_std`` is ``sqrt(diag(P) * sigma^2)`` at every sample.

Several outputs are estimated independently (sysdiag's polynomial models do not couple
outputs); their parameters are concatenated in the model's order.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import information_criteria, nrmse_fit
from sysdiag.identify.recursive.kernels import kernels, numba_available
from sysdiag.identify.recursive.output import run_output
from sysdiag.identify.recursive.trajectory import RecursiveTrajectory, modal_trajectory
from sysdiag.model.types import Model

__all__ = [
    "DEFAULT_CONTRACTION",
    "DEFAULT_P0",
    "OE_FORMS",
    "RecursiveTrajectory",
    "fit_recursive",
    "modal_trajectory",
]

#: Default initial covariance ``P0 = DEFAULT_P0 * I`` (normalised parameters).
DEFAULT_P0 = 1e4
#: Default contraction ``rho`` of the prefiltered rpem form, ``C(q) = F(q / rho)``.
DEFAULT_CONTRACTION = 0.98
OE_FORMS = ("prefiltered", "gradient")
#: Samples processed between two progress reports.
CHUNK = 1 << 16
#: Default delay when ``nk`` is not configured.
DEFAULT_NK = 1

ProgressFn = Callable[[int, int | None], None]


def fit_recursive(
    data: IOData,
    cfg: IdentifyConfig,
    progress: ProgressFn | None = None,
    *,
    theta0: np.ndarray | None = None,
    p0: float = DEFAULT_P0,
    noise_variance: float | list[float] | None = None,
    normalize: bool = True,
    oe_form: str | None = None,
    contraction: float = DEFAULT_CONTRACTION,
    jit: bool | None = None,
) -> tuple[Model, RecursiveTrajectory]:
    """Recursive estimate of a polynomial model, with its trajectory over the record.

    Parameters
    ----------
    data : IOData
        One record (already preprocessed).
    cfg : IdentifyConfig
        ``rls_method``, ``forgetting`` (lambda), ``drift`` (kalman) and the orders: ``na``,
        ``nb``, ``nk`` for ``rls`` and ``kalman`` (ARX regressor), ``nb``, ``nf``, ``nk`` for
        ``rpem`` (output error). ``nk`` defaults to ``DEFAULT_NK``; ``nb``, ``nk``, ``nf``
        take one integer or one per input. ``nc``/``nd`` are not supported.
    progress : callable, optional
        ``progress(done, total)`` in samples (summed over outputs).
    theta0 : array_like, optional
        Initial parameters in the model's order (all outputs concatenated); zero by default.
    p0 : float, optional
        Initial covariance ``P0 = p0 * I`` (normalised parameters when ``normalize``).
    noise_variance : float or list of float, optional
        Known noise variance ``R`` per output (kalman); estimated when not given.
    normalize : bool, optional
        Run on RMS-normalised signals (see the module notes).
    oe_form : {"prefiltered", "gradient"}, optional
        Form of the rpem recursion (see the module notes); default ``"prefiltered"`` for one
        input, ``"gradient"`` for several (the prefiltered form needs one input).
    contraction : float, optional
        ``rho`` in ``(0, 1]`` of the prefiltered form.
    jit : bool, optional
        Use the numba-compiled loop; default: when numba is importable.

    Returns
    -------
    Model
        Structure ``"rls"``, from the final estimate, covariance ``P_final * sigma^2``,
        ``noise_variance`` the final estimate, ``fit`` the criteria of the recursive a priori
        prediction errors, ``info`` with the method, settings and rejected updates (rpem).
    RecursiveTrajectory
        The estimate after every sample.

    Raises
    ------
    ConfigError
        Missing or unsupported orders, or ``theta0`` / ``noise_variance`` of the wrong size.
    EstimationError
        No sample to estimate from, a zero input or output, or non-finite estimates.
    """
    method = cfg.rls_method
    nu, ny, n = data.u.shape[1], data.y.shape[1], data.n_samples
    orders = _orders(cfg, nu)
    if n == 0:
        raise EstimationError("recursive estimation: the record has no samples")
    if not (np.all(np.isfinite(data.u)) and np.all(np.isfinite(data.y))):
        raise EstimationError("recursive estimation: the record contains NaN or infinite values")
    d = orders["na"] + sum(orders["nb"]) + sum(orders["nf"])
    th0 = np.zeros(d * ny) if theta0 is None else np.asarray(theta0, dtype=float).ravel()
    if th0.size != d * ny:
        raise ConfigError(f"theta0 has {th0.size} values, the model has {d * ny} parameters")
    r_given = _per_output(noise_variance, ny)
    form = _oe_form(oe_form, contraction, nu) if method == "rpem" else None
    if method == "rpem":
        _check_stable_start(th0, orders, ny)
    if not (p0 > 0 and np.isfinite(p0)):
        raise ConfigError(f"p0 must be positive and finite, got {p0}")
    use_jit = numba_available() if jit is None else bool(jit)
    if use_jit and not numba_available():
        raise ConfigError("jit=True needs numba, which is not installed")
    kern = kernels(use_jit)
    report = None
    if progress is not None:

        def report(done: int, _ny=ny, _n=n) -> None:
            progress(done, _n * _ny)

    blocks, parts = [], []
    for i in range(ny):
        res = run_output(
            data.u,
            data.y[:, i],
            orders,
            method,
            cfg.forgetting,
            cfg.drift,
            th0[i * d : (i + 1) * d],
            p0,
            r_given[i],
            normalize,
            kern,
            CHUNK,
            report,
            i * n,
            form,
            contraction,
        )
        blocks.append(res.pop("block"))
        parts.append(res)
    settings = {"p0": p0, "normalize": normalize, "jit": use_jit}
    if method == "rpem":
        settings["oe_form"] = form
        if form == "prefiltered":
            settings["contraction"] = contraction
    return _assemble(data, cfg, orders, blocks, parts, settings)


def _assemble(data, cfg, orders, blocks, parts, settings):
    ny = len(blocks)
    names = [nm for i, b in enumerate(blocks) for nm in b.parameter_names(i, ny)]
    d = len(names) // ny
    cov = np.zeros((d * ny, d * ny))
    for i, r in enumerate(parts):
        cov[i * d : (i + 1) * d, i * d : (i + 1) * d] = r["cov"]
    eps = np.column_stack([r["eps"] for r in parts])
    fit = information_criteria(eps, d * ny)
    fit["fit_percent"] = nrmse_fit(data.y, data.y - eps).tolist()
    fit["residuals"] = "recursive a priori prediction errors"
    info = {
        "method": cfg.rls_method,
        "forgetting": cfg.forgetting,
        "drift": cfg.drift,
        **settings,
        "scales": [r["scales"] for r in parts],
        "rejected_updates": [r["rejected"] for r in parts],
    }
    model = Model(
        structure="rls",
        ts=data.ts,
        inputs=list(data.inputs),
        outputs=list(data.outputs),
        poly=blocks,
        noise_variance=np.array([r["sigma2"][-1] for r in parts]),
        covariance=cov,
        fit=fit,
        info=info,
    )
    traj = RecursiveTrajectory(
        time=data.time,
        theta=_columns([r["theta"] for r in parts]),
        theta_std=_columns([r["std"] for r in parts]),
        names=names,
        noise_variance=_columns([r["sigma2"][:, None] for r in parts]),
        prediction_error=eps,
        ts=data.ts,
        method=cfg.rls_method,
        orders=[dict(orders) for _ in range(ny)],
    )
    return model, traj


def _columns(blocks: list[np.ndarray]) -> np.ndarray:
    """Side by side, without a copy for a single block."""
    return blocks[0] if len(blocks) == 1 else np.hstack(blocks)


def _oe_form(oe_form: str | None, contraction: float, nu: int) -> str:
    form = oe_form or ("prefiltered" if nu == 1 else "gradient")
    if form not in OE_FORMS:
        raise ConfigError(f"oe_form must be one of {OE_FORMS}, got {form!r}")
    if form == "prefiltered" and nu != 1:
        raise ConfigError(
            f"the prefiltered rpem form takes one input, the data has {nu}",
            hint="use oe_form='gradient'",
        )
    if not 0.0 < contraction <= 1.0:
        raise ConfigError(f"contraction must be in (0, 1], got {contraction}")
    return form


def _check_stable_start(theta0: np.ndarray, orders: dict, ny: int) -> None:
    d = sum(orders["nb"]) + sum(orders["nf"])
    for i in range(ny):
        off = i * d + sum(orders["nb"])
        for nf in orders["nf"]:
            f = np.concatenate([[1.0], theta0[off : off + nf]])
            if nf and np.max(np.abs(np.roots(f))) >= 1.0:
                raise ConfigError("theta0: the initial F has a root on or outside the unit circle")
            off += nf


def _orders(cfg: IdentifyConfig, nu: int) -> dict:
    """Orders for the method: ``na`` (int), ``nb``, ``nf``, ``nk`` (lists over inputs)."""
    if cfg.nc or cfg.nd:
        raise ConfigError(
            "recursive estimation does not support nc or nd",
            hint="use structure armax/bj for a noise model",
        )
    nb = _per_input(cfg.nb, nu, "nb", None)
    nk = _per_input(cfg.nk, nu, "nk", DEFAULT_NK)
    if cfg.rls_method == "rpem":
        if cfg.na:
            raise ConfigError(
                "rls_method 'rpem' estimates an output-error model B/F: na must be 0",
                hint="give the denominator order as nf",
            )
        nf = _per_input(cfg.nf, nu, "nf", None)
        if nb is None or nf is None:
            raise ConfigError("rls_method 'rpem' needs nb and nf", hint="e.g. nb: 2, nf: 2")
        if any(b == 0 for b in nb):
            raise ConfigError("rls_method 'rpem' needs nb >= 1 for every input")
        return {"na": 0, "nb": nb, "nf": nf, "nk": nk}
    if cfg.nf:
        raise ConfigError(
            f"rls_method {cfg.rls_method!r} uses the ARX regressor: nf must be 0",
            hint="use rls_method 'rpem' for an output-error model",
        )
    if cfg.na is None or nb is None:
        raise ConfigError(
            f"rls_method {cfg.rls_method!r} needs na and nb", hint="e.g. na: 2, nb: 2, nk: 1"
        )
    if cfg.na + sum(nb) == 0:
        raise ConfigError("recursive estimation: the model has no parameter (na = nb = 0)")
    return {"na": int(cfg.na), "nb": nb, "nf": [0] * nu, "nk": nk}


def _per_input(value, nu: int, name: str, default):
    if value is None:
        return None if default is None else [default] * nu
    vals = [int(v) for v in value] if isinstance(value, list) else [int(value)] * nu
    if len(vals) != nu:
        raise ConfigError(f"{name} has {len(vals)} entries but the data has {nu} inputs")
    return vals


def _per_output(value, ny: int) -> list[float | None]:
    if value is None:
        return [None] * ny
    vals = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if vals.size == 1:
        vals = np.repeat(vals, ny)
    if vals.size != ny or not np.all(vals > 0):
        raise ConfigError(f"noise_variance needs {ny} positive value(s), got {value!r}")
    return [float(v) for v in vals]
