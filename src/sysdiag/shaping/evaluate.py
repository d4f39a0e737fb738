"""Judging shaped commands: each one simulated through the model beside the unshaped command.

Per shaper the report gives, for the unshaped and the shaped command through the model's
first input -> first output channel:

* the attenuation ``20 log10(|dY_u(f)| / |dY_s(f)|)`` of the response spectrum at each report
  frequency (the DTFT of the response's first difference over the whole run, which has decayed:
  the same ratio as the spectra of the responses themselves, and defined for a step too);
* the residual vibration of each model mode, in percent of the unshaped command's: the
  amplitude of the mode's modal coordinate ``xi[k+1] = p xi[k] + u[k]`` about its equilibrium
  ``u[k] / (1 - p)`` at the sample where each command has finished moving (Singer and
  Seering's definition, see :mod:`sysdiag.shaping.design`; the modal coordinate is the plant's own
  state in modal form, the residue cancels in the ratio);
* the move time (from the unshaped command's start to the end of the move: the first sample
  after which the command stays within ``move_tol`` of its largest excursion from its final
  value), the added move time, the settling time (the response within ``settle_tol`` of the
  unshaped response's largest excursion from the final value) and the added settling time;
* the robustness curve of each target mode: the mode of the true plant moved to ``(1 + e)``
  times its frequency at the same damping ratio (its continuous-equivalent pole ``s`` becomes
  ``(1 + e) s``, the discrete pole ``exp((1 + e) s ts)``), the residual of the shaped command
  in percent of the unshaped one's on that plant, for ``|e| <= span``, with the continuous
  theory beside it (impulse shapers).

The move time is read off the command, so a band-stop's ringing counts: on the eq. 11 model
the paper's band-stop (0.2-0.4 Hz) moves faster than its low-pass (0.1 Hz) for a doublet whose
energy lies mostly above the stop band (1 s wide: 14.4 s against 15.4 s), but slower for the
2 s doublet of configs/trms.yaml, whose energy it rings out of (21.0 s against 16.8 s).

The report frequencies are the model's modes followed by the largest other peaks of the
unshaped response's spectrum (prominence at least ``peak_prominence_db``), ``report_modes`` in
all: the eq. 11 twin-rotor model has one complex pole pair, so its "second mode" is the second
peak of the response spectrum, as the paper read its modes off the response's PSD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sysdiag.model.poles import slowest_time_constant
from sysdiag.shaping.config import ShapeConfig
from sysdiag.shaping.design import Shaper, TargetMode, theory_residual, undamped_residual

#: Smallest zero-padded FFT length of the spectrum searched for the response's peaks (at least
#: eight times the record).
PEAK_GRID = 16384
#: Frequencies of the response spectra of :func:`response_spectra` (the plots').
SPECTRUM_POINTS = 2000
#: Largest number of complex values of the block temporaries of :func:`spectrum`.
SPECTRUM_BLOCK_ELEMENTS = 1 << 18


@dataclass
class Plant:
    """The model's first channel pair as ``(num, den)`` in ``q^-1`` with its modes."""

    num: np.ndarray
    den: np.ndarray
    ts: float
    modes: list[TargetMode]

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Response from rest."""
        from scipy import signal

        return signal.lfilter(self.num, self.den, u)

    def final_value(self, u_final: float) -> float:
        """Static response to a constant ``u_final`` (0 for a doublet; last sample if the
        plant has an integrator)."""
        d = float(np.sum(self.den))
        return math.nan if d == 0 else float(np.sum(self.num)) / d * u_final

    def slow_time(self) -> float:
        """Time constant (s) of the slowest decaying pole."""
        return slowest_time_constant(np.roots(self.den) if self.den.size > 1 else [], self.ts)


def modal_coordinate(pole: complex, u: np.ndarray) -> np.ndarray:
    """``xi[k] - u[k] / (1 - p)`` with ``xi[k+1] = p xi[k] + u[k]``, ``xi[0] = 0``."""
    from scipy import signal

    xi = signal.lfilter([0.0, 1.0], [1.0, -complex(pole)], np.asarray(u, dtype=complex))
    return xi - u / (1.0 - pole)


def move_window(u: np.ndarray, tol: float) -> tuple[int, int]:
    """``(start, end)`` samples of a command's move: first sample off its initial value and
    first sample after which it stays within ``tol`` of its largest excursion from the end."""
    dev0 = np.abs(u - u[0])
    start = int(np.argmax(dev0 > 0)) if np.any(dev0 > 0) else 0
    dev = np.abs(u - u[-1])
    out = np.flatnonzero(dev > tol * dev.max()) if dev.max() > 0 else np.zeros(0, int)
    return start, (int(out[-1]) + 1 if out.size else start)


def settle_index(y: np.ndarray, final: float, band: float) -> int:
    """First sample after which ``|y - final| <= band``."""
    out = np.flatnonzero(np.abs(y - final) > band)
    return int(out[-1]) + 1 if out.size else 0


def spectrum(y: np.ndarray, f_hz, ts: float) -> np.ndarray:
    """``|sum_k dy[k] exp(-j 2 pi f k ts)|`` at frequencies ``f_hz``.

    Summed over blocks of samples, so that no (frequencies x samples) matrix is formed: the
    largest temporary holds about :data:`SPECTRUM_BLOCK_ELEMENTS` complex values.
    """
    y = np.asarray(y, dtype=float)
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    step = max(1, SPECTRUM_BLOCK_ELEMENTS // max(f.size, 1))
    out = np.zeros(f.size, dtype=complex)
    prev = 0.0
    for k0 in range(0, y.size, step):
        block = y[k0 : k0 + step]
        dy = np.diff(block, prepend=prev)
        prev = block[-1]
        k = np.arange(k0, k0 + block.size)
        out += np.exp(-2j * np.pi * np.outer(f, k) * ts) @ dy
    return np.abs(out)


def grid_spectrum(y: np.ndarray, n_points: int) -> np.ndarray:
    """:func:`spectrum` on ``f_j = j / (2 n_points ts)``, ``j = 1 .. n_points`` (up to Nyquist).

    With ``z_j = exp(-j 2 pi f_j ts)`` the sum is ``(1 - z_j) Y_j + y[N-1] z_j^N``, and ``Y_j``,
    the DTFT of ``y`` there, is the DFT of ``y`` folded onto ``2 n_points`` samples: one FFT of
    ``2 n_points`` points, no temporary of the record's length.
    """
    y = np.asarray(y, dtype=float)
    m = 2 * int(n_points)
    whole = y.size - y.size % m
    folded = y[:whole].reshape(-1, m).sum(axis=0) if whole else np.zeros(m)
    folded[: y.size - whole] += y[whole:]
    j = np.arange(1, n_points + 1)
    z = np.exp(-2j * np.pi * j / m)
    z_n = np.exp(-2j * np.pi * ((j * (y.size % m)) % m) / m)
    return np.abs((1 - z) * np.fft.fft(folded)[1 : n_points + 1] + y[-1] * z_n)


def response_spectra(runs, ts: float, n_points: int = SPECTRUM_POINTS) -> tuple:
    """:func:`spectrum` of every run's response on ``n_points`` frequencies up to Nyquist.

    Returns
    -------
    (ndarray, list of ndarray)
        The frequencies in Hz (0 Hz excluded) and one magnitude per run, in order.
    """
    f = np.linspace(0.0, 0.5 / ts, n_points + 1)[1:]
    return f, [grid_spectrum(r.y, n_points) for r in runs]


def report_frequencies(plant: Plant, y_unshaped: np.ndarray, cfg: ShapeConfig) -> list[dict]:
    """The model's modes, then the largest other peaks of the response spectrum."""
    from scipy import signal

    out = [{"freq_hz": m.freq_hz, "source": f"mode {m.index}"} for m in plant.modes]
    dy = np.diff(np.asarray(y_unshaped, dtype=float), prepend=0.0)
    nfft = max(PEAK_GRID, 8 * dy.size)
    mag = np.abs(np.fft.rfft(dy, nfft))[1:-1]
    f = np.fft.rfftfreq(nfft, plant.ts)[1:-1]
    mag_db = 20 * np.log10(np.maximum(mag, 1e-300))
    peaks, _ = signal.find_peaks(mag_db, prominence=cfg.peak_prominence_db)
    peaks = [
        i
        for i in peaks
        if all(abs(f[i] - m.freq_hz) > cfg.mode_tol * m.freq_hz for m in plant.modes)
    ]
    for i in sorted(peaks, key=lambda i: -mag_db[i]):
        if len(out) >= cfg.report_modes:
            break
        out.append({"freq_hz": float(f[i]), "source": "response peak"})
    return out[: max(cfg.report_modes, len(plant.modes))]


def perturbed_pole(mode: TargetMode, factor: float, ts: float) -> complex:
    """The discrete pole of the mode moved to ``factor`` times its frequency (same damping)."""
    return complex(np.exp(mode.s * factor * ts))


def perturbed_plant(plant: Plant, mode: TargetMode, factor: float) -> Plant:
    """The true plant with one mode moved (numerator kept, static gain kept)."""
    p, q = complex(np.exp(mode.s * plant.ts)), perturbed_pole(mode, factor, plant.ts)
    roots = np.roots(plant.den)
    keep = np.ones(roots.size, bool)
    for target in (p, p.conjugate()):
        keep[np.argmin(np.where(keep, np.abs(roots - target), np.inf))] = False
    den = np.real(np.poly(np.concatenate([roots[keep], [q, q.conjugate()]]))) * plant.den[0]
    gain = abs(1 - q) ** 2 / abs(1 - p) ** 2
    return Plant(plant.num * gain, den, plant.ts, plant.modes)


def residual_ratio(pole: complex, u_s: np.ndarray, u_u: np.ndarray, tol: float) -> float:
    """Residual vibration of the mode at ``pole`` for the shaped command, in parts of the
    unshaped one's, each at the end of its own move."""
    ks, ku = move_window(u_s, tol)[1], move_window(u_u, tol)[1]
    ks, ku = min(ks, u_s.size - 1), min(ku, u_u.size - 1)
    xs, xu = modal_coordinate(pole, u_s)[ks], modal_coordinate(pole, u_u)[ku]
    return float(abs(xs) / abs(xu)) if abs(xu) > 0 else math.nan


def robustness(shaper: Shaper, mode: TargetMode, u_s, u_u, cfg: ShapeConfig) -> dict:
    """Residual (percent of unshaped) against the relative frequency error of the true mode."""
    e = np.linspace(-cfg.robustness.span, cfg.robustness.span, cfg.robustness.points)
    sim = np.array(
        [residual_ratio(perturbed_pole(mode, 1 + x, shaper.ts), u_s, u_u, cfg.move_tol) for x in e]
    )
    out = {
        "mode": mode.index,
        "freq_hz": mode.freq_hz,
        "freq_error": e,
        "residual_pct": 100 * sim,
        "band": cfg.robustness.band,
    }
    band = np.abs(e) <= cfg.robustness.band * (1 + 1e-9)
    out["max_in_band_pct"] = float(100 * sim[band].max())
    out["edges_pct"] = [
        float(100 * residual_ratio(perturbed_pole(mode, 1 + x, shaper.ts), u_s, u_u, cfg.move_tol))
        for x in (-cfg.robustness.band, cfg.robustness.band)
    ]
    if shaper.impulses:
        t, a = (np.array(v) for v in zip(*shaper.impulses, strict=True))
        out["theory_pct"] = 100 * theory_residual(t, a, mode.s * (1 + e))
        vtol = shaper.params.get("vtol", 0.05)
        out["undamped_theory_edges_pct"] = [
            float(100 * undamped_residual(shaper.kind, 1 + x, vtol))
            for x in (-cfg.robustness.band, cfg.robustness.band)
        ]
    return out


@dataclass
class Run:
    """One command and the model's response to it."""

    label: str
    u: np.ndarray
    y: np.ndarray


def evaluate(plant: Plant, u: np.ndarray, shapers: list[Shaper], cfg: ShapeConfig) -> dict:
    """Simulate every shaped command beside the unshaped one and report (module docstring).

    Returns
    -------
    dict
        ``frequencies`` (report frequencies), ``unshaped`` (move and settling times),
        ``shapers`` (one entry per shaper) and ``runs`` (the :class:`Run` objects, not for
        JSON).
    """
    ts = plant.ts
    y_u = plant.simulate(u)
    freqs = report_frequencies(plant, y_u, cfg)
    f = [x["freq_hz"] for x in freqs]
    y_final = plant.final_value(float(u[-1]))
    if not math.isfinite(y_final):
        y_final = float(y_u[-1])
    band = cfg.settle_tol * float(np.max(np.abs(y_u - y_final)))
    start, end_u = move_window(u, cfg.move_tol)
    settle_u = settle_index(y_u, y_final, band)
    spec_u = spectrum(y_u, f, ts)
    unshaped = {
        "move_time_s": (end_u - start) * ts,
        "settling_time_s": (settle_u - start) * ts,
        "response_peak": float(np.max(np.abs(y_u - y_final))),
        "spectrum_at_frequencies": spec_u,
    }
    runs, entries = [Run("unshaped", u, y_u)], []
    for sh in shapers:
        u_s = sh.apply(u)
        y_s = plant.simulate(u_s)
        runs.append(Run(sh.label, u_s, y_s))
        end_s = move_window(u_s, cfg.move_tol)[1]
        settle_s = settle_index(y_s, y_final, band)
        att = 20 * np.log10(spec_u / np.maximum(spectrum(y_s, f, ts), 1e-300))
        entry = sh.to_dict()
        entry.update(
            move_time_s=(end_s - start) * ts,
            added_move_time_s=(end_s - end_u) * ts,
            settling_time_s=(settle_s - start) * ts,
            added_settling_time_s=(settle_s - settle_u) * ts,
            attenuation_db=[
                {**fr, "attenuation_db": float(a)} for fr, a in zip(freqs, att, strict=True)
            ],
            residual_pct=[
                {
                    "mode": m.index,
                    "freq_hz": m.freq_hz,
                    "residual_pct": 100
                    * residual_ratio(complex(np.exp(m.s * ts)), u_s, u, cfg.move_tol),
                }
                for m in plant.modes
            ],
            robustness=[robustness(sh, m, u_s, u, cfg) for m in (sh.modes or plant.modes)],
        )
        if sh.impulses and sh.modes:
            from sysdiag.shaping.design import theory_added_time

            entry["theory_added_move_time_s"] = sum(theory_added_time(sh.kind, m) for m in sh.modes)
        entries.append(entry)
    return {
        "frequencies": freqs,
        "unshaped": unshaped,
        "shapers": entries,
        "runs": runs,
        "y_final": y_final,
        "settle_band": band,
    }
