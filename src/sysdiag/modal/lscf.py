"""Least-squares complex-frequency (LSCF / PolyMAX) modal estimation from measured FRFs.

Model
-----
The FRF matrix ``H(w)`` (``ny x nu``) is fitted on the band by a right matrix-fraction model in
the z-domain basis ``Omega = exp(j w dt)`` (PolyMAX, Peeters et al. 2004; for one input it is
the common-denominator LSCF of Guillaume et al. 2003)::

    H(w) = B(Omega) A(Omega)^-1,   B = sum_r Omega^r beta_r,   A = sum_r Omega^r alpha_r,

``r = 0..p`` (``p`` the model order), ``alpha_r`` ``nu x nu`` and real. ``dt = 1 / (2 f_max)``
with ``f_max`` the upper band edge (or ``ts_equivalent`` when given, e.g. the sample time of
the data the FRF came from). The linearised equation error ``W_o (B_o - H_o A)`` of each output
``o`` is minimised in least squares over the band; eliminating the numerators gives the
reduced normal equations ``M alpha = 0``, ``M = sum_o (T_o - S_o^T R_o^-1 S_o)`` with ``R_o =
Re(X^H X)``, ``S_o = Re(X^H Y_o)``, ``T_o = Re(Y_o^H Y_o)``, solved with the constraint
``alpha_p = I`` (PolyMAX's choice: stabilization charts without spurious clutter). The poles
are the eigenvalues ``z`` of the block companion matrix of ``A``, mapped to ``lambda = ln(z) /
dt``; a physical pole has ``Im lambda > 0`` (one per conjugate pair), lies in the band and has
a damping ratio in ``(0, max_damping)``.

Mode shapes (LSFD)
------------------
For a set of poles, the residues ``R_k`` (``ny x nu``, complex) follow from the linear least-
squares fit ``H(w) = sum_k [R_k / (jw - lambda_k) + conj(R_k) / (jw - conj(lambda_k))] +
sum_q E_q (jw)^q`` with real residual matrices ``E_q`` for the powers ``q`` in ``residuals``
(default ``(-2, 0, 2)``: lower and upper residuals of receptance and accelerance alike). The
mode-shape vector used for MAC is the flattened residue matrix (for one input: the residue
column over the outputs).

Stabilization and selection
---------------------------
Each physical pole of an order is compared with the physical pole of the previous order that
matches it best (among those within ``freq_tol`` in frequency the closest in damping, else the
nearest in frequency): stable in frequency (relative change <= ``freq_tol``, default 1 %),
damping (<= ``damping_tol``, 5 %) and mode shape (MAC >= ``mac_tol``, 0.98; not applicable to a
single FRF). Labels: ``o`` new, ``f`` frequency, ``d`` frequency and damping, ``v`` frequency
and vector, ``s`` all stable. Automatic selection clusters the poles stable in frequency and
damping (``s`` and ``d``, :data:`SELECTED_LABELS`) by frequency (average linkage on the relative
frequency distance, cut at ``freq_tol``) and keeps the clusters holding poles of at least
``min_orders`` distinct orders. Each cluster's median frequency and damping ratio start a
nonlinear least-squares refinement of all selected poles on the FRF
(:mod:`sysdiag.modal.refine`; with the estimate's smoothing, of the smoothed modal model, so
that a Welch or spa estimate's leakage does not inflate the damping); each mode's shape is its
LSFD residue with the refined poles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from sysdiag.errors import EstimationError, InputDataError
from sysdiag.modal.lsfd import DEFAULT_RESIDUALS, Smoothing, _as_frf, lsfd_residues, mac
from sysdiag.modal.refine import merge_unresolved, mode_pole, refine_poles
from sysdiag.model.poles import continuous_poles

#: BLAS threads used by :func:`lscf_fit` (its matrices are a few tens of columns wide): one
#: thread avoids oversubscription on shared machines.
BLAS_THREADS = 1

#: Relative frequency change for a pole to be stable in frequency.
FREQ_TOL = 0.01
#: Relative damping change for a pole to be stable in damping.
DAMPING_TOL = 0.05
#: MAC above which a mode shape is stable.
MAC_TOL = 0.98
#: Largest damping ratio of a physical pole.
MAX_DAMPING = 0.2
#: Default fraction of the orders in which a selected mode must be stable (at least 3).
MIN_ORDERS_FRACTION = 0.25
MIN_ORDERS_FLOOR = 3
#: Chart labels a pole needs to count for the automatic selection: stable in frequency and
#: damping. The mode-shape MAC is charted but does not gate: the per-order LSFD shapes move
#: when a spurious pole of that order lands near a mode, while the mode itself stays put.
SELECTED_LABELS = ("s", "d")


def _reduced_matrices(omega_dt, h, weights, p_max):
    """R, S, T blocks at the largest order (every order's blocks are leading sub-blocks)."""
    n, ny, nu = h.shape
    x = np.exp(1j * np.outer(omega_dt, np.arange(p_max + 1)))  # (n, p+1)
    blocks = []
    for o in range(ny):
        w = weights[:, o][:, None]
        xo = w * x
        yo = -(xo[:, :, None] * h[:, o, None, :]).reshape(n, -1)  # kron(Gamma, H_o) per row
        blocks.append(
            (np.real(xo.conj().T @ xo), np.real(xo.conj().T @ yo), np.real(yo.conj().T @ yo))
        )
    return blocks


def _poles_of_order(blocks, p: int, nu: int, dt: float) -> np.ndarray:
    q = (p + 1) * nu
    m = np.zeros((q, q))
    for r, s, t in blocks:
        rr, ss = r[: p + 1, : p + 1], s[: p + 1, :q]
        m += t[:q, :q] - ss.T @ np.linalg.solve(rr, ss)
    npn = p * nu
    try:
        alpha_low = -np.linalg.solve(m[:npn, :npn], m[:npn, npn:])
    except np.linalg.LinAlgError:
        alpha_low = -np.linalg.lstsq(m[:npn, :npn], m[:npn, npn:], rcond=None)[0]
    comp = np.zeros((npn, npn))
    if p > 1:
        comp[: npn - nu, nu:] = np.eye(npn - nu)
    comp[npn - nu :, :] = -alpha_low.reshape(p, nu, nu).transpose(0, 2, 1).reshape(npn, nu).T
    z = np.linalg.eigvals(comp)
    return continuous_poles(z[np.abs(z) > 0], dt)


def _physical(lam: np.ndarray, band, max_damping: float) -> np.ndarray:
    lam = lam[lam.imag > 0]
    wn = np.abs(lam)
    zeta = -lam.real / wn
    fn = wn / (2 * np.pi)
    keep = (zeta > 0) & (zeta < max_damping) & (fn >= band[0]) & (fn <= band[1])
    lam = lam[keep]
    return lam[np.argsort(np.abs(lam))]


@dataclass
class LscfResult:
    """Outcome of :func:`lscf_fit`.

    Attributes
    ----------
    freq_hz : ndarray
        Frequencies used (inside the band).
    band : tuple of float
        ``(f_lo, f_hi)`` in Hz.
    dt : float
        Time step of the z-domain basis.
    orders : list of int
        Model orders fitted.
    chart : list of dict
        Per order: ``order`` and ``poles``, each pole a dict with ``freq_hz``,
        ``damping_ratio``, ``pole_s`` (``[re, im]``), ``freq_stable``, ``damping_stable``,
        ``mac_stable`` (None when not applicable), ``mac`` and ``label`` (o, f, d, v, s).
    selected : list of dict
        Automatically selected modes: ``freq_hz``, ``damping_ratio``, ``pole_s`` (refined),
        ``lscf_freq_hz`` and ``lscf_damping_ratio`` (the cluster medians it started from),
        ``refined`` (whether the refinement lowered the misfit), ``n_orders`` (orders in
        which the mode was stable), ``freq_spread_hz`` and ``damping_spread`` (std of the
        LSCF poles over those orders), ``mode_shape`` (residue column(s) of the
        final LSFD, ``[ny * nu]`` of ``[re, im]``), ``mode_shape_normalized`` (unit largest
        component).
    min_orders : int
        Stable orders a cluster needed to be selected.
    settings : dict
        Tolerances used.
    frf_magnitude : ndarray
        RMS of the FRF entries per frequency (for plotting).
    poles : dict
        Every pole of every order (``order -> complex ndarray``, continuous, rad/s), before
        the physical filter.
    """

    freq_hz: np.ndarray
    band: tuple[float, float]
    dt: float
    orders: list[int]
    chart: list[dict] = field(default_factory=list)
    selected: list[dict] = field(default_factory=list)
    min_orders: int = MIN_ORDERS_FLOOR
    settings: dict = field(default_factory=dict)
    frf_magnitude: np.ndarray | None = None
    poles: dict[int, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form (without the FRF)."""
        return {
            "band_hz": list(self.band),
            "dt": self.dt,
            "orders": list(self.orders),
            "chart": self.chart,
            "selected": self.selected,
            "min_orders": self.min_orders,
            "settings": self.settings,
            "poles": {
                str(k): [[float(z.real), float(z.imag)] for z in v] for k, v in self.poles.items()
            },
        }


def _label(fs: bool, ds: bool, ms: bool | None) -> str:
    if not fs:
        return "o"
    vec = True if ms is None else ms
    if ds and vec:
        return "s"
    if ds:
        return "d"
    return "v" if ms else "f"


def _stabilize(chart_raw, shapes_by_order, tol) -> list[dict]:
    freq_tol, damping_tol, mac_tol = tol
    chart, prev = [], None
    for (order, lam), shapes in zip(chart_raw, shapes_by_order, strict=True):
        poles = []
        for k, lk in enumerate(lam):
            fn, zeta = abs(lk) / (2 * np.pi), -lk.real / abs(lk)
            entry = {
                "freq_hz": float(fn),
                "damping_ratio": float(zeta),
                "pole_s": [float(lk.real), float(lk.imag)],
                "freq_stable": False,
                "damping_stable": False,
                "mac_stable": None,
                "mac": None,
            }
            if prev is not None and prev[0].size:
                plam, pshapes = prev
                pf = np.abs(plam) / (2 * np.pi)
                pzs = -plam.real / np.abs(plam)
                near = np.abs(pf - fn) <= freq_tol * pf
                # The previous order's match: among its poles close in frequency the one closest
                # in damping (a spurious pole nearer in frequency must not hide the mode).
                if np.any(near):
                    i = int(np.flatnonzero(near)[np.argmin(np.abs(pzs[near] - zeta) / pzs[near])])
                else:
                    i = int(np.argmin(np.abs(pf - fn)))
                pz = pzs[i]
                entry["freq_stable"] = bool(abs(fn - pf[i]) <= freq_tol * pf[i])
                entry["damping_stable"] = bool(abs(zeta - pz) <= damping_tol * pz)
                if shapes is not None and shapes[k].size > 1:
                    mv = mac(shapes[k], pshapes[i])
                    entry["mac"] = mv
                    entry["mac_stable"] = bool(mv >= mac_tol)
            entry["label"] = _label(
                entry["freq_stable"], entry["damping_stable"], entry["mac_stable"]
            )
            poles.append(entry)
        chart.append({"order": int(order), "poles": poles})
        prev = (lam, shapes)
    return chart


def _cluster(cands: list[tuple[int, complex]], freq_tol: float) -> list[list[tuple[int, complex]]]:
    """Average-linkage clusters of candidate poles on the relative frequency distance."""
    if not cands:
        return []
    if len(cands) == 1:
        return [cands]
    from scipy.cluster.hierarchy import fcluster, linkage

    f = np.array([abs(lk) / (2 * np.pi) for _, lk in cands])
    ii, jj = np.triu_indices(f.size, 1)
    dist = np.abs(f[ii] - f[jj]) / (0.5 * (f[ii] + f[jj]))
    labels = fcluster(linkage(dist, method="average"), t=freq_tol, criterion="distance")
    return [[c for c, lab in zip(cands, labels, strict=True) if lab == g] for g in set(labels)]


def lscf_fit(
    freq_hz,
    H,
    band: tuple[float, float] | None = None,
    orders=range(2, 40, 2),
    ts_equivalent: float | None = None,
    *,
    weights=None,
    max_damping: float = MAX_DAMPING,
    freq_tol: float = FREQ_TOL,
    damping_tol: float = DAMPING_TOL,
    mac_tol: float = MAC_TOL,
    min_orders: int | None = None,
    residuals: tuple[int, ...] = DEFAULT_RESIDUALS,
    refine: bool = True,
    smoothing: Smoothing | None = None,
) -> LscfResult:
    """LSCF / PolyMAX poles over a range of orders, stabilization chart and selected modes.

    Parameters
    ----------
    freq_hz : array_like, shape (n,)
        Frequencies of the FRF in Hz.
    H : array_like, shape (n,), (n, ny) or (n, ny, nu)
        Measured FRF (any quantity: receptance, mobility, accelerance).
    band : (float, float), optional
        Frequency band in Hz (default: all frequencies).
    orders : iterable of int, optional
        Model orders ``p`` (each gives ``p * nu`` poles).
    ts_equivalent : float, optional
        Time step of the z-domain basis (default ``1 / (2 f_max)``).
    weights : array_like, shape (n,) or (n, ny), optional
        Positive weights of the equation errors (e.g. inverse noise std); default 1.
    max_damping : float, optional
        Largest damping ratio of a physical pole.
    freq_tol, damping_tol, mac_tol : float, optional
        Stabilization criteria (see the module docstring).
    min_orders : int, optional
        Distinct stable orders a selected mode needs (default ``max(3, ceil(0.25 *
        n_orders))``).
    residuals : tuple of int, optional
        Residual-term powers of the LSFD (see :func:`lsfd_residues`).
    refine : bool, optional
        Refine the selected poles by nonlinear least squares on the FRF
        (:func:`sysdiag.modal.refine.refine_poles`).
    smoothing : Smoothing, optional
        The smoothing of a non-parametric estimate (its lag kernel and sample time): the
        refinement and the mode shapes then fit the smoothed modal model, which removes the
        estimate's leakage bias of the damping.

    Returns
    -------
    LscfResult

    Raises
    ------
    InputDataError
        FRF shape mismatch, non-finite values, an empty band or bad orders.
    EstimationError
        Fewer frequency lines than the highest order needs.
    """
    kwargs = dict(
        weights=weights,
        max_damping=max_damping,
        freq_tol=freq_tol,
        damping_tol=damping_tol,
        mac_tol=mac_tol,
        min_orders=min_orders,
        residuals=residuals,
        refine=refine,
        smoothing=smoothing,
    )
    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
        return _lscf(freq_hz, H, band, orders, ts_equivalent, **kwargs)


def _lscf(
    freq_hz,
    H,
    band,
    orders,
    ts_equivalent,
    *,
    weights,
    max_damping,
    freq_tol,
    damping_tol,
    mac_tol,
    min_orders,
    residuals,
    refine,
    smoothing,
) -> LscfResult:
    f, h = _as_frf(freq_hz, H)
    band = (float(np.min(f)), float(np.max(f))) if band is None else tuple(map(float, band))
    if not band[0] < band[1]:
        raise InputDataError(f"band {band} must be (low, high) with low < high")
    sel = (f >= band[0]) & (f <= band[1])
    f, h = f[sel], h[sel]
    orders = sorted({int(p) for p in orders})
    if not orders or orders[0] < 1:
        raise InputDataError("orders must be positive integers")
    n, ny, nu = h.shape
    if n * ny <= (orders[-1] + 1) * nu:
        raise EstimationError(
            f"LSCF: {n} frequency lines in the band are too few for order {orders[-1]}",
            hint="widen the band or lower the orders",
        )
    dt = float(ts_equivalent) if ts_equivalent else 1.0 / (2.0 * band[1])
    if weights is None:
        w = np.ones((n, ny))
    else:
        w = np.asarray(weights, dtype=float)
        w = w[:, None] if w.ndim == 1 else w
        if w.shape[0] != sel.size or w.shape[1] not in (1, ny) or not np.all(w > 0):
            raise InputDataError(
                f"weights must be positive, shaped ({sel.size},) or ({sel.size}, {ny})"
            )
        w = w[sel] * np.ones((1, ny))
    hs = h / np.sqrt(np.mean(np.abs(h) ** 2))  # scale for conditioning; poles unchanged
    blocks = _reduced_matrices(2 * np.pi * f * dt, hs, w, orders[-1])
    chart_raw, shapes, all_poles = [], [], {}
    for p in orders:
        all_poles[p] = _poles_of_order(blocks, p, nu, dt)
        lam = _physical(all_poles[p], band, max_damping)
        chart_raw.append((p, lam))
        if ny * nu > 1 and lam.size:
            res, _ = lsfd_residues(f, h, lam, residuals)
            shapes.append([r.ravel() for r in res])
        else:
            shapes.append(None)
    chart = _stabilize(chart_raw, shapes, (freq_tol, damping_tol, mac_tol))
    if min_orders is None:
        min_orders = max(MIN_ORDERS_FLOOR, math.ceil(MIN_ORDERS_FRACTION * len(orders)))
    cands = [
        (row["order"], complex(*pole["pole_s"]))
        for row in chart
        for pole in row["poles"]
        if pole["label"] in SELECTED_LABELS
    ]
    modes = []
    for cl in _cluster(cands, freq_tol):
        n_orders = len({o for o, _ in cl})
        if n_orders < min_orders:
            continue
        fn = np.array([abs(lk) / (2 * np.pi) for _, lk in cl])
        ze = np.array([-lk.real / abs(lk) for _, lk in cl])
        fm, zm = float(np.median(fn)), float(np.median(ze))
        modes.append(
            {
                "freq_hz": fm,
                "damping_ratio": zm,
                "lscf_freq_hz": fm,
                "lscf_damping_ratio": zm,
                "n_orders": n_orders,
                "freq_spread_hz": float(np.std(fn)),
                "damping_spread": float(np.std(ze)),
            }
        )
    modes.sort(key=lambda m: m["freq_hz"])
    if smoothing is not None:
        modes = merge_unresolved(modes, smoothing.resolution_hz)
    refined = False
    if modes:
        lam = np.array([mode_pole(m["freq_hz"], m["damping_ratio"]) for m in modes])
        if refine:
            lam, refined = refine_poles(f, h, lam, residuals, smoothing, max_damping)
        for m, lk in zip(modes, lam, strict=True):
            m["freq_hz"] = float(abs(lk) / (2 * np.pi))
            m["damping_ratio"] = float(-lk.real / abs(lk))
            m["pole_s"] = [float(lk.real), float(lk.imag)]
            m["refined"] = refined
        res, _ = lsfd_residues(f, h, lam, residuals, smoothing)
        for m, r in zip(modes, res, strict=True):
            v = r.ravel()
            vn = v / v[np.argmax(np.abs(v))]
            m["mode_shape"] = [[float(c.real), float(c.imag)] for c in v]
            m["mode_shape_normalized"] = [[float(c.real), float(c.imag)] for c in vn]
    settings = {
        "freq_tol": freq_tol,
        "damping_tol": damping_tol,
        "mac_tol": mac_tol,
        "max_damping": max_damping,
        "residuals": list(residuals),
        "n_inputs": nu,
        "n_outputs": ny,
        "selected_labels": list(SELECTED_LABELS),
        "refine": bool(refine),
        "leakage_corrected": smoothing is not None,
    }
    return LscfResult(
        freq_hz=f,
        band=band,
        dt=dt,
        orders=orders,
        chart=chart,
        selected=modes,
        min_orders=int(min_orders),
        settings=settings,
        frf_magnitude=np.sqrt(np.mean(np.abs(h.reshape(n, -1)) ** 2, axis=1)),
        poles=all_poles,
    )


def stabilization_chart_data(result: LscfResult) -> dict:
    """Flat arrays for plotting a stabilization chart.

    Parameters
    ----------
    result : LscfResult
        From :func:`lscf_fit`.

    Returns
    -------
    dict
        ``order``, ``freq_hz``, ``damping_ratio``, ``label`` (o/f/d/v/s), ``freq_stable``,
        ``damping_stable``, ``mac_stable`` (lists, one entry per pole of every order);
        ``selected_freq_hz`` and ``selected_damping_ratio``; ``frf_freq_hz`` and
        ``frf_magnitude`` (RMS over the FRF entries, for the background curve); ``band_hz``;
        ``legend`` (what each label means).
    """
    out: dict = {
        k: []
        for k in (
            "order",
            "freq_hz",
            "damping_ratio",
            "label",
            "freq_stable",
            "damping_stable",
            "mac_stable",
        )
    }
    for row in result.chart:
        for p in row["poles"]:
            out["order"].append(row["order"])
            for k in ("freq_hz", "damping_ratio", "label", "freq_stable", "damping_stable"):
                out[k].append(p[k])
            out["mac_stable"].append(p["mac_stable"])
    out["selected_freq_hz"] = [m["freq_hz"] for m in result.selected]
    out["selected_damping_ratio"] = [m["damping_ratio"] for m in result.selected]
    out["frf_freq_hz"] = [float(v) for v in result.freq_hz]
    mag = result.frf_magnitude
    out["frf_magnitude"] = [] if mag is None else [float(v) for v in mag]
    out["band_hz"] = list(result.band)
    out["legend"] = {
        "o": "new pole",
        "f": "stable frequency",
        "d": "stable frequency and damping",
        "v": "stable frequency and mode shape",
        "s": "stable frequency, damping and mode shape",
    }
    return out
