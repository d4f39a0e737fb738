"""The numpy floor and the peer toolboxes run by ``identify_speed.py`` (not a test).

Every runner takes the signals as 1-D arrays ``u``, ``y`` and the case's orders, and returns an
estimate as a plain dict in sysdiag's ``q^-1`` convention, so that all tools are scored alike:

* polynomial models: ``{"a": [a1..], "b": [b_nk..], "c": [c1..], "f": [f1..]}`` (leading 1 of
  the monic polynomials dropped, ``b`` starting at the first delayed tap);
* state-space models: ``{"poles": [[re, im], ...]}`` (eigenvalues of ``A``);
* order grids: the polynomial dict of the chosen model plus ``"orders": [na, nb]``.

Peers are imported lazily by their runners, so a peer that is not installed only fails its own
rows. ``PEER_MODULES`` names the module each one needs (checked with ``importlib``).

How each peer is run (read from its 2026 source; every peer gets the same data and orders):

* SIPPY (``sippy_unipi.system_identification``): ``"ARX"`` with ``ARX_mod="LLS"`` (a regressor
  filled row by row in Python, then ``pinv``), ``"ARMAX"`` with ``ARMAX_mod="ILLS"`` (iterated
  least squares), ``"OE"`` with ``OE_mod="OPT"`` (CasADi/IPOPT on all N simulated outputs as
  decision variables), ``"N4SID"`` with ``SS_fixed_order`` and ``SS_f`` future horizon. Its
  delay argument ``theta`` counts the delay beyond one sample (``theta = nk - 1``).
* sysidentpy: ``FROLS`` with a degree-1 ``Polynomial`` basis, ``order_selection=False`` and
  ``n_terms`` = every candidate (the lags and a constant), ``LeastSquares``: the linear ARX
  with an intercept, terms ordered by the error reduction ratio.
* statsmodels: ``OLS`` on the same column-stacked regressor as the numpy floor (``pinv``).
* nfoursid: ``NFourSID(...).subspace_identification()`` then ``system_identification(rank)``.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable

import numpy as np

#: peer name -> the module it needs
PEER_MODULES = {
    "sippy": "sippy_unipi",
    "sysidentpy": "sysidentpy",
    "statsmodels": "statsmodels",
    "nfoursid": "nfoursid",
}


@contextlib.contextmanager
def quiet():
    """Swallow what a peer prints (SIPPY prints progress and colour codes)."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


# --------------------------------------------------------------------------- numpy floor


def arx_regressor(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int):
    """``Phi = [-y(t-1) .. -y(t-na), u(t-nk) .. u(t-nk-nb+1)]`` and ``y(t)``, by column stacking.

    Rows start at ``t0 = max(na, nk + nb - 1)`` (no zero-padded initial rows).
    """
    n = y.shape[0]
    t0 = max(na, nk + nb - 1)
    cols = [-y[t0 - i : n - i] for i in range(1, na + 1)]
    cols += [u[t0 - nk - j : n - nk - j] for j in range(nb)]
    return np.column_stack(cols), y[t0:]


def numpy_arx(u: np.ndarray, y: np.ndarray, na: int, nb: int, nk: int) -> dict:
    """ARX by one ``np.linalg.lstsq`` on the column-stacked regressor (the floor)."""
    phi, target = arx_regressor(u, y, na, nb, nk)
    theta = np.linalg.lstsq(phi, target, rcond=None)[0]
    return {"a": theta[:na], "b": theta[na:]}


def numpy_arx_grid(
    u: np.ndarray, y: np.ndarray, na_range: tuple[int, int], nb_range: tuple[int, int], nk: int
) -> dict:
    """Fit every ARX ``(na, nb)`` of the grid one by one with the floor; keep the least AIC.

    Every model is fitted on the rows of the largest orders (the same rows for all candidates),
    AIC = ``n log(SSE / n) + 2 d``.
    """
    t_first = max(na_range[1], nk + nb_range[1] - 1)
    best = None
    for na in range(na_range[0], na_range[1] + 1):
        for nb in range(nb_range[0], nb_range[1] + 1):
            phi, target = arx_regressor(u, y, na, nb, nk)
            skip = t_first - max(na, nk + nb - 1)
            phi, target = phi[skip:], target[skip:]
            theta, res, *_ = np.linalg.lstsq(phi, target, rcond=None)
            n = target.shape[0]
            sse = float(res[0]) if res.size else float(np.sum((target - phi @ theta) ** 2))
            aic = n * np.log(sse / n) + 2 * (na + nb)
            if best is None or aic < best[0]:
                best = (aic, na, nb, theta)
    _, na, nb, theta = best
    return {"a": theta[:na], "b": theta[na:], "orders": [na, nb]}


# --------------------------------------------------------------------------- SIPPY


def _sippy_poly(model, na: int, nb: int, nk: int, nc: int = 0, nf: int = 0) -> dict:
    """Polynomials of a SISO SIPPY model (its transfer functions are in ``z``, padded)."""
    den = np.asarray(model.DENOMINATOR[0][0], float)
    num = np.asarray(model.NUMERATOR[0][0], float)
    out = {"b": num[nk - 1 : nk - 1 + nb]}
    if na:
        out["a"] = den[1 : na + 1]
    if nf:
        out["f"] = den[1 : nf + 1]
    if nc:
        out["c"] = np.asarray(model.NUMERATOR_H[0][0], float)[1 : nc + 1]
    return out


def sippy_arx(u, y, na: int, nb: int, nk: int) -> dict:
    from sippy_unipi import system_identification

    with quiet():
        m = system_identification(y, u, "ARX", ARX_orders=[na, nb, nk - 1], ARX_mod="LLS")
    return _sippy_poly(m, na, nb, nk)


def sippy_armax(u, y, na: int, nb: int, nc: int, nk: int) -> dict:
    from sippy_unipi import system_identification

    with quiet():
        m = system_identification(
            y, u, "ARMAX", ARMAX_orders=[na, nb, nc, nk - 1], ARMAX_mod="ILLS"
        )
    return _sippy_poly(m, na, nb, nk, nc=nc)


def sippy_oe(u, y, nb: int, nf: int, nk: int) -> dict:
    from sippy_unipi import system_identification

    with quiet():
        m = system_identification(y, u, "OE", OE_orders=[nb, nf, nk - 1], OE_mod="OPT")
    return _sippy_poly(m, 0, nb, nk, nf=nf)


def sippy_n4sid(u, y, order: int, block_rows: int) -> dict:
    from sippy_unipi import system_identification

    with quiet():
        m = system_identification(y, u, "N4SID", SS_fixed_order=order, SS_f=block_rows)
    return {"poles": np.linalg.eigvals(np.asarray(m.A, float))}


# --------------------------------------------------------------------------- sysidentpy


def sysidentpy_arx(u, y, na: int, nb: int, nk: int) -> dict:
    """Linear ARX (+ intercept) by FROLS on a degree-1 polynomial basis with every term kept."""
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    if nk != 1:
        raise ValueError("sysidentpy's integer xlag means lags 1..xlag (nk = 1)")
    model = FROLS(
        order_selection=False,
        n_terms=na + nb + 1,
        ylag=na,
        xlag=nb,
        estimator=LeastSquares(),
        basis_function=Polynomial(degree=1),
        model_type="NARMAX",
    )
    with quiet():
        model.fit(X=u[:, None], y=y[:, None])
    a, b = np.zeros(na), np.zeros(nb)
    for code, value in zip(model.final_model[:, 0], model.theta.ravel(), strict=True):
        kind, lag = divmod(int(code), 1000)
        if kind == 1:  # y(k - lag), sysidentpy's sign: y = sum theta_i y(k-i) + ...
            a[lag - 1] = -value
        elif kind == 2:  # x1(k - lag)
            b[lag - nk] = value
    return {"a": a, "b": b}


# --------------------------------------------------------------------------- statsmodels


def statsmodels_arx(u, y, na: int, nb: int, nk: int) -> dict:
    """``statsmodels.api.OLS`` on the floor's regressor (its default ``pinv`` solution)."""
    import statsmodels.api as sm

    phi, target = arx_regressor(u, y, na, nb, nk)
    theta = np.asarray(sm.OLS(target, phi).fit().params)
    return {"a": theta[:na], "b": theta[na:]}


# --------------------------------------------------------------------------- nfoursid


def nfoursid_n4sid(u, y, order: int, block_rows: int) -> dict:
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    frame = pd.DataFrame({"u": u, "y": y})
    ident = NFourSID(frame, output_columns=["y"], input_columns=["u"], num_block_rows=block_rows)
    ident.subspace_identification()
    ss, _ = ident.system_identification(rank=order)
    return {"poles": np.linalg.eigvals(np.asarray(ss.a, float))}


#: (case kind, peer) -> runner; the case's orders are passed as keywords
RUNNERS: dict[tuple[str, str], Callable[..., dict]] = {
    ("arx", "numpy"): numpy_arx,
    ("arx", "sippy"): sippy_arx,
    ("arx", "sysidentpy"): sysidentpy_arx,
    ("arx", "statsmodels"): statsmodels_arx,
    ("armax", "sippy"): sippy_armax,
    ("oe", "sippy"): sippy_oe,
    ("n4sid", "sippy"): sippy_n4sid,
    ("n4sid", "nfoursid"): nfoursid_n4sid,
    ("grid", "numpy"): numpy_arx_grid,
}
