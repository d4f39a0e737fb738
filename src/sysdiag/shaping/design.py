"""Command shapers designed from a model's modes: Butterworth filters, notches, impulse shapers.

Filters (``scipy.signal`` digital designs at the model's sample time): ``lowpass`` and
``bandstop`` Butterworth of any order (the twin-rotor paper's two), ``notch``
(``iirnotch``, quality factor ``q``) at each target mode, cascaded.

Impulse shapers (Singer and Seering 1990) for a mode ``s = -zeta wn + j wd``, with
``K = exp(-zeta pi / sqrt(1 - zeta^2))`` and the damped period ``Td = 2 pi / wd``:

* ZV, ZVD, ZVDD: ``n = 1, 2, 3`` convolved ZVs, amplitudes ``C(n, i) K^i / (1 + K)^n`` at
  ``i Td / 2``, so they last ``Td / 2``, ``Td``, ``3 Td / 2``;
* EI (extra insensitive, tolerance ``vtol``): three impulses solved so that the residual
  vibration is ``vtol`` at the design frequency with zero slope there and vanishes at two
  frequencies on either side (undamped: ``(1 + V) / 4, (1 - V) / 2, (1 + V) / 4`` at ``0,
  Td / 2, Td``).

The residual vibration of a mode with pole ``s'`` is Singer and Seering's ``V = exp(Re(s')
t_N) |sum A_i exp(-s' t_i)|`` (:func:`theory_residual`): the vibration amplitude when the
shaped command has finished moving, in parts of an unshaped impulse's at the end of its own.

Digital realisation: each impulse at ``t = (m + a) ts`` is split between samples ``m`` and
``m + 1`` as ``(1 - a, a)``; the taps ``m - 1, m, m + 1`` of every impulse are then corrected
by the least change (sum one, non-negative where the active set allows) that makes the shaper
vanish exactly at the discrete pole ``p = exp(s ts)`` (with multiplicity 1, 2, 3 for ZV, ZVD,
ZVDD) or, for EI, at its two zero-vibration poles. A triple zero does not always admit
non-negative taps on that grid: the twin rotor's ZVDD at ``ts = 0.2 s`` keeps one tap of
-0.06 % (``params["min_tap"]`` reports the smallest tap). The
digital shaper is at most one sample longer than the continuous one. Several modes: the
single-mode shapers are convolved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sysdiag.errors import ConfigError, EstimationError
from sysdiag.shaping.config import IMPULSE_TYPES, ShaperSpec

#: Amplitude change below which a correction counts as converged, and the residual of the
#: exact-zero constraints accepted from the non-negative correction.
TAP_TOL = 1e-12
CONSTRAINT_TOL = 1e-9
#: EI solve: acceptable residual of its six conditions.
EI_TOL = 1e-8
#: ZV family sizes.
ZV_ORDER = {"zv": 1, "zvd": 2, "zvdd": 3}


@dataclass(frozen=True)
class TargetMode:
    """A mode a shaper is designed for: frequency (Hz), damping ratio, 1-based model index."""

    freq_hz: float
    damping_ratio: float
    index: int | None = None

    @property
    def s(self) -> complex:
        """Continuous pole ``-zeta wn + j wn sqrt(1 - zeta^2)``."""
        wn = 2 * math.pi * self.freq_hz
        z = self.damping_ratio
        return complex(-z * wn, wn * math.sqrt(1.0 - z * z))

    def damped_period(self) -> float:
        """``Td = 2 pi / wd`` in seconds."""
        return 2 * math.pi / self.s.imag

    def to_dict(self) -> dict:
        return {"freq_hz": self.freq_hz, "damping_ratio": self.damping_ratio, "index": self.index}


@dataclass
class Shaper:
    """A designed shaper: a digital filter ``B(q^-1) / A(q^-1)`` with unit static gain.

    Attributes
    ----------
    label, kind : str
        Name and type (``lowpass``, ..., ``ei``).
    ts : float
        Sample time (s).
    b, a : ndarray
        Numerator and denominator in ``q^-1`` (``a = [1]`` for impulse shapers).
    sos : ndarray, optional
        Second-order sections of an IIR design (used for filtering).
    modes : list of TargetMode
        Target modes (impulse shapers and notches).
    impulses : list of (float, float)
        The continuous impulse sequence ``(t_i, A_i)`` (impulse shapers).
    params : dict
        Design parameters for the report.
    """

    label: str
    kind: str
    ts: float
    b: np.ndarray
    a: np.ndarray
    sos: np.ndarray | None = None
    modes: list[TargetMode] = field(default_factory=list)
    impulses: list[tuple[float, float]] = field(default_factory=list)
    params: dict = field(default_factory=dict)

    @property
    def is_fir(self) -> bool:
        """True for impulse shapers (finite duration)."""
        return self.sos is None and self.a.size == 1

    @property
    def duration_s(self) -> float | None:
        """Length of the digital impulse sequence (FIR), None for IIR filters."""
        return (self.b.size - 1) * self.ts if self.is_fir else None

    @property
    def theory_duration_s(self) -> float | None:
        """Time of the last continuous impulse (impulse shapers)."""
        return self.impulses[-1][0] if self.impulses else None

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Shape a command: ``u[0] + filter(u - u[0])`` from rest."""
        from scipy import signal

        u = np.asarray(u, dtype=float)
        dev = u - u[0]
        out = (
            signal.sosfilt(self.sos, dev)
            if self.sos is not None
            else signal.lfilter(self.b, self.a, dev)
        )
        return u[0] + out

    def response(self, z) -> np.ndarray:
        """``H(z)`` at complex points ``z``."""
        z = np.asarray(z, dtype=complex)
        if self.sos is not None:
            zi = 1.0 / z
            out = np.ones_like(z)
            for s in self.sos:
                out = out * (s[0] + s[1] * zi + s[2] * zi**2) / (s[3] + s[4] * zi + s[5] * zi**2)
            return out
        return np.polyval(self.b[::-1], 1.0 / z) / np.polyval(self.a[::-1], 1.0 / z)

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "type": self.kind,
            "params": self.params,
            "modes": [m.to_dict() for m in self.modes],
            "impulses": [{"t_s": t, "amplitude": a} for t, a in self.impulses],
            "taps": self.b if self.is_fir else None,
            "b": None if self.is_fir else self.b,
            "a": None if self.is_fir else self.a,
            "duration_s": self.duration_s,
            "theory_duration_s": self.theory_duration_s,
        }


def _nyquist_check(where: str, f: float, ts: float) -> None:
    if f >= 0.5 / ts:
        raise ConfigError(
            f"{where}: {f:g} Hz is at or above the Nyquist frequency {0.5 / ts:g} Hz",
            hint="lower the frequency or sample faster",
        )


def match_modes(
    spec: ShaperSpec, modes: list[TargetMode], ts: float, mode_tol: float, where: str
) -> list[TargetMode]:
    """The target modes of a shaper: by index, matched frequency, or given with damping.

    Raises
    ------
    ConfigError
        A mode the model lacks, a frequency above Nyquist, or a model without modes.
    """
    known = ", ".join(f"{m.freq_hz:.4g} Hz" for m in modes) or "none"
    if spec.damping_ratio is not None:
        for f in spec.freq_hz:
            _nyquist_check(f"{where}.freq_hz", f, ts)
        return [TargetMode(f, z) for f, z in zip(spec.freq_hz, spec.damping_ratio, strict=True)]
    if spec.modes is not None:
        bad = [i for i in spec.modes if i > len(modes)]
        if bad:
            raise ConfigError(
                f"{where}.modes: the model has {len(modes)} mode(s) ({known}); "
                f"there is no mode {bad[0]}",
                hint="list the model's modes with `sysdiag extract-params` or give freq_hz",
            )
        return [modes[i - 1] for i in spec.modes]
    if spec.freq_hz is not None:
        out = []
        for f in spec.freq_hz:
            _nyquist_check(f"{where}.freq_hz", f, ts)
            near = [m for m in modes if abs(m.freq_hz - f) <= mode_tol * f]
            if not near:
                raise ConfigError(
                    f"{where}.freq_hz: the model has no mode within {100 * mode_tol:g} % of "
                    f"{f:g} Hz (modes: {known})",
                    hint="give damping_ratio too to design for a mode outside the model",
                )
            out.append(min(near, key=lambda m: abs(m.freq_hz - f)))
        return out
    if not modes:
        raise ConfigError(
            f"{where}: the model has no oscillatory mode to shape for",
            hint="give freq_hz and damping_ratio",
        )
    return list(modes)


def zv_family(mode: TargetMode, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Impulse times and amplitudes of the ZV (n=1), ZVD (2) or ZVDD (3) shaper."""
    k = math.exp(-mode.damping_ratio * math.pi / math.sqrt(1.0 - mode.damping_ratio**2))
    amp = np.array([math.comb(n, i) * k**i for i in range(n + 1)])
    return np.arange(n + 1) * mode.damped_period() / 2.0, amp / amp.sum()


def theory_residual(times, amps, s) -> np.ndarray:
    """Singer and Seering's residual ``V = exp(Re(s) t_N) |sum A_i exp(-s t_i)|`` at poles s."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    t, a = np.asarray(times, dtype=float), np.asarray(amps, dtype=float)
    return np.exp(s.real * t[-1]) * np.abs(np.exp(-np.outer(s, t)) @ a)


def ei_shaper(mode: TargetMode, vtol: float) -> tuple[np.ndarray, np.ndarray, tuple]:
    """EI shaper: times, amplitudes and the frequency ratios of its two zero-vibration points.

    Raises
    ------
    EstimationError
        The six conditions could not be solved.
    """
    from scipy import optimize

    s, td = mode.s, mode.damped_period()

    def conds(x):
        a1, a2, t2, t3, rlo, rhi = x
        t, a = np.array([0.0, t2, t3]), np.array([a1, a2, 1.0 - a1 - a2])
        h = 1e-6
        v = theory_residual(t, a, [s, s * (1 + h), s * (1 - h)])
        lo, hi = np.exp(-np.outer([s * rlo, s * rhi], t)) @ a
        return [v[0] - vtol, (v[1] - v[2]) / (2 * h), lo.real, lo.imag, hi.real, hi.imag]

    x0 = [(1 + vtol) / 4, (1 - vtol) / 2, td / 2, td, 0.9, 1.1]
    x, info, ier, msg = optimize.fsolve(conds, x0, full_output=True)
    if ier != 1 or np.max(np.abs(conds(x))) > EI_TOL:
        raise EstimationError(f"EI shaper for {mode.freq_hz:.4g} Hz: no solution ({msg})")
    a1, a2, t2, t3, rlo, rhi = x
    return np.array([0.0, t2, t3]), np.array([a1, a2, 1.0 - a1 - a2]), (rlo, rhi)


def digital_taps(times, amps, zeros: list[tuple[complex, int]], ts: float) -> np.ndarray:
    """Taps of a continuous impulse sequence on the sample grid (module docstring).

    Parameters
    ----------
    times, amps : array_like
        The continuous impulses.
    zeros : list of (complex, int)
        Discrete poles where the shaper must vanish, with multiplicity.
    ts : float
        Sample time.
    """
    k = np.asarray(times, dtype=float) / ts
    fl = np.floor(k + 1e-12).astype(int)
    frac = np.clip(k - fl, 0.0, 1.0)
    n = int(fl.max()) + 2
    a0 = np.zeros(n)
    np.add.at(a0, fl, np.asarray(amps) * (1 - frac))
    np.add.at(a0, fl + 1, np.asarray(amps) * frac)
    free = np.zeros(n, dtype=bool)
    for lo in (fl - 1, fl, fl + 1):  # the two neighbours and the sample before
        free[np.clip(lo, 0, n - 1)] = True
    taps = np.arange(n, dtype=float)
    rows, rhs = [np.ones(n)], [1.0]
    for p, mult in zeros:
        for m in range(mult):
            v = taps**m * np.power(complex(p), -taps)
            rows += [v.real, v.imag]
            rhs += [0.0, 0.0]
    c, d = np.array(rows)[:, free], np.array(rhs)
    x = _least_change(c, d, a0[free])
    out = np.zeros(n)
    out[free] = x
    last = np.flatnonzero(np.abs(out) > TAP_TOL)
    return out[: last[-1] + 1]


def _least_change(c: np.ndarray, d: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """``argmin |x - x0|`` subject to ``c x = d``, made non-negative where it can be.

    Active set: while a tap is negative, the most negative one is fixed at zero and the
    least change solved again, as long as the constraints can still be met exactly; the last
    solution that meets them is returned (a non-negative one when the set allows it).
    """
    zero = np.zeros(x0.size, dtype=bool)
    best = x0
    for _ in range(x0.size):
        keep = ~zero
        ck = c[:, keep]
        xk = x0[keep] + np.linalg.lstsq(ck, d - ck @ x0[keep], rcond=None)[0]
        if np.max(np.abs(ck @ xk - d)) > CONSTRAINT_TOL:
            break
        best = np.zeros(x0.size)
        best[keep] = xk
        if np.all(best >= -TAP_TOL):
            return np.clip(best, 0.0, None)
        zero[int(np.argmin(np.where(keep, best, np.inf)))] = True
    return best


def _single_impulse(kind: str, mode: TargetMode, vtol: float, ts: float):
    p = complex(np.exp(mode.s * ts))
    if kind == "ei":
        t, a, (rlo, rhi) = ei_shaper(mode, vtol)
        zeros = [(complex(np.exp(mode.s * rlo * ts)), 1), (complex(np.exp(mode.s * rhi * ts)), 1)]
    else:
        t, a = zv_family(mode, ZV_ORDER[kind])
        zeros = [(p, ZV_ORDER[kind])]
    return t, a, digital_taps(t, a, zeros, ts)


def _convolve_impulses(seqs):
    t, a = np.zeros(1), np.ones(1)
    for ti, ai in seqs:
        t = (t[:, None] + ti[None, :]).ravel()
        a = (a[:, None] * ai[None, :]).ravel()
    order = np.argsort(t, kind="stable")
    return list(zip(t[order].tolist(), a[order].tolist(), strict=True))


def design(
    spec: ShaperSpec,
    modes: list[TargetMode],
    ts: float,
    mode_tol: float = 0.1,
    where: str = "shape.shapers",
) -> Shaper:
    """Design one shaper from its spec and the model's modes (module docstring)."""
    from scipy import signal

    fs = 1.0 / ts
    label, kind = spec.name, spec.type
    if kind == "lowpass":
        _nyquist_check(f"{where}.cutoff_hz", spec.cutoff_hz, ts)
        sos = signal.butter(spec.order, spec.cutoff_hz, fs=fs, output="sos")
        params = {"order": spec.order, "cutoff_hz": spec.cutoff_hz}
        return _iir(label, kind, ts, sos, [], params)
    if kind == "bandstop":
        _nyquist_check(f"{where}.band_hz", spec.band_hz[1], ts)
        sos = signal.butter(spec.order, list(spec.band_hz), btype="bandstop", fs=fs, output="sos")
        params = {"order": spec.order, "band_hz": list(spec.band_hz)}
        return _iir(label, kind, ts, sos, [], params)
    targets = match_modes(spec, modes, ts, mode_tol, where)
    if kind == "notch":
        secs = [np.concatenate(signal.iirnotch(m.freq_hz, spec.q, fs=fs)) for m in targets]
        return _iir(label, kind, ts, np.array(secs), targets, {"q": spec.q})
    taps, seqs = np.ones(1), []
    for m in targets:
        t, a, d = _single_impulse(kind, m, spec.vtol, ts)
        seqs.append((t, a))
        taps = np.convolve(taps, d)
    params = {"vtol": spec.vtol} if kind == "ei" else {}
    params["min_tap"] = float(taps.min())
    return Shaper(
        label, kind, ts, taps, np.ones(1), None, targets, _convolve_impulses(seqs), params
    )


def _iir(label, kind, ts, sos, targets, params) -> Shaper:
    from scipy import signal

    b, a = signal.sos2tf(sos)
    return Shaper(label, kind, ts, b, a, np.asarray(sos, dtype=float), list(targets), [], params)


def theory_added_time(kind: str, mode: TargetMode) -> float | None:
    """The textbook added move time of an impulse shaper for one mode: ``Td / 2`` (ZV),
    ``Td`` (ZVD, EI), ``3 Td / 2`` (ZVDD); None for filters."""
    if kind not in IMPULSE_TYPES:
        return None
    return {"zv": 0.5, "zvd": 1.0, "ei": 1.0, "zvdd": 1.5}[kind] * mode.damped_period()


def undamped_residual(kind: str, ratio, vtol: float = 0.05) -> np.ndarray:
    """Closed-form residual of the undamped-mode shaper at ``w / w_design = ratio``: ZV
    ``|cos(pi r / 2)|``, ZVD its square, ZVDD its cube, EI ``|(1 + V) / 2 cos(pi r) + (1 - V)
    / 2|``."""
    r = np.asarray(ratio, dtype=float)
    c = np.abs(np.cos(np.pi * r / 2))
    if kind == "ei":
        return np.abs((1 + vtol) / 2 * np.cos(np.pi * r) + (1 - vtol) / 2)
    return c ** ZV_ORDER[kind]
