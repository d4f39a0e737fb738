"""Impact-hammer processing: hits cut by a trigger, force and exponential windows, double-hit
and overload rejection, and H1/H2 with coherence averaged over the hits.

Steps (settings: :class:`sysdiag.frequency.config.ImpactConfig`)
-------------------------------------------------------------------
1. **Trigger.** The force crosses ``trigger`` times its largest magnitude upwards (a new
   crossing counts only after the force fell below half the level). Crossings closer than
   ``min_spacing_s`` belong to one hit; a hit of several crossings is a **double hit**.
2. **Records.** Each hit's record starts ``pretrigger`` samples before its trigger and holds
   ``record_samples`` samples (default: the shortest spacing of the hits, the last record
   bounded by the data's end). A record that runs past the end of the data, or holds the next
   hit's trigger, is rejected; so is one with a **clipped** channel (``overload_samples`` or
   more samples at the channel's largest magnitude in the record, the way a saturated ADC
   shows).
3. **Windows.** With ``offset = "pretrigger"`` each channel's mean over the pre-trigger
   samples is removed. The force window keeps the first ``force_window`` fraction of the
   record (at least the pulse and four samples after it) and zeroes the rest. The exponential
   window ``w(t) = exp(-t / tau)`` (``t`` from the trigger, ``w = exp_end`` at the record's
   end) multiplies force and responses alike, so the windowed FRF is exactly that of the
   impulse response times ``w``: every pole ``lambda`` moves to ``lambda - 1 / tau``.
   :func:`correct_exponential_damping` moves it back (``sigma_true = sigma_meas - 1/tau``).
4. **Averaging.** The FFT of each accepted hit's windowed record gives
   ``G_ff = mean |F|^2``, ``G_fx = mean conj(F) X``, ``G_xx = mean |X|^2`` (one-sided densities,
   ``2 / (fs L)``); ``H1 = G_fx / G_ff``, ``H2 = G_xx / conj(G_fx)`` and the coherence
   ``|G_fx|^2 / (G_ff G_xx)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sysdiag.errors import EstimationError, InputDataError

#: Samples the force window keeps after the end of the pulse at the least.
FORCE_TAIL = 4
#: Fraction of the trigger level below which the force must fall before a new crossing counts.
REARM = 0.5


@dataclass
class Hit:
    """One hit of an impact record.

    Attributes
    ----------
    trigger : int
        Sample of the trigger crossing.
    start, stop : int
        The record ``[start, stop)``.
    peak : float
        Largest force magnitude in the pulse.
    pulse_end : int
        First sample after the trigger below the trigger level.
    accepted : bool
    note : str or None
        Why it was rejected.
    crossings : list of int
        Trigger crossings of the hit (more than one: a double hit).
    """

    trigger: int
    start: int
    stop: int
    peak: float
    pulse_end: int
    accepted: bool = True
    note: str | None = None
    crossings: list = field(default_factory=list)

    def to_dict(self, ts: float) -> dict:
        """JSON-ready form with times in seconds."""
        return {
            "trigger_s": self.trigger * ts,
            "start": self.start,
            "stop": self.stop,
            "peak_force": self.peak,
            "accepted": self.accepted,
            "note": self.note,
        }


def trigger_crossings(force: np.ndarray, level: float) -> np.ndarray:
    """Samples where ``|force|`` rises through ``level`` (re-armed below ``REARM * level``)."""
    mag = np.abs(np.asarray(force, dtype=float))
    out = []
    armed = True
    above = mag >= level
    below = mag < REARM * level
    # a loop over the candidate samples only: crossings are few
    candidates = np.flatnonzero(above[1:] & ~above[:-1]) + 1
    if above[0]:
        candidates = np.concatenate([[0], candidates])
    last = -1
    rearm_at = np.flatnonzero(below)
    for c in candidates:
        if not armed:
            k = np.searchsorted(rearm_at, last)
            armed = k < rearm_at.size and rearm_at[k] < c
        if armed:
            out.append(int(c))
            last = int(c)
            armed = False
    return np.asarray(out, dtype=int)


def find_hits(force, ts: float, settings, n_samples: int | None = None) -> list[Hit]:
    """Cut a force record into hits (steps 1-2 of the module docstring, without overloads).

    Parameters
    ----------
    force : array_like, shape (n,)
    ts : float
        Sample time in s.
    settings : ImpactConfig
    n_samples : int, optional
        Record length (default ``settings.record_samples`` or the shortest hit spacing).

    Returns
    -------
    list of Hit
        In time order, rejected ones included with their note.

    Raises
    ------
    EstimationError
        No trigger crossing (a flat force).
    """
    f = np.asarray(force, dtype=float)
    peak = float(np.max(np.abs(f))) if f.size else 0.0
    if not peak > 0:
        raise EstimationError("the force record is zero: no hit to trigger on")
    level = settings.trigger * peak
    crossings = trigger_crossings(f, level)
    gap = max(1, int(round(settings.min_spacing_s / ts)))
    groups: list[list[int]] = []
    for c in crossings:
        if groups and c - groups[-1][-1] < gap:
            groups[-1].append(int(c))
        else:
            groups.append([int(c)])
    triggers = [g[0] for g in groups]
    pre = settings.pretrigger
    length = n_samples or settings.record_samples
    if length is None:
        spacings = np.diff(triggers)
        length = int(spacings.min()) if spacings.size else f.size - max(triggers[0] - pre, 0)
    hits = []
    mag = np.abs(f)
    for k, g in enumerate(groups):
        t0 = g[0]
        ends = np.flatnonzero(mag[t0:] < level)
        pulse_end = t0 + (int(ends[0]) if ends.size else f.size - t0)
        start = t0 - pre
        hit = Hit(t0, start, start + length, float(mag[t0:pulse_end].max()), pulse_end, crossings=g)
        if len(g) > 1:
            dt_ms = (g[1] - g[0]) * ts * 1e3
            hit.accepted, hit.note = (
                False,
                f"double hit: a second pulse {dt_ms:.3g} ms after the first",
            )
        elif start < 0:
            hit.accepted, hit.note = False, f"only {t0} of the {pre} pre-trigger samples recorded"
        elif hit.stop > f.size:
            hit.accepted, hit.note = (
                False,
                (f"the record ends {f.size - t0} samples after the trigger, {length - pre} needed"),
            )
        elif k + 1 < len(triggers) and triggers[k + 1] < hit.stop:
            hit.accepted, hit.note = False, "the next hit falls inside its record"
        hits.append(hit)
    return hits


def clipped(x: np.ndarray, min_samples: int) -> bool:
    """Whether ``min_samples`` or more samples sit at the record's largest magnitude."""
    mag = np.abs(np.asarray(x, dtype=float))
    top = mag.max() if mag.size else 0.0
    return bool(top > 0 and np.count_nonzero(mag >= top * (1 - 1e-12)) >= min_samples)


def exponential_tau(length: int, pretrigger: int, ts: float, exp_end: float) -> float | None:
    """Time constant in s of the exponential window (None for ``exp_end = 1``: no window)."""
    if exp_end >= 1.0:
        return None
    return (length - 1 - pretrigger) * ts / math.log(1.0 / exp_end)


def hit_windows(length: int, pretrigger: int, pulse_len: int, ts: float, settings):
    """(force window, exponential window, tau) of a hit record of ``length`` samples."""
    keep = max(int(settings.force_window * length), pretrigger + pulse_len + FORCE_TAIL)
    w_force = np.zeros(length)
    w_force[: min(keep, length)] = 1.0
    tau = exponential_tau(length, pretrigger, ts, settings.exp_end)
    w_exp = np.ones(length)
    if tau is not None:
        t = (np.arange(length) - pretrigger) * ts
        w_exp = np.where(t > 0, np.exp(-np.clip(t, 0, None) / tau), 1.0)
    return w_force, w_exp, tau


@dataclass
class ImpactSpectra:
    """Averaged spectra of the accepted hits.

    Attributes
    ----------
    freq_hz : ndarray, shape (n,)
    g_ff : ndarray, shape (n,)
        Force auto spectral density.
    g_xx : ndarray, shape (n, ny)
        Response auto spectral densities.
    g_fx : ndarray of complex, shape (n, ny)
        Cross spectral densities ``mean conj(F) X``.
    n_hits : int
    tau : float or None
        Exponential window time constant in s.
    """

    freq_hz: np.ndarray
    g_ff: np.ndarray
    g_xx: np.ndarray
    g_fx: np.ndarray
    n_hits: int
    tau: float | None

    def h1(self) -> np.ndarray:
        """``G_fx / G_ff``, shape (n, ny)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.g_fx / self.g_ff[:, None]

    def h2(self) -> np.ndarray:
        """``G_xx / conj(G_fx)``, shape (n, ny)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.g_xx / np.conj(self.g_fx)

    def coherence(self) -> np.ndarray:
        """``|G_fx|^2 / (G_ff G_xx)``, shape (n, ny), in [0, 1]."""
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.abs(self.g_fx) ** 2 / (self.g_ff[:, None] * self.g_xx)
        return np.clip(np.nan_to_num(c, nan=0.0), 0.0, 1.0)


def average_hits(
    force_hits, response_hits, ts: float, pretrigger: int, pulse_lens, settings
) -> ImpactSpectra:
    """Window and average hit records (steps 3-4 of the module docstring).

    Parameters
    ----------
    force_hits : array_like, shape (n_hits, L)
    response_hits : array_like, shape (n_hits, L, ny)
    ts : float
    pretrigger : int
        Samples before the trigger in each record.
    pulse_lens : sequence of int
        Samples from the trigger to the end of each pulse.
    settings : ImpactConfig

    Returns
    -------
    ImpactSpectra
    """
    F = np.asarray(force_hits, dtype=float)
    X = np.asarray(response_hits, dtype=float)
    if X.ndim == 2:
        X = X[:, :, None]
    n_hits, length = F.shape
    scale = np.full(length // 2 + 1, 2.0 / (length / ts))
    scale[0] /= 2
    if length % 2 == 0:
        scale[-1] /= 2
    g_ff = np.zeros(length // 2 + 1)
    g_xx = np.zeros((length // 2 + 1, X.shape[2]))
    g_fx = np.zeros((length // 2 + 1, X.shape[2]), dtype=complex)
    tau = None
    for k in range(n_hits):
        f, x = F[k].copy(), X[k].copy()
        if settings.offset == "pretrigger" and pretrigger > 0:
            f -= f[:pretrigger].mean()
            x -= x[:pretrigger].mean(axis=0)
        w_force, w_exp, tau = hit_windows(length, pretrigger, int(pulse_lens[k]), ts, settings)
        fw = np.fft.rfft(f * w_force * w_exp)
        xw = np.fft.rfft(x * w_exp[:, None], axis=0)
        g_ff += np.abs(fw) ** 2
        g_xx += np.abs(xw) ** 2
        g_fx += np.conj(fw)[:, None] * xw
    norm = scale / n_hits
    return ImpactSpectra(
        freq_hz=np.fft.rfftfreq(length, ts),
        g_ff=g_ff * norm,
        g_xx=g_xx * norm[:, None],
        g_fx=g_fx * norm[:, None],
        n_hits=n_hits,
        tau=tau,
    )


@dataclass
class ImpactResult:
    """Outcome of :func:`impact_estimate`: the spectra and every hit with its fate."""

    spectra: ImpactSpectra
    hits: list[Hit]
    ts: float

    @property
    def notes(self) -> list[str]:
        """One line per rejected hit."""
        return [
            f"hit {k + 1} at {h.trigger * self.ts:.4g} s rejected: {h.note}"
            for k, h in enumerate(self.hits)
            if not h.accepted
        ]


def impact_estimate(force, responses, ts: float, settings) -> ImpactResult:
    """Hits found, checked, windowed and averaged into spectra.

    Parameters
    ----------
    force : array_like, shape (n,)
        Hammer force.
    responses : array_like, shape (n, ny)
        Responses.
    ts : float
        Sample time in s.
    settings : ImpactConfig

    Returns
    -------
    ImpactResult

    Raises
    ------
    InputDataError
        Force and responses of different lengths.
    EstimationError
        No hit, or every hit rejected (the notes say why).
    """
    f = np.asarray(force, dtype=float).ravel()
    x = np.asarray(responses, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if x.shape[0] != f.size:
        raise InputDataError(f"force has {f.size} samples, the responses {x.shape[0]}")
    hits = find_hits(f, ts, settings)
    for h in hits:
        if not h.accepted:
            continue
        for name, sig in (
            ("force", f),
            *((f"response {i + 1}", x[:, i]) for i in range(x.shape[1])),
        ):
            if clipped(sig[h.start : h.stop], settings.overload_samples):
                h.accepted, h.note = False, f"overload: the {name} is clipped"
                break
    good = [h for h in hits if h.accepted]
    if not good:
        first = hits[0]
        raise EstimationError(
            f"no usable hit among the {len(hits)} found (the first: {first.note})",
            hint="check bode.impact.trigger, pretrigger and record_samples",
        )
    F = np.stack([f[h.start : h.stop] for h in good])
    X = np.stack([x[h.start : h.stop] for h in good])
    pulses = [h.pulse_end - h.trigger for h in good]
    spectra = average_hits(F, X, ts, settings.pretrigger, pulses, settings)
    return ImpactResult(spectra, hits, ts)


def correct_exponential_damping(fn_hz, zeta, tau: float | None):
    """Natural frequency and damping ratio with the exponential window's damping removed.

    The window moves each pole ``lambda = -zeta wn + j wn sqrt(1 - zeta^2)`` by ``-1/tau``;
    this moves it back and recomputes ``fn = |lambda| / 2 pi`` and ``zeta = -Re lambda / |lambda|``.

    Parameters
    ----------
    fn_hz, zeta : float or array_like
        As measured on the windowed FRF.
    tau : float or None
        Window time constant in s (None: returned unchanged).

    Returns
    -------
    (fn_hz, zeta)
        Floats or arrays like the input.
    """
    if tau is None:
        return fn_hz, zeta
    wn = 2 * np.pi * np.asarray(fn_hz, dtype=float)
    z = np.asarray(zeta, dtype=float)
    lam = -z * wn + 1j * wn * np.sqrt(np.clip(1 - z**2, 0, None)) + 1.0 / tau
    fn_c = np.abs(lam) / (2 * np.pi)
    zeta_c = -lam.real / np.abs(lam)
    if np.ndim(fn_hz) == 0:
        return float(fn_c), float(zeta_c)
    return fn_c, zeta_c


def impact_response(data, settings, estimator: str = "h1"):
    """The impact estimate of a dataset: its first input the hammer force, its outputs the
    responses.

    Parameters
    ----------
    data : IOData
        A record of several hits.
    settings : ImpactConfig
    estimator : {"h1", "h2"}

    Returns
    -------
    (FrequencyResponse, ImpactResult, dict)
        The response (``method`` ``"impact"``; ``info``: ``estimator``, ``form`` from the
        outputs' quantity, ``exp_window_tau_s``, ``hits`` found and accepted, ``notes``), the
        hit-by-hit result and the auto spectra per channel column (force, then responses).

    Raises
    ------
    InputDataError
        A dataset without an input (the force).
    EstimationError
        No usable hit.
    """
    from sysdiag.frequency.forms import QUANTITY_FORM
    from sysdiag.frequency.response import FrequencyResponse

    if data.u.shape[1] < 1:
        raise InputDataError("the impact method needs the hammer force as the dataset's input")
    result = impact_estimate(data.u[:, 0], data.y, data.ts, settings)
    sp = result.spectra
    h = sp.h1() if estimator == "h1" else sp.h2()
    ny = data.y.shape[1]
    forms = {QUANTITY_FORM.get(c.quantity) for c in data.outputs}
    force_col = data.inputs[0].column
    out_cols = [c.column for c in data.outputs]
    info = {
        "estimator": estimator,
        "form": forms.pop() if len(forms) == 1 else None,
        "exp_window_tau_s": sp.tau,
        "record_samples": next(h.stop - h.start for h in result.hits if h.accepted),
        "hits_found": len(result.hits),
        "hits_used": sp.n_hits,
        "notes": result.notes,
        "settings": settings.model_dump(),
    }
    coh = sp.coherence()
    fr = FrequencyResponse(
        freq_hz=sp.freq_hz,
        response=np.nan_to_num(h, nan=0.0).reshape(-1, ny, 1),
        method="impact",
        inputs=[force_col],
        outputs=out_cols,
        coherence=coh.reshape(-1, ny, 1),
        multiple_coherence=coh,
        n_averages=float(sp.n_hits),
        ts=data.ts,
        info=info,
    )
    spectra = {force_col: sp.g_ff, **{c: sp.g_xx[:, i] for i, c in enumerate(out_cols)}}
    return fr, result, spectra


def correct_selected_modes(selected: list[dict], tau: float | None) -> list[dict]:
    """LSCF's selected modes with the exponential window's damping removed
    (:func:`correct_exponential_damping`); the windowed values kept as
    ``windowed_freq_hz`` and ``windowed_damping_ratio``."""
    if tau is None:
        return selected
    out = []
    for m in selected:
        fn, zeta = correct_exponential_damping(m["freq_hz"], m["damping_ratio"], tau)
        out.append(
            {
                **m,
                "freq_hz": fn,
                "damping_ratio": zeta,
                "windowed_freq_hz": m["freq_hz"],
                "windowed_damping_ratio": m["damping_ratio"],
                "exp_window_tau_s": tau,
            }
        )
    return out
