"""One polynomial block on data: its noise-free simulation and one-step prediction errors.

For one output of the model ``A y = sum_j B_j / F_j q^-nk_j u_j + C / D e`` (a
:class:`~sysdiag.model.types.PolyBlock`) the prediction error is::

    w_j = B_j / F_j q^-nk_j u_j        (simulated contribution of input j, from rest)
    v   = A y - sum_j w_j
    g   = D v,  set to 0 for t < n0 = na + nd
    e   = g / C                         (from rest)

all with ``scipy.signal.lfilter`` and zero initial conditions, record by record. The first
``n0 = na + nd`` samples of ``D A y`` would need outputs from before the record; rather than
inventing zeros for them (which injects a start-up error of the size of the *output* noise,
not of the innovations, and drags ``C`` towards the unit circle when the noise is strongly
coloured), the predictor starts at ``t = n0`` with ``1/C`` at rest and ``e(t < n0) = 0``.
OE has ``n0 = 0``: plain zero initial conditions. These are the errors the prediction-error
estimators minimise (:mod:`sysdiag.identify.pem`) and the residuals of a fitted model
(:mod:`sysdiag.model.simulate`).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from sysdiag.model.types import PolyBlock


def simulate_input(b: np.ndarray, f: np.ndarray, nk: int, u: np.ndarray) -> np.ndarray:
    """``B / F q^-nk u`` from rest.

    Parameters
    ----------
    b, f : ndarray
        Numerator (from its first tap) and monic denominator in ``q^-1``.
    nk : int
        Delay in samples.
    u : ndarray, shape (N,)
        Input.

    Returns
    -------
    ndarray, shape (N,)
        The filtered, delayed input (zeros when ``b`` is empty).
    """
    n = u.size
    w = np.zeros(n)
    if b.size and nk < n:
        w[nk:] = lfilter(b, f, u[: n - nk])
    return w


def simulate_block(block: PolyBlock, u: np.ndarray) -> np.ndarray:
    """Noise-free output ``sum_j B_j / (A F_j) q^-nk_j u_j`` of one block, from rest.

    Parameters
    ----------
    block : PolyBlock
        The output's polynomials.
    u : ndarray, shape (N, nu)
        Inputs, one column per input.

    Returns
    -------
    ndarray, shape (N,)
    """
    out = np.zeros(u.shape[0])
    with np.errstate(all="ignore"):
        for j in range(len(block.B)):
            if block.B[j].size:
                num = np.concatenate([np.zeros(block.nk[j]), block.B[j]])
                out += lfilter(num, np.convolve(block.A, block.F[j]), u[:, j])
    return out


def one_step_errors(
    block: PolyBlock, u_rows: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """One-step prediction errors of one record (see the module docstring).

    Parameters
    ----------
    block : PolyBlock
        Model polynomials (``C`` must be stable for the errors to stay bounded).
    u_rows : ndarray, shape (nu, N)
        Inputs, one row per input.
    y : ndarray, shape (N,)
        Output.

    Returns
    -------
    e : ndarray, shape (N,)
        One-step prediction errors; zero for ``t < n0`` (not part of the loss).
    w : list of ndarray
        ``w_j = B_j / F_j q^-nk_j u_j``.
    v : ndarray
        ``A y - sum_j w_j``.
    """
    orders = block.poly_orders
    ws = [
        simulate_input(block.B[j], block.F[j], orders.nk[j], u_rows[j])
        for j in range(orders.n_inputs)
    ]
    v = lfilter(block.A, [1.0], y) if orders.na else y.copy()
    for w in ws:
        v -= w
    g = lfilter(block.D, [1.0], v) if orders.nd else v.copy()
    g[: orders.n_start] = 0.0
    e = lfilter([1.0], block.C, g) if orders.nc else g
    return e, ws, v
