"""Parameter-change tests: identify the baseline's structure on the new data and compare.

Both estimates are noisy, so the change ``delta = theta_new - theta_0`` is tested against the
sum of the two covariances, ``Sigma = P_0 + P_new`` (the estimates come from independent
records). Leaving ``P_0`` out would roughly double the statistic under the healthy hypothesis
when the records are of equal length.

* ``parameters``: the Wald statistic ``W = delta^T Sigma^-1 delta`` over the model's ``d``
  parameters, compared with ``d F(d, nu)``, ``nu = min(N_0, N_new) - d`` (the small-sample form
  of ``chi^2(d)``; the same for long records).
* ``physical``: the same in the physical parameters of the SDOF template,
  ``x = (log m, log k, log c)``, with ``Sigma = J_0 P_0 J_0^T + J_new P_new J_new^T`` by the
  delta method (``J = dx/dtheta``), three degrees of freedom.

The SDOF map is the exact ZOH one of :mod:`sysdiag.params.sdof` (poles give ``wn`` and ``zeta``;
``b0 = 1/m`` for an acceleration, the static gain ``1/k`` for a displacement, the first
Markov parameter for a velocity), written here on coefficient arrays so that the online
detector can evaluate it on a whole parameter trajectory at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from sysdiag.data import IOData, check_channels, format_ts_pair, same_ts
from sysdiag.diagnosis.types import DetectorResult
from sysdiag.errors import InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.delta import STD_STEP, model_with_parameters, numerical_jacobian
from sysdiag.model.poles import pole_modes
from sysdiag.model.types import Model

SDOF_QUANTITIES = ("displacement", "velocity", "acceleration")
#: Eigenvalues of a covariance below this fraction of the largest count as zero (pseudo-inverse).
RANK_RTOL = 1e-12
PHYSICAL_NAMES = ("m", "k", "c")
#: A record needs at least this many samples per model parameter (and ``MIN_RECORD_SAMPLES``).
MIN_SAMPLES_PER_PARAMETER = 10
MIN_RECORD_SAMPLES = 50


def check_baseline(model: Model, source: str = "baseline") -> None:
    """Refuse a baseline the parameter-change test cannot use (exit 2)."""
    if model.poly is None:
        raise InputDataError(
            f"{source}: is a state-space model; diagnose needs a polynomial baseline with a "
            "parameter covariance",
            hint="identify the baseline with arx, armax, oe or bj",
        )
    theta = model.parameter_vector()
    cov = model.covariance
    if cov is None or cov.shape != (theta.size, theta.size) or not np.all(np.isfinite(cov)):
        raise InputDataError(
            f"{source}: the baseline model has no parameter covariance",
            hint="re-identify it with sysdiag identify (which stores the covariance)",
        )
    nv = np.asarray(model.noise_variance, dtype=float)
    if nv.size == 0 or not np.all(np.diagonal(np.atleast_2d(nv)) > 0):
        raise InputDataError(f"{source}: the baseline has no positive noise variance")


def check_compatible(model: Model, data: IOData, icfg: IdentifyConfig, source: str) -> None:
    """Refuse a record whose channels or sample time (after the baseline's decimation, within
    :data:`sysdiag.data.TS_RTOL`) differ from the baseline's, or that is too short for the
    structure (exit 2)."""
    check_channels(
        (data.inputs, data.outputs), (model.inputs, model.outputs), source, "the baseline's"
    )
    decimate = icfg.preprocess.decimate
    if not same_ts(data.ts * decimate, model.ts):
        mine, theirs = format_ts_pair(data.ts * decimate, model.ts)
        after = f" after decimation by {decimate}" if decimate > 1 else ""
        raise InputDataError(
            f"{source}: sample time {mine} s{after} differs from the baseline's {theirs} s",
            hint="resample the record or identify a baseline at this rate",
        )
    d = model.parameter_vector().size
    need = max(MIN_RECORD_SAMPLES, MIN_SAMPLES_PER_PARAMETER * d)
    usable = data.n_samples // icfg.preprocess.decimate
    if usable < need:
        raise InputDataError(
            f"{source}: {usable} samples are too few for the baseline's {model.structure} "
            f"structure with {d} parameters (at least {need} needed)",
            hint="record for longer",
        )


def refit_config(model: Model, envelope: dict | None = None) -> IdentifyConfig:
    """The identify config that reproduces the baseline's estimate on new data.

    The resolved ``identify`` section stored in the baseline's envelope when there is one
    (estimator options, preprocessing), with the structure and orders of the model itself.
    """
    if model.poly is None:
        raise InputDataError("the baseline is a state-space model: diagnose needs a polynomial one")
    raw = ((envelope or {}).get("config") or {}).get("identify") or {}
    try:
        base = IdentifyConfig.model_validate(raw) if raw else IdentifyConfig()
    except ValueError:
        base = IdentifyConfig()
    o = model.poly[0].orders
    structure = model.structure
    if structure not in ("arx", "armax", "oe", "bj", "poly", "iv"):
        raise InputDataError(
            f"the baseline's structure '{structure}' cannot be identified again for the "
            "parameter test",
            hint="identify the baseline with arx, armax, oe, bj or poly",
        )

    def per_input(v):
        return v[0] if len(set(v)) == 1 else list(v)

    update = {
        "structure": structure,
        "na": o["na"] or None,
        "nb": per_input(o["nb"]),
        "nc": o["nc"] or None,
        "nd": o["nd"] or None,
        "nf": per_input(o["nf"]) if any(o["nf"]) else None,
        "nk": per_input(o["nk"]),
        "grid": None,
    }
    if structure == "oe":
        update.update(na=None, nc=None, nd=None)
    return base.model_copy(update=update)


def refit(data: IOData, icfg: IdentifyConfig) -> Model:
    """Identify ``icfg``'s structure on already preprocessed data."""
    from sysdiag.identify.preprocess import NO_PREPROCESSING
    from sysdiag.identify.registry import fit

    return fit(data, icfg.model_copy(update={"preprocess": NO_PREPROCESSING})).model


def n_samples(model: Model) -> int:
    """Samples the estimate used (from its fit summary)."""
    return int(model.fit.get("n_samples") or 0)


def _inverse(cov: np.ndarray) -> tuple[np.ndarray, int]:
    """Pseudo-inverse of a symmetric covariance and its numerical rank."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = w > RANK_RTOL * max(float(w.max(initial=0.0)), 0.0)
    inv = (v[:, keep] / w[keep]) @ v[:, keep].T
    return inv, int(keep.sum())


def wald(delta: np.ndarray, cov: np.ndarray, nu: int, alpha: float) -> tuple:
    """Wald statistic, its threshold ``d F_{1-alpha}(d, nu)``, p-value and rank ``d``."""
    inv, d = _inverse(cov)
    stat = float(delta @ inv @ delta)
    nu = max(int(nu), 1)
    thr = d * float(stats.f.ppf(1.0 - alpha, d, nu))
    return stat, thr, float(stats.f.sf(stat / max(d, 1), d, nu)), d


def parameter_test(m0: Model, m1: Model, alpha: float) -> DetectorResult:
    """Wald test of the change of all model parameters against ``P_0 + P_new``."""
    theta0, theta1 = m0.parameter_vector(), m1.parameter_vector()
    delta = theta1 - theta0
    cov = m0.covariance + m1.covariance
    nu = min(n_samples(m0), n_samples(m1)) - theta0.size
    stat, thr, p, d = wald(delta, cov, nu, alpha)
    z = delta / np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    details = {
        "names": m0.parameter_names(),
        "baseline": theta0.tolist(),
        "new": theta1.tolist(),
        "z": z.tolist(),
        "dof": d,
        "nu": int(nu),
    }
    return DetectorResult(
        "parameters", stat, thr, stat > thr, alpha, p,
        method=f"theory: {d} F({d}, {nu}), covariance P0 + Pnew", details=details,
    )  # fmt: skip


# --- the SDOF template ---------------------------------------------------------------------


def first_pair_poles(model: Model) -> np.ndarray:
    """Poles in ``z`` of the transfer function from input 1 to output 1 (the trailing zero
    coefficients of its denominator in ``q^-1``, poles at the origin, left out)."""
    _, den = model.transfer(0, 0)
    den = np.trim_zeros(np.asarray(den, dtype=float), "b")
    return np.roots(den) if den.size > 1 else np.zeros(0)


def sdof_applicable(model: Model, template: str) -> str | None:
    """The output quantity when the SDOF template applies, else None.

    ``template="sdof"`` insists (and raises when it cannot apply); ``"auto"`` applies it to a
    one-input, one-output model with a force input, a displacement, velocity or acceleration
    output and exactly one complex pole pair.
    """
    if template == "none":
        return None
    quantity = model.outputs[0].quantity if model.outputs else "other"
    ok = (
        model.poly is not None
        and model.n_inputs == 1
        and model.n_outputs == 1
        and quantity in SDOF_QUANTITIES
    )
    if ok:
        poles = first_pair_poles(model)
        ok = poles.size == 2 and abs(poles[0].imag) > 0
    if not ok and template == "sdof":
        raise InputDataError(
            "diagnose.template 'sdof' needs a one-input, one-output model from a force to a "
            "displacement, velocity or acceleration with one complex pole pair"
        )
    return quantity if ok else None


def sdof_arrays(num: np.ndarray, den: np.ndarray, ts: float, quantity: str) -> dict:
    """Exact ZOH SDOF parameters of second-order models given as coefficient arrays.

    Parameters
    ----------
    num : ndarray, shape (..., n + 1)
        Numerators in ``q^-1`` (delay included), same length as ``den``.
    den : ndarray, shape (..., 3)
        Monic second-order denominators ``1 + d1 q^-1 + d2 q^-2`` (padded with zeros).
    ts : float
        Sample time.
    quantity : str
        ``displacement``, ``velocity`` or ``acceleration``.

    Returns
    -------
    dict
        ``m``, ``k``, ``c``, ``fn_hz``, ``zeta`` arrays of the leading shape.
    """
    d1, d2 = den[..., 1], den[..., 2]
    with np.errstate(all="ignore"):
        root = np.sqrt((d1 * d1 - 4.0 * d2).astype(complex))
        pole = pole_modes((-d1 + root) / 2.0, ts)
        wn, zeta = pole.wn_rad_s, pole.zeta
        sigma, wd = -pole.s.real, np.abs(pole.s.imag)
        if quantity == "displacement":
            k = np.sum(den, axis=-1) / np.sum(num, axis=-1)
            m = k / wn**2
        elif quantity == "acceleration":
            m = 1.0 / num[..., 0]
            k = m * wn**2
        else:
            h1 = num[..., 1] - d1 * num[..., 0]
            m = np.exp(-sigma * ts) * np.sin(wd * ts) / (wd * h1)
            k = m * wn**2
        c = 2.0 * zeta * wn * m
    return {"m": m, "k": k, "c": c, "fn_hz": pole.fn_hz, "zeta": zeta}


def _qinv_pair(model: Model) -> tuple[np.ndarray, np.ndarray]:
    num, den = model.poly[0].transfer(0)
    n = max(len(num), len(den), 3)
    return np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den)))


@dataclass
class Physical:
    """SDOF parameters of a model with the covariance of their logarithms."""

    values: dict
    log_values: np.ndarray
    log_cov: np.ndarray
    jac: np.ndarray


def physical(model: Model, quantity: str) -> Physical:
    """``m, k, c, fn, zeta`` of a second-order model and the delta-method covariance of
    ``(log m, log k, log c, log fn, log zeta)``."""

    def values_of(mdl: Model) -> dict:
        num, den = _qinv_pair(mdl)
        return {k: float(v) for k, v in sdof_arrays(num, den, mdl.ts, quantity).items()}

    vals = values_of(model)
    order = (*PHYSICAL_NAMES, "fn_hz", "zeta")

    def logs(theta: np.ndarray) -> np.ndarray:
        v = values_of(model_with_parameters(model, theta))
        return np.log(np.abs([v[n] for n in order]))

    theta = model.parameter_vector()
    floor = STD_STEP * np.sqrt(np.clip(np.diag(model.covariance), 0.0, None))
    jac = numerical_jacobian(logs, theta, floor=floor)
    x = np.log(np.abs([vals[n] for n in order]))
    return Physical(vals, x, jac @ model.covariance @ jac.T, jac)


def physical_test(p0: Physical, p1: Physical, nu: int, alpha: float) -> DetectorResult:
    """Wald test of the change of ``(log m, log k, log c)`` against both covariances."""
    delta = p1.log_values[:3] - p0.log_values[:3]
    cov = p0.log_cov[:3, :3] + p1.log_cov[:3, :3]
    stat, thr, p, d = wald(delta, cov, nu, alpha)
    std = np.sqrt(np.clip(np.diag(p0.log_cov + p1.log_cov), 0.0, None))
    change = np.expm1(p1.log_values - p0.log_values)
    names = (*PHYSICAL_NAMES, "fn_hz", "zeta")
    details = {
        "baseline": {n: p0.values[n] for n in names},
        "new": {n: p1.values[n] for n in names},
        "change_percent": {n: 100.0 * float(c) for n, c in zip(names, change, strict=True)},
        "log_change_std": {n: float(s) for n, s in zip(names, std, strict=True)},
        "dof": d,
    }
    return DetectorResult(
        "physical", stat, thr, stat > thr, alpha, p,
        method=f"theory: {d} F({d}, {nu}) in (log m, log k, log c), delta method",
        details=details,
    )  # fmt: skip
