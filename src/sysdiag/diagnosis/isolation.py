"""Isolation and sizing: map what changed to a named fault with its size and 95 % interval.

Signatures
----------
A fault class is a direction ``h`` in the space of the compared quantities, and the change is
``delta = s h + noise`` with ``noise ~ N(0, Sigma)`` (``Sigma`` both estimates' covariance).
For each class the generalised least-squares size is ``s = h^T W delta / h^T W h``
(``W = Sigma^-1``) with variance ``1 / h^T W h``, and the misfit
``r = delta^T W delta - s^2 h^T W h`` is ``chi^2(dim - 1)`` when the class is right. The class
with the smallest misfit is chosen; it is accepted when ``r`` is below the
``1 - isolation_alpha`` quantile, and its confidence is its relative likelihood
``exp(-r/2) / sum exp(-r_i/2)`` among the classes.

Sizing. A stiffness, mass or damping fault is sized by that parameter's own estimated change
and its delta-method interval (``exp(delta_i +- 1.96 sd_i) - 1``). The signature's GLS size
would borrow the far smaller uncertainty of the natural frequency (for a stiffness change
``delta log k = 2 delta log fn`` when ``m`` is held), which makes its interval as optimistic as
the OE covariance of the denominator (on the lightly damped nozzle about 15 % in variance, so
that GLS intervals covered the truth in 91 % of runs instead of 95 %) and wrong when the
signature holds only approximately; it is kept in the candidate table (``size_log``). A gain
has no parameter of its own and is sized by its GLS scale.

SDOF (``x = log m, log k, log c``):

* stiffness ``(0, 1, 0)``: ``k`` changes ``fn`` and the static gain;
* mass ``(1, 0, 0)``: ``m`` changes ``fn`` and the high-frequency gain;
* damping ``(0, 0, 1)``: ``c`` changes ``zeta`` only;
* sensor or actuator gain ``(1, 1, 1)``: a gain ``1 + g`` on the measured transfer function
  scales ``m, k, c`` by ``1 / (1 + g)`` with ``fn`` and ``zeta`` unchanged. One sensor on one
  input cannot tell a sensor gain from an actuator gain: they are reported as one class.

When no single class fits, pairs of the SDOF classes are tried (two faults at once).

Other models: a gain on input ``j`` scales the ``B_j`` coefficients of every output
(``h = theta`` on those entries, 0 elsewhere) and a gain on output ``i`` those of output
``i``; with one input and one output the two are the same class. Otherwise the modes
(complex pole pairs) of the two models are compared: a mode whose frequency or damping moved
significantly is a ``mode_shift``.

Bias and drift come from the residual mean test (the model unchanged): a sensor bias is sized
in percent of the RMS of the baseline model's simulated output, a drift in output units per
second.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats

from sysdiag.diagnosis.param_change import PHYSICAL_NAMES, Physical, _inverse, first_pair_poles
from sysdiag.diagnosis.types import DetectorResult, Fault
from sysdiag.model.delta import STD_STEP, Z95, model_with_parameters, numerical_jacobian
from sysdiag.model.poles import frequency_damping
from sysdiag.model.types import Model

SDOF_SIGNATURES = {
    "stiffness": np.array([0.0, 1.0, 0.0]),
    "mass": np.array([1.0, 0.0, 0.0]),
    "damping": np.array([0.0, 0.0, 1.0]),
    "sensor_or_actuator_gain": np.array([1.0, 1.0, 1.0]),
}
PHYSICAL_INDEX = {"mass": 0, "stiffness": 1, "damping": 2}
GAIN_NOTE = (
    "with one sensor on one input a sensor gain and an actuator gain change the measured "
    "transfer function alike: reported as one class"
)
COMPLEX_TOL = 1e-7


def fit_signature(delta: np.ndarray, winv: np.ndarray, h: np.ndarray) -> tuple[float, float, float]:
    """Size ``s``, its standard deviation and the misfit ``r`` of one signature ``h``
    (``h`` one column, or several for a combination: then ``s`` is a vector)."""
    h = np.atleast_2d(h.T).T if h.ndim == 1 else h
    a = h.T @ winv @ h
    b = h.T @ winv @ delta
    try:
        cov = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(a)
    s = cov @ b
    r = float(delta @ winv @ delta - s @ a @ s)
    return s, np.sqrt(np.clip(np.diag(cov), 0.0, None)), max(r, 0.0)


def _relative(s: float, sd: float, sign: float = 1.0) -> tuple[float, list[float]]:
    """Percent change ``expm1(sign s)`` and its 95 % interval from a log-scale size."""
    lo, hi = sorted((math.expm1(sign * (s - Z95 * sd)), math.expm1(sign * (s + Z95 * sd))))
    return 100.0 * math.expm1(sign * s), [100.0 * lo, 100.0 * hi]


def _confidences(misfits: dict[str, float]) -> dict[str, float]:
    best = min(misfits.values())
    w = {k: math.exp(-0.5 * (r - best)) for k, r in misfits.items()}
    total = sum(w.values())
    return {k: v / total for k, v in w.items()}


def _size(kind: str, fitted, delta: np.ndarray, cov: np.ndarray) -> tuple[float, float, float]:
    """Size of an isolated class: the changed parameter's own estimate and standard deviation
    (robust to a signature that holds only approximately); the signature's common scale for a
    gain, which has no parameter of its own."""
    s, sd, r = fitted
    if kind in PHYSICAL_INDEX:
        i = PHYSICAL_INDEX[kind]
        return float(delta[i]), float(math.sqrt(max(cov[i, i], 0.0))), r
    return float(s[0]), float(sd[0]), r


def _sdof_fault(kind, s, sd, detector, conf, since, misfit=None) -> Fault:
    sign = -1.0 if kind == "sensor_or_actuator_gain" else 1.0
    pct, ci = _relative(s, sd, sign)
    return Fault(
        kind, pct, ci, detector.name, detector.statistic, detector.threshold, conf,
        note=GAIN_NOTE if kind == "sensor_or_actuator_gain" else "", since=since,
        details={"misfit": misfit},
    )  # fmt: skip


def sdof_change(p0: Physical, p1: Physical, fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Change of ``(log m, log k, log c)`` and its covariance, for a change present in
    ``fraction`` of the record (first order: the record's estimate moves by ``fraction`` of it).
    """
    delta = (p1.log_values[:3] - p0.log_values[:3]) / fraction
    return delta, (p0.log_cov[:3, :3] + p1.log_cov[:3, :3]) / fraction**2


def isolate_sdof(
    delta: np.ndarray, cov: np.ndarray, detector: DetectorResult, alpha: float,
    since: float | None,
) -> tuple[list[Fault], dict]:  # fmt: skip
    """Faults explaining a change ``delta`` of ``(log m, log k, log c)`` with covariance ``cov``;
    the candidate table in ``info``."""
    winv, _ = _inverse(cov)
    fits = {k: fit_signature(delta, winv, h) for k, h in SDOF_SIGNATURES.items()}
    misfits = {k: f[2] for k, f in fits.items()}
    conf = _confidences(misfits)
    table = {
        k: {"size_log": float(f[0][0]), "std_log": float(f[1][0]), "misfit": f[2],
            "confidence": conf[k]}
        for k, f in fits.items()
    }  # fmt: skip
    best = min(misfits, key=misfits.get)
    limit1 = float(stats.chi2.ppf(1.0 - alpha, 2))
    info = {"candidates": table, "misfit_limit": limit1, "chosen": best}
    if misfits[best] <= limit1:
        s, sd, r = _size(best, fits[best], delta, cov)
        return [_sdof_fault(best, s, sd, detector, conf[best], since, r)], info
    limit2 = float(stats.chi2.ppf(1.0 - alpha, 1))
    pairs = {}
    for a, b in itertools.combinations(SDOF_SIGNATURES, 2):
        h = np.column_stack([SDOF_SIGNATURES[a], SDOF_SIGNATURES[b]])
        pairs[(a, b)] = fit_signature(delta, winv, h)
    pair = min(pairs, key=lambda k: pairs[k][2])
    s, sd, r = pairs[pair]
    info["pairs"] = {f"{a}+{b}": f[2] for (a, b), f in pairs.items()}
    if r <= limit2:
        info["chosen"] = "+".join(pair)
        sizes = [_size(k, (s[i : i + 1], sd[i : i + 1], r), delta, cov) for i, k in enumerate(pair)]
        faults = [
            _sdof_fault(k, sz[0], sz[1], detector, None, since, sz[2])
            for k, sz in zip(pair, sizes, strict=True)
        ]
        return faults, info
    info["chosen"] = "unexplained"
    std = np.sqrt(np.clip(np.diag(np.linalg.pinv(winv)), 0.0, None))
    changes = {n: _relative(delta[i], std[i]) for i, n in enumerate(PHYSICAL_NAMES)}
    fault = Fault(
        "unexplained", None, None, detector.name, detector.statistic, detector.threshold,
        note="the change of (m, k, c) fits no single fault signature or pair",
        since=since, details={"change_percent": changes},
    )  # fmt: skip
    return [fault], info


def gain_signatures(model: Model) -> dict[str, np.ndarray]:
    """Gain directions in the parameter vector: per input, per output, or one SISO class."""
    names = model.parameter_names()
    theta = model.parameter_vector()
    ny, nu = model.n_outputs, model.n_inputs

    def mask(keep) -> np.ndarray:
        return np.where([keep(n) for n in names], theta, 0.0)

    def is_b(n: str) -> bool:
        return n.split(".")[-1].startswith("b")

    if ny == 1 and nu == 1:
        return {"sensor_or_actuator_gain": mask(is_b)}
    out = {}
    for j in range(nu):
        prefix = f"b{j + 1}_"
        out[f"actuator_gain:{j}"] = mask(lambda n, p=prefix: n.split(".")[-1].startswith(p))
    for i in range(ny):
        pre = f"y{i + 1}." if ny > 1 else ""
        out[f"sensor_gain:{i}"] = mask(lambda n, pre=pre: is_b(n) and n.startswith(pre))
    return out


def modes(model: Model) -> list[tuple[float, float]]:
    """``(fn_hz, zeta)`` of every complex pole pair of output 1 / input 1, by frequency."""
    poles = first_pair_poles(model)
    upper = poles[(poles.imag > COMPLEX_TOL) & (np.abs(poles) > 0)]
    found = (frequency_damping(p, model.ts) for p in upper)
    return sorted((float(wn / (2 * np.pi)), float(zeta)) for _, wn, zeta in found)


def _mode_vector(model: Model, n: int) -> np.ndarray:
    ms = modes(model)
    if len(ms) != n:
        return np.full(2 * n, np.nan)
    return np.array([v for fn, z in ms for v in (math.log(fn), z)])


def mode_changes(m0: Model, m1: Model, alpha: float) -> list[dict]:
    """Each baseline mode's change of log frequency and damping ratio, with a 2-dof test."""
    n = len(modes(m0))
    if n == 0 or len(modes(m1)) != n:
        return []
    out = []
    vecs, covs = [], []
    for mdl in (m0, m1):
        theta = mdl.parameter_vector()
        floor = STD_STEP * np.sqrt(np.clip(np.diag(mdl.covariance), 0.0, None))
        jac = numerical_jacobian(
            lambda t, mdl=mdl: _mode_vector(model_with_parameters(mdl, t), n), theta, floor=floor
        )
        vecs.append(_mode_vector(mdl, n))
        covs.append(jac @ mdl.covariance @ jac.T)
    delta, cov = vecs[1] - vecs[0], covs[0] + covs[1]
    limit = float(stats.chi2.ppf(1.0 - alpha / n, 2))
    for i in range(n):
        sl = slice(2 * i, 2 * i + 2)
        inv, _ = _inverse(cov[sl, sl])
        stat = float(delta[sl] @ inv @ delta[sl]) if np.all(np.isfinite(delta[sl])) else math.nan
        sd = np.sqrt(np.clip(np.diag(cov[sl, sl]), 0.0, None))
        pct, ci = _relative(delta[2 * i], sd[0])
        out.append({
            "fn_hz": math.exp(vecs[0][2 * i]), "fn_hz_new": math.exp(vecs[1][2 * i]),
            "fn_change_percent": pct, "fn_ci95": ci,
            "zeta": vecs[0][2 * i + 1], "zeta_new": vecs[1][2 * i + 1],
            "statistic": stat, "threshold": limit, "shifted": bool(stat > limit),
        })  # fmt: skip
    return out


def isolate_general(
    m0: Model, m1: Model, detector: DetectorResult, alpha: float, since: float | None,
    fraction: float = 1.0,
) -> tuple[list[Fault], dict]:  # fmt: skip
    """Faults explaining a model-parameter change of a model without a physical template
    (``fraction`` as in :func:`sdof_change`)."""
    delta = (m1.parameter_vector() - m0.parameter_vector()) / fraction
    winv, rank = _inverse((m0.covariance + m1.covariance) / fraction**2)
    sigs = gain_signatures(m0)
    fits = {k: fit_signature(delta, winv, h) for k, h in sigs.items()}
    misfits = {k: f[2] for k, f in fits.items()}
    limit = float(stats.chi2.ppf(1.0 - alpha, max(rank - 1, 1)))
    best = min(misfits, key=misfits.get)
    info = {"candidates": {k: {"size": float(f[0][0]), "std": float(f[1][0]), "misfit": f[2]}
                           for k, f in fits.items()}, "misfit_limit": limit}  # fmt: skip
    shifts = mode_changes(m0, m1, alpha)
    info["modes"] = shifts
    if misfits[best] <= limit:
        s, sd, r = fits[best]
        pct, ci = _relative(math.log1p(s[0]), sd[0] / (1 + s[0]))
        kind, _, ch = best.partition(":")
        note = GAIN_NOTE if kind == "sensor_or_actuator_gain" else f"channel {int(ch) + 1}"
        fault = Fault(
            kind, pct, ci, detector.name, detector.statistic, detector.threshold,
            _confidences(misfits)[best], note=note, since=since, details={"misfit": r},
        )  # fmt: skip
        return [fault], info
    faults = [
        Fault(
            "mode_shift", m["fn_change_percent"], m["fn_ci95"], detector.name,
            detector.statistic, detector.threshold, value=m["fn_hz_new"], unit="Hz",
            note=f"mode at {m['fn_hz']:.4g} Hz, damping ratio {m['zeta']:.3g} -> "
            f"{m['zeta_new']:.3g}", since=since,
        )
        for m in shifts
        if m["shifted"]
    ]  # fmt: skip
    if not faults:
        faults = [Fault(
            "unexplained", None, None, detector.name, detector.statistic, detector.threshold,
            note="the parameters changed, but neither a gain nor a mode shift explains it",
            since=since,
        )]  # fmt: skip
    return faults, info


def bias_faults(trend: dict, rms: np.ndarray, detector: DetectorResult, alpha: float,
                unit: str, since: float | None) -> list[Fault]:  # fmt: skip
    """Sensor bias or drift from the residual trend fit of the model that fits the data."""
    z = float(stats.norm.ppf(1.0 - alpha / 2.0))
    out = []
    for i in range(len(rms)):
        if abs(trend["t_slope"][i]) > z:
            v, sd = float(trend["slope"][i]), float(trend["slope_std"][i])
            out.append(Fault(
                "sensor_drift", None, None, detector.name, detector.statistic,
                detector.threshold, value=v, value_ci95=[v - Z95 * sd, v + Z95 * sd],
                unit=f"{unit}/s" if unit else "per s", since=since, details={"output": i},
            ))  # fmt: skip
        elif abs(trend["t_mean"][i]) > z:
            v, sd = float(trend["mean"][i]), float(trend["mean_std"][i])
            pct = 100.0 * v / rms[i]
            ci = [100.0 * (v - Z95 * sd) / rms[i], 100.0 * (v + Z95 * sd) / rms[i]]
            out.append(Fault(
                "sensor_bias", pct, ci, detector.name, detector.statistic, detector.threshold,
                value=v, value_ci95=[v - Z95 * sd, v + Z95 * sd], unit=unit, since=since,
                note="percent of the RMS of the model's noise-free output",
                details={"output": i},
            ))  # fmt: skip
    return out
