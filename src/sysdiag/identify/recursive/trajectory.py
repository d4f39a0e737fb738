"""The trajectory of a recursive estimate, and its natural frequency and damping over time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysdiag.model.poles import continuous_poles, pole_modes


@dataclass
class RecursiveTrajectory:
    """The estimate after every sample of a recursive estimation.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sample times in seconds (``t0 + k ts``).
    theta : ndarray, shape (N, d)
        Parameter estimate after sample ``k``, in the model's order (:attr:`names`).
    theta_std : ndarray, shape (N, d)
        ``sqrt(diag(P) * sigma^2)`` after sample ``k``.
    names : list of str
        Parameter names, as :meth:`sysdiag.model.types.Model.parameter_names`.
    noise_variance : ndarray, shape (N, ny)
        Noise-variance estimate (or the given ``R``) in use at sample ``k``.
    prediction_error : ndarray, shape (N, ny)
        A priori prediction error at sample ``k``, with ``theta(k-1)``: ``y - phi^T theta`` for
        rls and kalman, the simulation error ``y - B/F u`` for the gradient rpem form, the
        prefiltered equation error ``(F y - B u) / C`` for the prefiltered one.
    ts : float
        Sample time in seconds.
    method : str
        ``"rls"``, ``"kalman"`` or ``"rpem"``.
    orders : list of dict
        Per output: ``na`` (int), ``nb``, ``nf``, ``nk`` (lists over inputs), locating the
        columns of ``theta`` (layout of :meth:`sysdiag.model.types.PolyBlock.parameter_vector`).
    """

    time: np.ndarray
    theta: np.ndarray
    theta_std: np.ndarray
    names: list[str]
    noise_variance: np.ndarray
    prediction_error: np.ndarray
    ts: float
    method: str
    orders: list[dict] = field(default_factory=list)

    def to_arrays(self, modal: bool = True) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The trajectory as columns, for writing as a dataset artifact.

        Parameters
        ----------
        modal : bool, optional
            Also add the natural frequency and damping ratio of every second-order
            denominator (see :func:`modal_trajectory`).

        Returns
        -------
        ndarray, shape (N,)
            Time in seconds.
        dict of str to ndarray, shape (N,)
            In order: each parameter ``<name>``, then each ``<name>_std``, then
            ``<prefix>noise_variance`` and ``<prefix>prediction_error`` per output, then (when
            ``modal``) ``<prefix>wn_hz<sfx>`` and ``<prefix>zeta<sfx>``, with ``prefix`` the
            ``y<i>.`` of multi-output models and ``sfx`` ``_<j>`` for input ``j``'s
            denominator ``F_j`` when the model has several (rpem), empty otherwise.
        """
        cols = {n: self.theta[:, i] for i, n in enumerate(self.names)}
        cols.update({f"{n}_std": self.theta_std[:, i] for i, n in enumerate(self.names)})
        ny = len(self.orders)
        for i in range(ny):
            pre = f"y{i + 1}." if ny > 1 else ""
            cols[f"{pre}noise_variance"] = self.noise_variance[:, i]
            cols[f"{pre}prediction_error"] = self.prediction_error[:, i]
        if modal:
            for i, o in enumerate(self.orders):
                pre = f"y{i + 1}." if ny > 1 else ""
                dens = [0] if o["na"] else list(range(len(o["nf"])))
                for j in dens:
                    if (o["na"] or o["nf"][j]) != 2:
                        continue
                    sfx = f"_{j + 1}" if not o["na"] and len(o["nf"]) > 1 else ""
                    m = modal_trajectory(self, output=i, input=j)
                    cols[f"{pre}wn_hz{sfx}"] = m["wn_hz"]
                    cols[f"{pre}zeta{sfx}"] = m["zeta"]
        return self.time, cols


def denominator_columns(orders: list[dict], output: int = 0, input: int = 0) -> np.ndarray:
    """Columns of the trajectory's ``theta`` holding the denominator of ``output``.

    The denominator is ``A`` for ARX-regressor estimates (``na > 0``), else ``F_input``.

    Parameters
    ----------
    orders : list of dict
        :attr:`RecursiveTrajectory.orders`.
    output, input : int, optional
        Which output's block, and which input's ``F`` for output-error estimates.

    Returns
    -------
    ndarray of int
        Column indices of ``c_1 .. c_n`` of the monic denominator ``1 + c_1 q^-1 + ...``.
    """
    o = orders[output]
    d = o["na"] + sum(o["nb"]) + sum(o["nf"])
    base = output * d
    if o["na"]:
        return base + np.arange(o["na"])
    start = base + sum(o["nb"]) + sum(o["nf"][:input])
    return start + np.arange(o["nf"][input])


def modal_trajectory(traj, ts: float | None = None, output: int = 0, input: int = 0) -> dict:
    """Natural frequency and damping ratio of the current model at every sample.

    The discrete poles ``z`` of the denominator (``A``, or ``F_input`` for rpem) at each sample
    map to continuous poles ``s = log(z) / ts`` (:mod:`sysdiag.model.poles`). For a
    second-order denominator the mode is described by ``wn^2 = |s_1 s_2|`` and
    ``2 zeta wn = -Re(s_1 + s_2)``, which is the usual ``wn = |s|``, ``zeta = -Re(s)/|s|`` for
    a complex pair and stays continuous when the pair turns into two real poles. Poles at
    ``z = 0`` (e.g. the zero initial estimate) give ``inf``/``nan``.

    Parameters
    ----------
    traj : RecursiveTrajectory
        The recursive estimate.
    ts : float, optional
        Sample time in seconds; the trajectory's own by default.
    output, input : int, optional
        As in :func:`denominator_columns`.

    Returns
    -------
    dict
        ``wn_hz`` (natural frequency in Hz) and ``zeta`` (damping ratio): shape ``(N,)`` for a
        second-order denominator; for another order ``n``, shape ``(N, n)`` with one column
        per pole (``wn = |s|``, ``zeta = -Re(s)/|s|``), sorted by frequency at each sample.
    """
    ts = traj.ts if ts is None else float(ts)
    coef = np.asarray(traj.theta)[:, denominator_columns(traj.orders, output, input)]
    n_samples, n = coef.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        if n == 2:
            c1, c2 = coef[:, 0], coef[:, 1]
            root = np.sqrt((c1 * c1 - 4.0 * c2).astype(complex))
            s1 = continuous_poles((-c1 + root) / 2.0, ts)
            s2 = continuous_poles((-c1 - root) / 2.0, ts)
            wn = np.sqrt(np.abs(s1 * s2))
            zeta = -np.real(s1 + s2) / (2.0 * wn)
            return {"wn_hz": wn / (2.0 * np.pi), "zeta": zeta}
        if n == 0:
            empty = np.zeros((n_samples, 0))
            return {"wn_hz": empty, "zeta": empty}
        comp = np.zeros((n_samples, n, n))
        comp[:, 0, :] = -coef
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
        finite = np.all(np.isfinite(coef), axis=1)
        comp[~finite] = 0.0
        z = np.linalg.eigvals(comp).astype(complex)
        z[~finite] = np.nan
        modes = pole_modes(z, ts)
    order = np.argsort(modes.wn_rad_s, axis=1)
    return {
        "wn_hz": np.take_along_axis(modes.fn_hz, order, axis=1),
        "zeta": np.take_along_axis(modes.zeta, order, axis=1),
    }
