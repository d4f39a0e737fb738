"""Modal parameters of identified models: modes, time constants, integrators, delays, zeros.

For every channel pair ``y_i / u_j`` of a model, the discrete transfer function ``G(z) = N(z) /
D(z)`` (:meth:`sysdiag.model.types.Model.transfer`) is factored:

* each complex pole pair ``p, conj(p)`` is a mode with the continuous-equivalent pole
  ``s = ln(p) / ts`` (the inverse of the zero-order-hold pole map ``p = exp(s ts)``), natural
  frequency ``wn = |s|`` (reported in Hz as ``wn / 2 pi``) and damping ratio ``zeta = -Re(s) /
  |s|``. Its residue is given in ``z`` (``r = N(p) / D'(p)``, simple poles) and as the
  continuous-equivalent residue ``R = r s / (p - 1)``: the ZOH discretisation of ``R / (s -
  lambda)`` is exactly ``R (p - 1) / lambda / (z - p)``, so ``R`` is the modal constant of the
  continuous partial-fraction expansion ``sum R_k / (s - lambda_k)``;
* real poles ``0 < z < 1`` are first-order lags with time constant ``tau = -ts / ln z``;
  ``z > 1`` is an unstable real pole (its growth time ``ts / ln z`` is given); ``z = 1`` is an
  integrator; ``z < 0`` has no continuous equivalent (flagged); ``z = 0`` is a pure delay
  (a pole at the origin, counted apart);
* poles with ``|z| > 1`` are flagged unstable and ``|z| = 1`` (within ``MARGINAL_TOL``)
  marginal; a zero is non-minimum phase when ``|z| - 1`` exceeds three standard deviations
  of its radius (delta method, with the parameter covariance), and on the unit circle (a
  sampling or differentiating zero) when it lies within them
  (:func:`sysdiag.model.zeros.classify_zeros`);
* the delay is the number of leading zero Markov parameters (``nk`` plus exactly-zero leading
  ``B`` coefficients for polynomial models), also in seconds (``delay * ts``).

With a parameter covariance (polynomial models), each mode also carries the delta-method
standard deviations of its frequency and damping ratio (:mod:`sysdiag.model.delta`; the
perturbed model's pole nearest to the nominal one is followed).

FRF-based modal analysis (LSCF / PolyMAX with a stabilization chart, :mod:`sysdiag.modal.lscf`,
and LSFD mode shapes, :mod:`sysdiag.modal.lsfd`) is re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysdiag.modal.lscf import LscfResult, lscf_fit, stabilization_chart_data
from sysdiag.modal.lsfd import lsfd_residues, mac
from sysdiag.model.delta import delta_method
from sysdiag.model.poles import frequency_damping, pole_modes
from sysdiag.model.types import Model
from sysdiag.model.zeros import OUTSIDE, UNIT_CIRCLE, classify_zeros

__all__ = [
    "ChannelModal",
    "LscfResult",
    "ModalReport",
    "channel_modal",
    "lscf_fit",
    "lsfd_residues",
    "mac",
    "modal_analysis",
    "stabilization_chart_data",
]

#: A root is complex when ``|Im z| > COMPLEX_TOL * max(1, |z|)`` (double real roots come out
#: of ``numpy.roots`` with imaginary parts of order sqrt(machine epsilon)).
COMPLEX_TOL = 1e-7
#: ``| |z| - 1 | <= MARGINAL_TOL``: on the unit circle (marginal); ``|z - 1| <= MARGINAL_TOL``:
#: an integrator.
MARGINAL_TOL = 1e-6
#: Roots with ``|z| <= ORIGIN_TOL`` are at the origin (pure delays).
ORIGIN_TOL = 1e-12
#: Numerator coefficients below ``ZERO_COEF_TOL * max|coef|`` count as zero (state-space
#: models, whose transfer functions come from ``scipy.signal.ss2tf``).
ZERO_COEF_TOL = 1e-12
#: The flag of a zero by its location (:func:`sysdiag.model.zeros.classify_zeros`).
ZERO_FLAGS = {
    OUTSIDE: "non-minimum phase (|z| > 1)",
    UNIT_CIRCLE: "on the unit circle (a sampling or differentiating zero)",
}


def _c(v: complex) -> list[float]:
    return [float(np.real(v)), float(np.imag(v))]


@dataclass
class ChannelModal:
    """Modal content of one channel pair.

    Attributes
    ----------
    pair : str
        ``"<output>/<input>"``.
    modes : list of dict
        Per complex pair (sorted by frequency): ``freq_hz``, ``wn_rad_s``, ``damping_ratio``,
        ``pole_z``, ``pole_s`` (``[re, im]`` of the pole with positive imaginary part),
        ``residue_z``, ``residue_s`` (modal constant), ``freq_std_hz``, ``damping_std``
        (None without covariance), ``flags``.
    real_poles : list of dict
        ``pole_z``, ``tau_s`` (None when undefined), ``kind`` ("lag", "unstable", "integrator",
        "negative real"), ``flags``.
    poles_at_origin : int
        Poles at ``z = 0`` (pure delays of the transfer function in ``z``).
    zeros : list of dict
        ``zero_z``, ``magnitude``, ``magnitude_std`` (None without covariance),
        ``location`` ("inside", "unit_circle", "outside"), ``flags`` (finite zeros not at
        the origin).
    delay_samples : int
        Leading zero Markov parameters.
    delay_s : float
        ``delay_samples * ts``.
    flags : list of str
        Summary: unstable / marginal poles, integrators, non-minimum-phase zeros, poles with
        no continuous equivalent.
    """

    pair: str
    modes: list[dict] = field(default_factory=list)
    real_poles: list[dict] = field(default_factory=list)
    poles_at_origin: int = 0
    zeros: list[dict] = field(default_factory=list)
    delay_samples: int = 0
    delay_s: float = 0.0
    flags: list[str] = field(default_factory=list)

    @property
    def integrators(self) -> int:
        """Number of poles at ``z = 1``."""
        return sum(1 for p in self.real_poles if p["kind"] == "integrator")

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "pair": self.pair,
            "modes": self.modes,
            "real_poles": self.real_poles,
            "integrators": self.integrators,
            "poles_at_origin": self.poles_at_origin,
            "zeros": self.zeros,
            "delay_samples": self.delay_samples,
            "delay_s": self.delay_s,
            "flags": self.flags,
        }


@dataclass
class ModalReport:
    """Modal analysis of a model: one :class:`ChannelModal` per channel pair."""

    ts: float
    structure: str
    channels: dict[str, ChannelModal] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "ts": self.ts,
            "structure": self.structure,
            "channels": {k: v.to_dict() for k, v in self.channels.items()},
        }


def _trimmed_num(num: np.ndarray) -> tuple[np.ndarray, int]:
    """Numerator without leading (near-)zero coefficients, and how many were removed."""
    num = np.asarray(num, dtype=float)
    scale = np.max(np.abs(num)) if num.size else 0.0
    if scale == 0.0:
        return np.zeros(1), num.size
    nz = np.flatnonzero(np.abs(num) > ZERO_COEF_TOL * scale)
    return num[nz[0] :], int(nz[0])


def _split_roots(roots: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """(complex roots with Im > 0, real roots, count at the origin)."""
    roots = np.asarray(roots, dtype=complex)
    origin = np.abs(roots) <= ORIGIN_TOL
    rest = roots[~origin]
    is_cplx = np.abs(rest.imag) > COMPLEX_TOL * np.maximum(1.0, np.abs(rest))
    upper = rest[is_cplx & (rest.imag > 0)]
    real = np.real(rest[~is_cplx])
    return upper[np.argsort(np.abs(np.log(upper)))], np.sort(real)[::-1], int(origin.sum())


def _residue(num: np.ndarray, den: np.ndarray, p: complex) -> complex | None:
    dd = np.polyval(np.polyder(den), p)
    if abs(dd) <= np.finfo(float).eps * max(1.0, np.max(np.abs(den))):
        return None  # repeated pole
    return complex(np.polyval(num, p) / dd)


def _mode(num, den, p: complex, ts: float) -> dict:
    s, wn, zeta = frequency_damping(p, ts)
    r = _residue(num, den, p)
    flags = []
    if abs(p) > 1.0 + MARGINAL_TOL:
        flags.append("unstable (|z| > 1)")
    elif abs(abs(p) - 1.0) <= MARGINAL_TOL:
        flags.append("marginal (|z| = 1)")
    if r is None:
        flags.append("repeated pole: residue undefined")
    return {
        "freq_hz": float(wn / (2 * np.pi)),
        "wn_rad_s": float(wn),
        "damping_ratio": float(zeta),
        "pole_z": _c(p),
        "pole_s": _c(s),
        "residue_z": None if r is None else _c(r),
        "residue_s": None if r is None else _c(r * s / (p - 1.0)),
        "freq_std_hz": None,
        "damping_std": None,
        "flags": flags,
    }


def _real_pole(z: float, ts: float) -> dict:
    if abs(z - 1.0) <= MARGINAL_TOL:
        return {"pole_z": float(z), "tau_s": None, "kind": "integrator", "flags": ["marginal"]}
    if z < 0:
        return {
            "pole_z": float(z),
            "tau_s": None,
            "kind": "negative real",
            "flags": ["negative real pole: no continuous equivalent"]
            + (["unstable (|z| > 1)"] if z < -1.0 - MARGINAL_TOL else []),
        }
    tau = float(pole_modes(z, ts).tau_s)
    if z > 1.0:
        return {
            "pole_z": float(z),
            "tau_s": -tau,  # the growth time: a growing mode's time constant is negative
            "kind": "unstable",
            "flags": ["unstable (|z| > 1): tau_s is the growth time"],
        }
    return {"pole_z": float(z), "tau_s": tau, "kind": "lag", "flags": []}


def _pair_poles(model: Model, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    num, den = model.transfer(i, j)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def channel_modal(model: Model, i: int = 0, j: int = 0) -> ChannelModal:
    """Modal content of the pair ``y_i / u_j`` (modes without their uncertainty, zeros judged
    with theirs; see the module docstring).

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    i, j : int, optional
        Output and input index.

    Returns
    -------
    ChannelModal
    """
    num, den = _pair_poles(model, i, j)
    ts = model.ts
    _, delay = _trimmed_num(num)  # transfer() puts the nk delay zeros in front of B
    pair = f"{model.outputs[i].name}/{model.inputs[j].name}"
    upper, real, origin = _split_roots(np.roots(den) if den.size > 1 else np.zeros(0))
    out = ChannelModal(pair=pair, delay_samples=int(delay), delay_s=float(delay * ts))
    out.poles_at_origin = origin
    out.modes = [_mode(num, den, p, ts) for p in upper]
    out.real_poles = [_real_pole(z, ts) for z in real]
    for zc in classify_zeros(model, i, j):
        entry = zc.to_dict()
        entry["flags"] = [ZERO_FLAGS[zc.location]] if zc.location in ZERO_FLAGS else []
        out.zeros.append(entry)
    n_unst = sum(1 for m in out.modes if m["flags"] and m["flags"][0].startswith("unstable"))
    n_unst += sum(1 for p in out.real_poles if any(f.startswith("unstable") for f in p["flags"]))
    n_marg = sum(1 for m in out.modes if "marginal (|z| = 1)" in m["flags"])
    if n_unst:
        out.flags.append(f"{n_unst} unstable pole(s) or pole pair(s) (|z| > 1)")
    if n_marg:
        out.flags.append(f"{n_marg} marginal pole pair(s) on the unit circle")
    if out.integrators:
        out.flags.append(f"{out.integrators} integrator(s) (z = 1)")
    n_neg = sum(1 for p in out.real_poles if p["kind"] == "negative real")
    if n_neg:
        out.flags.append(f"{n_neg} negative real pole(s) with no continuous equivalent")
    n_nmp = sum(1 for z in out.zeros if z["flags"] and z["flags"][0].startswith("non-minimum"))
    if n_nmp:
        out.flags.append(f"{n_nmp} non-minimum-phase zero(s) (|z| > 1)")
    n_circle = sum(1 for z in out.zeros if z["location"] == UNIT_CIRCLE)
    if n_circle:
        out.flags.append(f"{n_circle} zero(s) {ZERO_FLAGS[UNIT_CIRCLE]}")
    return out


def _mode_uncertainty(model: Model, i: int, j: int, ch: ChannelModal) -> None:
    """Fill ``freq_std_hz`` and ``damping_std`` of each mode by the delta method."""
    if not ch.modes:
        return
    nominal = np.array([complex(*m["pole_z"]) for m in ch.modes])

    def fun(mdl: Model) -> np.ndarray:
        _, den = _pair_poles(mdl, i, j)
        roots = np.roots(den)
        out = []
        for p in nominal:
            q = roots[np.argmin(np.abs(roots - p))]
            _, wn, zeta = frequency_damping(complex(q.real, abs(q.imag)), model.ts)
            out += [wn / (2 * np.pi), zeta]
        return np.array(out)

    _, cov = delta_method(model, fun)
    if cov is None:
        return
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    for k, m in enumerate(ch.modes):
        m["freq_std_hz"] = float(std[2 * k])
        m["damping_std"] = float(std[2 * k + 1])


def modal_analysis(model: Model, uncertainty: bool = True) -> ModalReport:
    """Modal parameters of every channel pair of a model.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    uncertainty : bool, optional
        Add delta-method standard deviations of the modal frequencies and damping ratios
        (polynomial models with a covariance only).

    Returns
    -------
    ModalReport
        ``channels`` keyed ``"<output>/<input>"``.
    """
    report = ModalReport(ts=float(model.ts), structure=model.structure)
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            ch = channel_modal(model, i, j)
            if uncertainty:
                _mode_uncertainty(model, i, j, ch)
            report.channels[ch.pair] = ch
    return report
