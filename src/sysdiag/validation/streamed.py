"""Validation of a long record in one pass over its blocks, with memory flat in its length.

A record longer than :data:`sysdiag.artifacts.stream.LONG_RECORD_SAMPLES` is validated as it is
read (:class:`~sysdiag.artifacts.stream.RecordStream` blocks, the record's levels handled per
block as :func:`~sysdiag.identify.preprocess.prepare_record` does): the model's free-run
simulation, one-step errors and k-step prediction run with their filter states carried from block
to block (:class:`~sysdiag.model.simulate.StreamedPrediction`), and every statistic the report
needs is accumulated, never an N-sized array:

* fit and RMS: sums of squared errors and the output's first two moments after each figure's
  first valid sample (simulation, prediction, the benchmark's zero-state simulation);
* whiteness and independence: the lagged products ``sum_t x_a(t) x_b(t - k)``, ``k = 0..M``, of
  the residuals and the inputs (:class:`LagProducts`), turned into the demeaned correlations of
  :mod:`sysdiag.validation.residuals` with the record's sums and its first and last ``M``
  samples;
* PSD comparison and coherence: Welch sums (:class:`~sysdiag.frequency.streamed.WelchAccumulator`)
  with the in-memory segment rules applied to the length capped at
  :data:`~sysdiag.frequency.streamed.STREAM_SEGMENT_BASIS` (equal to them on a record no longer
  than that).

On a record short enough to be read whole the results equal the in-memory ones to rounding (the
tests hold them to 1e-9). The plots get the first :data:`PLOT_SAMPLES` samples of the time
series (the spectra are segment-sized). Decimation, a prefilter and a linear trend need the whole
record and are refused (``ConfigError``) on a long one.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from sysdiag.data import check_channels, format_ts_pair, same_ts
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.frequency.spectra import _density_scale, welch_matrices
from sysdiag.frequency.streamed import (
    STREAM_SEGMENT_BASIS,
    WelchAccumulator,
    default_stream_segment,
)
from sysdiag.model.simulate import DISCARD_DECAY, StreamedPrediction, transient_length
from sysdiag.model.types import Model

#: Samples of the time series kept for the plots of a long record (its beginning).
PLOT_SAMPLES = 20_000
#: Samples per block to read a long record in: one HDF5 chunk (``CHUNK_SAMPLES``). Small
#: blocks keep the per-block series (a dozen arrays of a block each) small and in cache: on 1e7
#: samples 2^16 peaked at 350 MB RSS and ran 14 s, 2^18 at 400 MB and 16 s. The first block
#: must hold the initial-state window (:data:`sysdiag.model.simulate.STREAM_FIRST_BLOCK_MIN`).
BLOCK_SAMPLES = 1 << 16


class LagProducts:
    """Demeaned lagged products of channels over consecutive blocks, lags ``0..M``.

    ``centred(k)[a, b] = sum_{t >= k} (x_a(t) - m_a) (x_b(t - k) - m_b)`` over every sample fed,
    from the raw products of the values less a shift (the first block's means, against
    cancellation), the channels' sums and their first and last ``M`` samples.
    """

    def __init__(self, n_channels: int, max_lag: int):
        self.m = int(max_lag)
        self.prod = np.zeros((self.m + 1, n_channels, n_channels))
        self.total = np.zeros(n_channels)
        self.n = 0
        self.shift = None
        self.head = np.zeros((0, n_channels))
        self.tail = np.zeros((0, n_channels))

    def update(self, x: np.ndarray) -> None:
        """Add the next samples, shape (n, channels)."""
        if x.shape[0] == 0:
            return
        if self.shift is None:
            self.shift = x.mean(axis=0)
        x = x - self.shift
        lead = self.tail.shape[0]
        full = np.concatenate([self.tail, x]) if lead else x
        for k in range(self.m + 1):
            lo = max(lead, k)  # rows of this block whose lag-k partner exists
            if lo < full.shape[0]:
                self.prod[k] += full[lo:].T @ full[lo - k : full.shape[0] - k]
        self.total += x.sum(axis=0)
        if self.head.shape[0] < self.m:
            self.head = np.concatenate([self.head, x[: self.m - self.head.shape[0]]])
        self.tail = full[-self.m :].copy() if self.m else full[:0].copy()
        self.n += x.shape[0]

    def centred(self, k: int) -> np.ndarray:
        """``sum_{t >= k} (x_a(t) - m_a)(x_b(t - k) - m_b)`` for every pair (0 for ``k >= n``)."""
        n = self.n
        if k >= n:
            return np.zeros_like(self.prod[0])
        mean = self.total / n
        late = self.total - self.head[:k].sum(axis=0)  # sum_{t >= k} x_a(t)
        early = self.total - (self.tail[self.tail.shape[0] - k :].sum(axis=0) if k else 0.0)
        return (
            self.prod[k]
            - np.outer(late, mean)
            - np.outer(mean, early)
            + (n - k) * np.outer(mean, mean)
        )

    def variance_sums(self) -> np.ndarray:
        """``sum_t (x_a(t) - m_a)^2`` per channel."""
        return np.diag(self.centred(0)).copy()


class _SegmentView:
    """One output's residuals and the inputs of a :class:`LagProducts` over ``[e, u]``: the
    interface of :class:`~sysdiag.validation.residuals.Segment` the residual tests use."""

    def __init__(self, lp: LagProducts, output: int, ny: int):
        self.lp, self.i, self.ny = lp, output, ny

    @property
    def n(self) -> int:
        return self.lp.n

    def _acf(self, c: int, max_lag: int) -> np.ndarray:
        den = self.lp.centred(0)[c, c]
        out = np.zeros(max_lag)
        if den <= 0.0:
            return out
        for k in range(1, min(max_lag, self.n - 1) + 1):
            out[k - 1] = self.lp.centred(k)[c, c] / den
        return out

    def acf(self, max_lag: int) -> np.ndarray:
        return self._acf(self.i, max_lag)

    def input_acf(self, input_index: int, max_lag: int) -> np.ndarray:
        return self._acf(self.ny + input_index, max_lag)

    def ccf(self, input_index: int, max_lag: int) -> np.ndarray:
        e, u = self.i, self.ny + input_index
        c0 = self.lp.centred(0)
        den = float(np.sqrt(c0[e, e] * c0[u, u]))
        out = np.zeros(2 * max_lag + 1)
        if den <= 0.0:
            return out
        for k in range(-max_lag, max_lag + 1):
            if abs(k) >= self.n:
                continue
            c = self.lp.centred(abs(k))
            out[k + max_lag] = (c[e, u] if k >= 0 else c[u, e]) / den
        return out


class _Moments:
    """Count, sum and sum of squares (of the values less a shift) per column."""

    def __init__(self, width: int):
        self.n, self.shift = 0, None
        self.s1, self.s2 = np.zeros(width), np.zeros(width)

    def update(self, x: np.ndarray) -> None:
        if x.shape[0] == 0:
            return
        if self.shift is None:
            self.shift = x.mean(axis=0)
        d = x - self.shift
        self.n += x.shape[0]
        self.s1 += d.sum(axis=0)
        self.s2 += np.einsum("ij,ij->j", d, d)

    def centred_ss(self) -> np.ndarray:
        """``sum (x - mean)^2`` per column."""
        return self.s2 - self.s1**2 / self.n if self.n else self.s2


class _FitSums:
    """The sums behind an NRMSE fit and an RMS error after a first sample."""

    def __init__(self, start: int, ny: int):
        self.start = start
        self.y = _Moments(ny)
        self.sse = np.zeros(ny)
        self.fitted = _Moments(ny)  # of the model's output, shifted like y
        self.finite = np.ones(ny, dtype=bool)

    def update(self, pos: int, y: np.ndarray, y_hat: np.ndarray) -> None:
        k = max(self.start - pos, 0)
        if k >= y.shape[0]:
            return
        y, y_hat = y[k:], y_hat[k:]
        self.y.update(y)
        self.sse += np.sum((y - y_hat) ** 2, axis=0)
        self.finite &= np.all(np.isfinite(y_hat), axis=0)
        d = y_hat - self.y.shift
        self.fitted.n += d.shape[0]
        self.fitted.s1 += d.sum(axis=0)
        self.fitted.s2 += np.sum(d**2, axis=0)

    def percent(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return 100.0 * (1.0 - np.sqrt(self.sse) / np.sqrt(self.y.centred_ss()))

    def rms(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(self.sse / self.y.n)

    def diverged(self, ratio: float) -> list[bool]:
        """:func:`sysdiag.validation.signals._diverged` from the sums."""
        n = self.y.n
        with np.errstate(all="ignore"):
            mean = self.y.s1 / n  # of the shifted output
            rms_y = np.sqrt(self.y.centred_ss() / n)
            rms_sim = np.sqrt((self.fitted.s2 - 2 * mean * self.fitted.s1 + n * mean**2) / n)
            finite = self.finite & np.isfinite(rms_sim)
            grown = rms_sim > ratio * rms_y
        return [bool(not f or g) for f, g in zip(finite, grown, strict=True)]


class StreamedRecord:
    """A long record readied for a model: its stream and the levels removed from each block.

    Attributes
    ----------
    stream : RecordStream
        Or anything with its ``blocks()``, ``means()``, ``n_samples``, ``t0``, ``inputs``,
        ``outputs``, ``ts``, ``meta`` and ``path``.
    u_levels, y_levels : ndarray or None
        Subtracted from every block (a record's own means, ``offsets: record``).
    u_moments, y_moments
        Set by :func:`evaluate_streamed` (for the sampling diagnosis's RMS).
    """

    def __init__(self, stream, u_levels=None, y_levels=None):
        self.stream = stream
        self.u_levels, self.y_levels = u_levels, y_levels
        self.inputs, self.outputs = stream.inputs, stream.outputs
        self.ts = stream.ts
        self.meta = stream.meta
        self.u_moments = self.y_moments = None

    @property
    def n_samples(self) -> int:
        return self.stream.n_samples

    def blocks(self):
        """``(start, u, y)`` of each block, the levels removed."""
        for b in self.stream.blocks():
            u, y = b.u, b.y
            if self.u_levels is not None:
                u, y = u - self.u_levels, y - self.y_levels
            yield b.start, u, y


def streamed_note(name: str) -> str:
    """The report's note on a long record validated block by block."""
    return (
        f"{name}: validated block by block (a long record): its plots show its first "
        f"{PLOT_SAMPLES} samples, its PSD and coherence use the segments of a record of "
        f"{STREAM_SEGMENT_BASIS} samples"
    )


def prepare_stream(model: Model, stream, cfg, mode: str):
    """:func:`~sysdiag.identify.preprocess.prepare_record` of a long record: ``(view, record,
    info)``.

    Raises
    ------
    ConfigError
        Preprocessing that needs the whole record (decimation, prefilter, linear trend), an
        unknown mode.
    """
    from sysdiag.identify.preprocess import OFFSET_MODES

    if mode not in OFFSET_MODES:
        raise ConfigError(f"offsets: must be one of {', '.join(OFFSET_MODES)}, not {mode!r}")
    if cfg.decimate > 1 or cfg.prefilter is not None or cfg.detrend:
        raise ConfigError(
            f"{stream.path}: the model's preprocessing (decimation, prefilter or trend) needs the "
            "whole record, and this one is long enough to be read block by block",
            hint="validate on a shorter record, or a model identified without them",
        )
    note = None
    if mode == "model" and model.offsets is None and cfg.remove_mean:
        mode = "record"
        note = (
            "the model records no offsets (written by an older sysdiag): each record's own "
            "means are removed"
        )
    info = {"mode": mode, "u": None, "y": None, "note": note}
    if mode == "record":
        mu, my = stream.means()
        info.update(u=mu.tolist(), y=my.tolist())
        return model.without_offsets(), StreamedRecord(stream, mu, my), info
    if mode == "none":
        return model.without_offsets(), StreamedRecord(stream), info
    mu, my = model.offset_arrays()
    info.update(u=mu.tolist(), y=my.tolist())
    return model, StreamedRecord(stream), info


def check_stream(model: Model, rec: StreamedRecord, name: str) -> None:
    """The channels and sample time of a long record against the model's (as
    ``_check_compatible``; every block is checked for finite values as it is read)."""
    check_channels((rec.inputs, rec.outputs), (model.inputs, model.outputs), name, "the model's")
    if not same_ts(rec.ts, model.ts):
        mine, theirs = format_ts_pair(rec.ts, model.ts)
        raise InputDataError(
            f"{name}: sample time {mine} s differs from the model's {theirs} s",
            hint="validate on data sampled like the estimation data",
        )


def evaluate_streamed(model: Model, name: str, role: str, rec: StreamedRecord, cfg, n_noise: int):
    """``_evaluate_one`` of :mod:`sysdiag.validation.validate` on a long record, in one pass.

    Returns
    -------
    (DatasetResult, list)
        The record's result (its series the first :data:`PLOT_SAMPLES` samples) and, per
        output, the residual-test view of its residuals (empty when the predictor diverged or
        the record is too short).
    """
    from sysdiag.frequency.spectral import ordinary_coherence
    from sysdiag.identify.auto_score import MAX_TRANSIENT_SHARE
    from sysdiag.validation.residuals import MIN_SAMPLES, independence, whiteness
    from sysdiag.validation.signals import (
        BENCHMARK_LABEL,
        DIVERGENCE_RATIO,
        INITIAL_STATE_LABELS,
        coherence_summary,
        psd_match,
        psd_segment,
    )
    from sysdiag.validation.validate import DIVERGED_PSD, DatasetResult, _assess_feedback

    n, ny, nu, max_lag = rec.n_samples, len(rec.outputs), len(rec.inputs), cfg.max_lag
    pred = StreamedPrediction(model, n, cfg.initial_state, cfg.discard_samples, cfg.horizon)
    bench = StreamedPrediction(model, n, "zero", errors=False)
    start, s0 = pred.start, pred.sim_start
    k_bench = min(transient_length(model, n, predictor=False, decay=DISCARD_DECAY),
                  int(MAX_TRANSIENT_SHARE * n))  # fmt: skip
    k_bench = min(max(k_bench, cfg.discard_samples), n - 1)
    sim, prd, bmk = _FitSums(s0, ny), _FitSums(start, ny), _FitSums(k_bench, ny)
    lags = LagProducts(ny + nu, max_lag)
    diverged = False
    psd_n = psd_segment(min(n, STREAM_SEGMENT_BASIS))
    # one accumulator per signal: the PSDs need no cross terms
    hann = WelchAccumulator(1, "hann", psd_n, psd_n // 2).window  # one window for all of them
    psds_acc = [WelchAccumulator(1, hann, psd_n, psd_n // 2, n_samples=n) for _ in range(2 * ny)]
    coh_seg, coh_over, _ = default_stream_segment([rec.stream])
    coh = WelchAccumulator(nu + ny, "hann", coh_seg, coh_over, n_samples=n)
    mom_u, mom_y = _Moments(nu), _Moments(ny)
    series: dict[str, list] = {k: [] for k in ("u", "y", "e", "y_sim", "y_pred")}
    for pos, u, y in rec.blocks():
        y_sim, e, y_pred = pred.step(u, y)
        y_zero = bench.step(u, y)[0]
        sim.update(pos, y, y_sim)
        prd.update(pos, y, y_pred)
        bmk.update(pos, y, y_zero)
        k = max(start - pos, 0)
        if not diverged and k < u.shape[0]:
            if np.all(np.isfinite(e[k:])):
                lags.update(np.hstack([e[k:], u[k:]]))
            else:
                diverged = True
        y_sim_finite = np.nan_to_num(y_sim, nan=0.0, posinf=0.0, neginf=0.0)
        for i in range(ny):
            psds_acc[i].update(y[None, :, i])
            psds_acc[ny + i].update(y_sim_finite[None, :, i])
        coh.update_block(u, y)
        mom_u.update(u)
        mom_y.update(y)
        keep = max(PLOT_SAMPLES - pos, 0)
        if keep:
            for key, arr in (("u", u), ("y", y), ("e", e), ("y_sim", y_sim), ("y_pred", y_pred)):
                series[key].append(arr[:keep])
    rec.u_moments, rec.y_moments = mom_u, mom_y
    white, indep, segs = {}, {}, []
    if not diverged and n - start >= max(MIN_SAMPLES, max_lag + 2):
        for i, cout in enumerate(rec.outputs):
            seg = _SegmentView(lags, i, ny)
            segs.append(seg)
            white[cout.name] = whiteness([seg], max_lag, cfg, n_noise)
            for j, cin in enumerate(rec.inputs):
                ind = independence([seg], j, max_lag, cfg)
                indep[f"{cout.name}/{cin.name}"] = _assess_feedback(ind, white[cout.name])
    fit = {
        "horizon": int(cfg.horizon),
        "initial_state": cfg.initial_state,
        "simulation_label": INITIAL_STATE_LABELS[cfg.initial_state],
        "benchmark": {
            "label": BENCHMARK_LABEL,
            "initial_state": "zero",
            "discarded_samples": int(k_bench),
            "rms_simulation": [_finite(v) for v in bmk.rms()],
            "simulation_percent": [_finite(v) for v in bmk.percent()],
        },
        "simulation_start": s0,
        "prediction_start": start,
        "simulation_diverged": sim.diverged(DIVERGENCE_RATIO),
        "simulation_percent": [_finite(v) for v in sim.percent()],
        "prediction_percent": [_finite(v) for v in prd.percent()],
        "rms_simulation": [_finite(v) for v in sim.rms()],
        "rms_prediction": [_finite(v) for v in prd.rms()],
        "output_units": [c.unit for c in rec.outputs],
        "output_names": [c.name for c in rec.outputs],
    }
    fs = 1.0 / rec.ts
    f_psd, p_psd = _welch_psd(psds_acc, fs)
    del psds_acc  # the accumulators are most of the memory: each dropped once read
    psds = {
        c.name: DIVERGED_PSD
        if fit["simulation_diverged"][i]
        else psd_match(f_psd, p_psd[:, i], p_psd[:, ny + i], cfg)
        for i, c in enumerate(rec.outputs)
    }
    settings = ("hann", coh_seg, coh_over, "constant")
    sp = welch_matrices(coh.sums, [coh.n_segments], nu, rec.ts, coh.window, settings)
    del coh
    fr = SimpleNamespace(freq_hz=sp.freq_hz, coherence=ordinary_coherence(sp))
    puus = [np.real(sp.suu[:, j, j]) for j in range(nu)]
    del sp
    coherence = coherence_summary(fr, puus, rec.inputs, rec.outputs, cfg.coherence_threshold)
    result = DatasetResult(
        name=name,
        role=role,
        n_samples=n,
        residual_start=start,
        in_residual_tests=False,
        predictor_diverged=diverged,
        fit=fit,
        whiteness=white,
        independence=indep,
        psd=psds,
        coherence=coherence,
    )
    result.series = {k: np.concatenate(v) for k, v in series.items()}
    m = result.series["y"].shape[0]
    result.series["time"] = rec.stream.t0 + rec.ts * np.arange(m)
    result.series["psd"] = {k: v.get("_series") for k, v in psds.items()}
    result.series["coherence"] = coherence.get("_series")
    return result, segs


def _welch_psd(accs: list[WelchAccumulator], fs: float) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.welch`` of the signal of each accumulator, 0 Hz dropped: frequencies
    and PSDs, shape (bins, signals)."""
    acc = accs[0]
    nperseg = acc.nperseg
    scale = _density_scale(nperseg // 2 + 1, nperseg, fs, acc.window)[1:] / acc.n_segments
    power = np.column_stack([a.auto_sums()[:, 0] for a in accs]) * scale[:, None]
    return np.fft.rfftfreq(nperseg, 1.0 / fs)[1:], power


def record_rms(records, which: str) -> np.ndarray:
    """RMS per column about each record's mean, over all records (``validate``'s ``_rms``),
    in-memory records from their arrays, long ones from their moments."""
    n, ss = 0, 0.0
    for r in records:
        if isinstance(r, StreamedRecord):
            mom = r.u_moments if which == "u" else r.y_moments
            n, ss = n + mom.n, ss + mom.centred_ss()
        else:
            a = r.u if which == "u" else r.y
            n, ss = n + a.shape[0], ss + np.sum((a - a.mean(axis=0)) ** 2, axis=0)
    return np.sqrt(ss / n)


def _finite(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
