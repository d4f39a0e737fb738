"""The ``identify.model`` block: a grey-box model and its estimation by PEM.

The block names the physical parameters (unit, initial value, bounds, fixed flag) and writes
the continuous model as expressions of them (:mod:`sysdiag.model.expr`, parsed by
:class:`sysdiag.model.greybox.GreyboxModel`), either as
state-space matrices ``x' = A x + B u``, ``y = C x + D u`` or as a transfer function ``num(s) /
den(s)`` (descending powers). For example, a gimbal turned by a torque servo::

    identify:
      structure: greybox
      model:
        parameters:
          - {name: J, unit: kg m^2, value: 0.03, min: 0}
          - {name: k, unit: N m/rad, value: 3, min: 0}
          ...
        A: [[0, 1, 0], [-k/J, -c/J, 1/J], [0, 0, -1/tau]]
        B: [[0], [0], [Km/tau]]
        C: [[1, 0, 0], [0, 0, 1]]

Estimation (:func:`fit_greybox`) is output-error PEM on the free parameters: the exact ZOH or
FOH discretisation of the model simulated from rest, the errors of each output divided by its
noise standard deviation (estimated from a first pass), minimised by Levenberg-Marquardt
(trust-region reflective within bounds). The covariance is ``(J^T J)^-1`` of the weighted
errors and each parameter is reported with ``value +/- 1.96 std`` (``info["parameters"]``).
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, signal

from sysdiag.data import IOData
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.continuous import discretize_ss
from sysdiag.model.greybox import GreyboxModel
from sysdiag.model.types import Model

#: Quantile of the reported intervals.
Z95 = 1.959963984540054
#: Tolerances of the PEM search.
PEM_TOL = 1e-12


# --- estimation from time data ---------------------------------------------------------------


def simulate_greybox(gb: GreyboxModel, theta, u: np.ndarray, ts: float, hold: str) -> np.ndarray:
    """Output ``(N, ny)`` of the discretised grey box from rest for the input ``(N, nu)``."""
    if gb.is_state_space:
        a, b, c, d = gb.matrices(theta)
        ad, bd, cd, dd = discretize_ss(a, b, c, d, ts, hold)
        from sysdiag.model.statespace import simulate_discrete_ss

        return simulate_discrete_ss(ad, bd, cd, dd, u)[0]
    cm = gb.continuous(theta, hold)
    block = cm.discretize(ts, theta)[0]
    num, den = block.transfer(0)
    return signal.lfilter(num, den, u[:, 0])[:, None]


def fit_greybox(records: list[IOData], cfg: IdentifyConfig, progress=None) -> Model:
    """Estimate the free parameters of ``cfg.model`` from time records (module docstring).

    Raises
    ------
    InputDataError
        No model block, or its channel counts differ from the records'.
    EstimationError
        The search failed.
    """
    if cfg.model is None:
        raise InputDataError("structure greybox needs an identify.model block")
    gb = GreyboxModel.from_config(cfg.model)
    for k, r in enumerate(records):
        if r.u.shape[1] != gb.n_inputs or r.y.shape[1] != gb.n_outputs:
            raise InputDataError(
                f"dataset {k + 1}: has {r.u.shape[1]} input(s) and {r.y.shape[1]} output(s), "
                f"the grey-box model {gb.n_inputs} and {gb.n_outputs}"
            )
    ts = float(records[0].ts)
    theta0 = gb.initial()
    lo, hi = gb.bounds()
    bounded = bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
    scale_y = np.std(np.vstack([r.y for r in records]), axis=0)
    scale_y = np.where(scale_y > 0, scale_y, 1.0)

    def errors(theta):
        with np.errstate(all="ignore"):
            try:
                es = [r.y - simulate_greybox(gb, theta, r.u, ts, cfg.hold) for r in records]
            except (InputDataError, np.linalg.LinAlgError, ValueError):
                return None
        return np.vstack(es)

    def resid_for(weights):
        def resid(theta):
            e = errors(theta)
            if e is None:
                return np.full(sum(r.y.size for r in records), 1e150)
            out = (e / weights).ravel(order="F")
            return np.where(np.isfinite(out), out, 1e150)

        return resid

    sol, theta = None, theta0
    weights = scale_y
    total = 2
    for rep in range(total):  # weights from the data, then from the first pass's errors
        try:
            sol = optimize.least_squares(
                resid_for(weights),
                theta,
                jac="3-point",
                method="trf" if bounded else "lm",
                bounds=(lo, hi) if bounded else (-np.inf, np.inf),
                x_scale=np.maximum(np.abs(theta0), 1e-12),
                ftol=PEM_TOL,
                xtol=PEM_TOL,
                gtol=PEM_TOL,
                max_nfev=max(cfg.max_iter, 1) * (theta.size + 1) * 2,
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise EstimationError(f"grey-box PEM failed ({exc})") from exc
        theta = sol.x
        e = errors(theta)
        if e is None:
            raise EstimationError("grey-box PEM ended at parameters the model cannot evaluate")
        n = e.shape[0]
        weights = np.sqrt(np.sum(e * e, axis=0) / max(n - theta.size / e.shape[1], 1))
        weights = np.where(weights > 0, weights, 1.0)
        if progress is not None:
            progress(rep + 1, total)
    jac = sol.jac
    resid = resid_for(weights)(theta)
    chi2_dof = float(resid @ resid / max(resid.size - theta.size, 1))
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    s_inv = np.where(s > s[0] * 1e-13, 1.0 / s, 0.0)
    cov = chi2_dof * (vt.T * s_inv**2) @ vt
    cm = gb.continuous(theta, cfg.hold, cov)
    std = cm.standard_errors()
    table = []
    for k, name in enumerate(gb.names):
        entry = {"name": name, "unit": gb.units[k], "fixed": bool(gb.fixed[k])}
        if gb.fixed[k]:
            entry.update(value=float(gb.values[k]), std=0.0)
        else:
            j = gb.free_names.index(name)
            entry.update(
                value=float(theta[j]),
                std=float(std[j]),
                low95=float(theta[j] - Z95 * std[j]),
                high95=float(theta[j] + Z95 * std[j]),
                initial=float(gb.values[k]),
            )
            if (
                np.isfinite(gb.lower[k])
                and np.isclose(theta[j], gb.lower[k])
                or (np.isfinite(gb.upper[k]) and np.isclose(theta[j], gb.upper[k]))
            ):
                entry["at_bound"] = True
        table.append(entry)
    from sysdiag.identify.continuous.srivc import build_model

    info = {
        "method": "greybox-pem",
        "iterations": int(sol.nfev),
        "converged": bool(sol.status > 0),
        "stop_reason": str(sol.message),
        "parameters": table,
        "interval": "value +/- 1.96 std, std from (J^T J)^-1 of the noise-weighted output errors",
    }
    model = build_model(cm, records, np.zeros(0), weights**2, cfg.structure, info)
    if model.ss is not None:
        model.noise_variance = np.diag(weights**2)
    return model
