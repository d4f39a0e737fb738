"""Delta-method uncertainty of functions of a polynomial model's parameter vector.

A derived quantity ``g(theta)`` (physical parameters, modal frequencies ...) of a model with
parameter covariance ``P`` gets the first-order covariance ``J P J^T``, ``J = dg/dtheta``
computed by central differences with a relative step: ``h_i = REL_STEP * |theta_i|``, or
``STD_STEP * std_i`` (the parameter's standard error) when that is larger, so that parameters
at or near zero are stepped on the scale of their uncertainty. The model is rebuilt for every
perturbed vector by :func:`model_with_parameters`, so ``g`` can be any function of a
:class:`~sysdiag.model.types.Model`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

from sysdiag.model.types import Model

#: Relative central-difference step (about the cube root of machine epsilon, slightly larger
#: because the derived quantities go through polynomial roots).
REL_STEP = 1e-5
#: Step floor in standard errors, for parameters that are zero or tiny.
STD_STEP = 1e-3
#: Last-resort step when a parameter and its standard error are both zero.
TINY_STEP = 1e-8
#: Two-sided 95 % quantile of the standard normal distribution.
Z95 = 1.959963984540054


def model_with_parameters(model: Model, theta: np.ndarray) -> Model:
    """A shallow copy of a polynomial `model` with parameter vector `theta` (all outputs)."""
    if model.poly is None:
        raise ValueError("only polynomial models have a parameter vector")
    theta = np.asarray(theta, dtype=float)
    blocks, pos = [], 0
    for blk in model.poly:
        n = blk.parameter_vector().size
        blocks.append(blk.with_parameters(theta[pos : pos + n]))
        pos += n
    new = copy.copy(model)
    new.poly = blocks
    return new


def numerical_jacobian(
    fun: Callable[[np.ndarray], np.ndarray],
    theta: np.ndarray,
    rel_step: float = REL_STEP,
    floor: np.ndarray | None = None,
) -> np.ndarray:
    """Central-difference Jacobian of a vector function.

    Parameters
    ----------
    fun : callable
        ``fun(theta) -> ndarray (m,)``.
    theta : ndarray, shape (n,)
        Point of evaluation.
    rel_step : float, optional
        Relative step.
    floor : ndarray, shape (n,), optional
        Smallest step per parameter (default none; ``TINY_STEP`` when a step would be 0).

    Returns
    -------
    ndarray, shape (m, n)
    """
    theta = np.asarray(theta, dtype=float)
    floor = np.zeros(theta.size) if floor is None else np.asarray(floor, dtype=float)
    f0 = np.atleast_1d(np.asarray(fun(theta), dtype=float))
    jac = np.zeros((f0.size, theta.size))
    for i in range(theta.size):
        h = max(rel_step * abs(theta[i]), floor[i]) or TINY_STEP
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fp = np.atleast_1d(np.asarray(fun(tp), dtype=float))
        fm = np.atleast_1d(np.asarray(fun(tm), dtype=float))
        jac[:, i] = (fp - fm) / (2.0 * h)
    return jac


def delta_method(
    model: Model, fun: Callable[[Model], np.ndarray], rel_step: float = REL_STEP
) -> tuple[np.ndarray, np.ndarray | None]:
    """Value and delta-method covariance of ``fun(model)``.

    Parameters
    ----------
    model : Model
        A polynomial model; without ``covariance`` (or a state-space model) only the value is
        returned.
    fun : callable
        ``fun(model) -> ndarray (m,)``, a smooth function of the model's parameters.
    rel_step : float, optional
        Relative central-difference step.

    Returns
    -------
    value : ndarray, shape (m,)
    covariance : ndarray, shape (m, m), or None
        ``J P J^T`` with ``P = model.covariance``; None without a usable covariance.
    """
    value = np.atleast_1d(np.asarray(fun(model), dtype=float))
    cov = model.covariance
    theta = model.parameter_vector()
    if model.poly is None or cov is None or cov.shape != (theta.size, theta.size):
        return value, None
    floor = STD_STEP * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    jac = numerical_jacobian(lambda t: fun(model_with_parameters(model, t)), theta, rel_step, floor)
    return value, jac @ cov @ jac.T


def normal_interval(value: float, std: float | None) -> list[float] | None:
    """``[value - Z95 std, value + Z95 std]``, or None without a finite std."""
    if std is None or not np.isfinite(std):
        return None
    return [float(value - Z95 * std), float(value + Z95 * std)]
