"""Data-quality checks of a recording and the repaired stream the writer consumes.

:func:`check_and_repair` makes a first pass over the source (time stamps, NaN/inf, per-channel
statistics, constant and clipped channels), raising on the first problem with the row, then
returns a new :class:`~sysdiag.acquire.importers.Source` streaming the repaired record. Only
blocks (and short carries) are held; ``repair.resample_ts`` alone loads the whole record.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Literal

import lazy_loader
from pydantic import Field

from sysdiag.acquire.importers import Chunk, Source
from sysdiag.acquire.repairs import (
    RepairConfig,
    TrendFit,
    decimate_blocks,
    fill_nan,
    grid_count,
    resample_record,
    resample_uniform,
)
from sysdiag.acquire.timebase import STEP_TOLERANCE, TimeFit
from sysdiag.config.base import StrictModel
from sysdiag.data import format_ts_pair
from sysdiag.errors import InputDataError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

_MEDIAN_STEPS = 65536
_TWO_LEVEL = 0.99  # a channel with more of its samples at its max or min is binary (PRBS, steps)
_BASELINE = 0.05  # a flat level this close to the mean (fraction of the range) is a rest level
_TS_MISMATCH = 0.02  # relative difference of median step and given ts tolerated when resampling


#: Below this many samples an import warns (:func:`short_record_note`): too few for most of
#: what the other commands do with a record.
SHORT_RECORD_SAMPLES = 500


def _ignore_overflow(method):
    """``method`` run under ``np.errstate(over="ignore", invalid="ignore")``.

    A decorator ``@np.errstate(...)`` would load numpy when this module is imported.
    """

    @functools.wraps(method)
    def quiet(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore"):
            return method(*args, **kwargs)

    return quiet


def short_record_note(n: int) -> str:
    """The warning for a record of ``n`` samples: what each command needs at least.

    identify: more samples than parameters, and for a trustworthy estimate about ten per
    parameter (ARX(2,2,1): 4 parameters, so ~40; the nozzle's OE ~50); bode's H1: two Welch
    segments of the segment length (256 by default: 512); validate: the residual tests' lags
    (25) and a transient to discard, about 200; diagnose: a record the baseline structure can
    be refitted on, about 200.
    """
    return (
        f"only {n} samples: identify needs about 10 per model parameter, bode --data at least "
        "2 segments (512 samples at the default length), validate and diagnose about 200"
    )


class ChecksConfig(StrictModel):
    """What to do about problems found in a recording (``acquire.checks``)."""

    time_tolerance: float = Field(default=STEP_TOLERANCE, gt=0, allow_inf_nan=False)
    clipping: Literal["error", "warn", "ignore"] = "error"
    #: Clipping of an input channel (a saturated command) is reported, not fatal, by default.
    input_clipping: Literal["error", "warn", "ignore"] = "warn"
    clipping_run: int = Field(default=5, ge=2)
    constant: Literal["error", "warn", "ignore"] = "error"
    nan: Literal["error", "interpolate"] = "error"
    nonuniform: Literal["error", "resample"] = "error"


@dataclass
class ChannelStats:
    """Statistics of one channel over the record (finite samples only)."""

    min: float
    max: float
    mean: float
    rms: float
    nan_count: int
    clipped_fraction: float


@dataclass
class QualityReport:
    """Result of the checks: record size and timing, warnings, repairs, channel statistics."""

    n_samples: int
    ts: float
    t0: float
    duration: float
    output_n_samples: int
    output_ts: float
    warnings: list[str] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)
    channels: dict[str, ChannelStats] = field(default_factory=dict)
    nonuniform_steps: int = 0

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN statistics become ``None``)."""
        out = asdict(self)
        for stats in out["channels"].values():
            for k, v in stats.items():
                if isinstance(v, float) and not np.isfinite(v):
                    stats[k] = None
        return out


#: A channel with at most this many distinct values is a designed multilevel signal (PRBS,
#: doublet, 3211, steps): its flat runs at the extremes are its levels, not a clipped sensor.
MAX_DESIGNED_LEVELS = 8


class _Levels:
    """The distinct finite values of a channel, counted up to ``MAX_DESIGNED_LEVELS + 1``."""

    def __init__(self):
        self.values = np.zeros(0)
        self.continuous = False

    def feed(self, v: np.ndarray) -> None:
        if self.continuous or not len(v):
            return
        u = np.unique(v[np.isfinite(v)])
        self.values = np.union1d(self.values, u[: MAX_DESIGNED_LEVELS + 1])
        self.continuous = self.values.size > MAX_DESIGNED_LEVELS


class _Rails:
    """Flat runs at the running max (side 0) and min (side 1) of one channel, across blocks.

    Per side: ``level``, the samples in runs of at least ``run`` equal samples at it (``flat``),
    the number of such runs (``runs``) and all samples exactly at it (``at``).
    """

    def __init__(self, run: int):
        self.run = run
        self.level = np.array([-np.inf, np.inf])
        self.flat, self.runs, self.at = (np.zeros(2, dtype=np.int64) for _ in range(3))
        self.cv, self.cl = np.nan, 0

    def feed(self, v: np.ndarray) -> None:
        if not len(v):
            return
        starts = np.concatenate([[0], np.flatnonzero(v[1:] != v[:-1]) + 1])
        lens = np.diff(np.append(starts, len(v)))
        vals = v[starts]
        if self.cl:
            if vals[0] == self.cv:
                lens[0] += self.cl
            else:
                vals, lens = np.append(self.cv, vals), np.append(self.cl, lens)
        self._count(vals[:-1], lens[:-1])
        self.cv, self.cl = vals[-1], int(lens[-1])

    def finish(self) -> None:
        if self.cl:
            self._count(np.array([self.cv]), np.array([self.cl]))
            self.cl = 0

    def _count(self, vals: np.ndarray, lens: np.ndarray) -> None:
        ok = np.isfinite(vals)
        vals, lens = vals[ok], lens[ok]
        if not len(vals):
            return
        for side, m in enumerate((vals.max(), vals.min())):
            if m > self.level[0] if side == 0 else m < self.level[1]:
                self.level[side] = m
                self.flat[side] = self.runs[side] = self.at[side] = 0
            at = vals == self.level[side]
            sel = at & (lens >= self.run)
            self.flat[side] += int(lens[sel].sum())
            self.runs[side] += int(sel.sum())
            self.at[side] += int(lens[at].sum())

    @_ignore_overflow
    def clipped(self, mean: float, n: int) -> tuple[int, int, bool]:
        """Samples in flat runs at the rails, the number of such runs, and whether it is binary.

        A level within ``_BASELINE`` of the range from the mean is the channel's rest level
        (the zero between the hits of an impact hammer), not a rail. The channel is binary
        (PRBS, steps, rectangular pulses) when more than ``_TWO_LEVEL`` of its ``n`` samples,
        not counting those at a rest level, sit exactly at its max or min.
        """
        rest = np.abs(self.level - mean) <= _BASELINE * (self.level[0] - self.level[1])
        rails = ~rest
        binary = int(self.at[rails].sum()) > _TWO_LEVEL * (n - int(self.at[rest].sum()))
        return int(self.flat[rails].sum()), int(self.runs[rails].sum()), binary


class _Inspector:
    """First pass: time stamps, non-finite values, statistics."""

    def __init__(self, source: Source, checks: ChecksConfig):
        self.name = source.path or "<source>"
        self.labels = source.labels
        self.ts_given = source.ts
        self.checks = checks
        k = len(self.labels)
        self.n = self.nbuf = self.nonuniform = 0
        self.t_first = self.t_last = None
        self.buf: list[tuple[np.ndarray, int]] = []  # time stamps until the median step is known
        self.nominal: float | None = None
        self.max_dev = 0.0
        self.timefit = TimeFit()  # the sample time from all stamps (see acquire.timebase)
        self.nan, self.fin = np.zeros(k, dtype=np.int64), np.zeros(k, dtype=np.int64)
        self.s1, self.s2 = np.zeros(k), np.zeros(k)
        self.lo, self.hi = np.full(k, np.inf), np.full(k, -np.inf)
        self.rails = [_Rails(checks.clipping_run) for _ in range(k)]
        self.levels = [_Levels() for _ in range(k)]
        self.n_inputs = len(source.inputs)

    def err(self, message: str, hint: str | None = None) -> InputDataError:
        return InputDataError(f"{self.name}: {message}", hint)

    def feed(self, chunk: Chunk) -> None:
        t = np.asarray(chunk.t, dtype=float).reshape(-1)
        if not len(t):
            return
        x = np.concatenate([np.asarray(chunk.u, float), np.asarray(chunk.y, float)], axis=1)
        self._time(t)
        self._values(x)
        self.n += len(t)

    @_ignore_overflow
    def _time(self, t: np.ndarray) -> None:
        bad = ~np.isfinite(t)
        if bad.any():
            i = int(np.argmax(bad))
            raise self.err(f"time stamp at row {self.n + i + 1} is {t[i]} (not a finite number)")
        if self.t_last is None:
            self.t_first, tt, base = t[0], t, self.n + 2
        else:
            tt, base = np.concatenate([[self.t_last], t]), self.n + 1
        d = np.diff(tt)
        back = np.flatnonzero(d <= 0)
        if len(back):
            j = int(back[0])
            if d[j] < 0:
                raise self.err(
                    f"time stamps decrease at row {base + j} ({tt[j + 1]:.10g} after {tt[j]:.10g})"
                )
            raise self.err(f"time stamp {tt[j + 1]:.10g} duplicated at row {base + j}")
        self.t_last = t[-1]
        self.timefit.feed(t)
        if self.nominal is None:
            self.buf.append((tt, base))
            self.nbuf += len(d)
            if self.nbuf >= _MEDIAN_STEPS:
                self._settle()
        else:
            self._uniform(tt, base)

    def _settle(self) -> None:
        steps = np.concatenate([np.diff(b[0]) for b in self.buf]) if self.buf else np.zeros(0)
        tol = self.checks.time_tolerance
        med = float(np.median(steps)) if len(steps) else None
        ts = self.ts_given
        # when resampling, a given ts is the target grid and may differ from a jittery median
        limit = tol if self.checks.nonuniform == "error" else max(tol, _TS_MISMATCH)
        if ts is not None and med is not None and abs(med - ts) > limit * ts:
            step, given = format_ts_pair(med, ts)
            raise self.err(
                f"time stamps step by {step} s (median) but the sample time is {given} s",
                hint="fix --ts, or leave it out to take the step of the time column",
            )
        self.nominal = ts if ts is not None else med
        buf, self.buf = self.buf, []
        if self.nominal is not None:
            for tt, base in buf:
                self._uniform(tt, base)

    def _uniform(self, tt: np.ndarray, base: int) -> None:
        nom, tol = self.nominal, self.checks.time_tolerance
        d = np.diff(tt)
        dev = np.abs(d - nom) / nom
        off = np.flatnonzero(dev > tol)
        if not len(off):
            return
        if self.checks.nonuniform == "error":
            j = int(off[0])
            step, nominal = format_ts_pair(d[j], nom)
            raise self.err(
                f"non-uniform time step at row {base + j}: {step} s ({tt[j + 1]:.10g} after "
                f"{tt[j]:.10g}), nominal {nominal} s (tolerance {tol:g} relative)",
                hint="set checks nonuniform: resample, or raise time_tolerance",
            )
        self.nonuniform += len(off)
        self.max_dev = max(self.max_dev, float(dev[off].max()))

    @_ignore_overflow
    def _values(self, x: np.ndarray) -> None:
        fin = np.isfinite(x)
        if not fin.all():
            if self.checks.nan == "error":
                i, j = (int(v) for v in np.argwhere(~fin)[0])
                what = "NaN (missing or not a number)" if np.isnan(x[i, j]) else f"{x[i, j]}"
                raise self.err(
                    f"column '{self.labels[j]}' row {self.n + i + 1}: value is {what}",
                    hint="set checks nan: interpolate to fill gaps linearly",
                )
            self.nan += (~fin).sum(axis=0)
        xf = np.where(fin, x, 0.0)
        self.fin += fin.sum(axis=0)
        self.s1 += xf.sum(axis=0)
        self.s2 += (xf * xf).sum(axis=0)
        self.lo = np.minimum(self.lo, np.where(fin, x, np.inf).min(axis=0))
        self.hi = np.maximum(self.hi, np.where(fin, x, -np.inf).max(axis=0))
        for j, rail in enumerate(self.rails):
            rail.feed(x[:, j])
            self.levels[j].feed(x[:, j])

    def finish(self) -> QualityReport:
        if self.n == 0:
            raise self.err("contains no samples")
        if self.nominal is None:
            self._settle()
        if self.n < 2 or self.nominal is None:
            raise self.err(f"has only {self.n} sample; at least 2 are needed")
        ts, t0, span = self._sample_time(), float(self.t_first), float(self.t_last - self.t_first)
        report = QualityReport(self.n, ts, t0, span, self.n, ts, nonuniform_steps=self.nonuniform)
        for j, lab in enumerate(self.labels):
            report.channels[lab] = self._channel(j, lab, report)
        if self.n < SHORT_RECORD_SAMPLES:
            report.warnings.append(short_record_note(self.n))
        return report

    def _sample_time(self) -> float:
        """A given sample time; else the least-squares slope of all time stamps when every step
        was uniform (rounded stamps average out, see :mod:`sysdiag.acquire.timebase`); else
        the median step (gaps would bias the slope)."""
        if self.ts_given is not None or self.nonuniform or self.timefit.ts is None:
            return float(self.nominal)
        return float(self.timefit.ts)

    def _channel(self, j: int, lab: str, report: QualityReport) -> ChannelStats:
        nf = int(self.fin[j])
        if nf == 0:
            raise self.err(f"column '{lab}' has no finite value (all {self.n} samples are NaN)")
        rail = self.rails[j]
        rail.finish()
        mean, rms = float(self.s1[j] / nf), float(np.sqrt(self.s2[j] / nf))
        samples, runs, binary = rail.clipped(mean, nf)
        lo, hi = float(self.lo[j]), float(self.hi[j])
        designed = not self.levels[j].continuous
        clipped = hi != lo and runs >= 2 and not binary and not designed
        frac = samples / nf if clipped else 0.0
        stats = ChannelStats(lo, hi, mean, rms, int(self.nan[j]), frac)
        if hi == lo:
            msg = f"column '{lab}' is constant ({hi:.6g} in all {nf} finite samples)"
            self._policy(self.checks.constant, msg, report, "check the wiring and the gain")
        elif clipped:
            msg = (
                f"column '{lab}' looks clipped: {100 * frac:.1f} % of its samples sit in {runs} "
                f"flat runs (>= {self.checks.clipping_run} samples) at its max {hi:.6g} "
                f"or min {lo:.6g}"
            )
            if j < self.n_inputs:
                hint = "a saturated command: set checks input_clipping: error to refuse it"
                self._policy(self.checks.input_clipping, msg, report, hint)
            else:
                hint = "lower the excitation or the sensor range, or set checks clipping: warn"
                self._policy(self.checks.clipping, msg, report, hint)
        return stats

    def _policy(self, mode: str, msg: str, report: QualityReport, hint: str) -> None:
        if mode == "error":
            raise self.err(msg, hint)
        if mode == "warn":
            report.warnings.append(msg)


def check_and_repair(
    source: Source, checks: ChecksConfig | None = None, repair: RepairConfig | None = None
) -> tuple[Source, QualityReport]:
    """Check a recording in a first pass and return the repaired stream and a report.

    Parameters
    ----------
    source : Source
        The recording (it is iterated once here, once more for mean/trend removal after other
        repairs, and again by the caller).
    checks : ChecksConfig, optional
        Policies; decreasing or repeated time stamps are always errors.
    repair : RepairConfig, optional
        Repairs, applied in the order NaN interpolation, non-uniform resampling,
        ``resample_ts``, mean/trend removal, decimation.

    Returns
    -------
    source : Source
        Streams the checked and repaired chunks; ``ts`` and ``n_samples`` are those of the
        output.
    report : QualityReport

    Raises
    ------
    InputDataError
        The first problem found, naming the file, the column and the row (or time stamp).
    """
    checks = checks or ChecksConfig()
    repair = repair or RepairConfig()
    inspector = _Inspector(source, checks)
    for chunk in source.iter_chunks():
        inspector.feed(chunk)
    report = inspector.finish()
    if source.meta.get("skipped_lines"):
        report.warnings.append(f"skipped {source.meta['skipped_lines']} malformed lines")
    ts, t0, n = report.ts, report.t0, report.n_samples
    stages = []
    if int(inspector.nan.sum()):
        stages.append(fill_nan)
        for lab, st in report.channels.items():
            if st.nan_count:
                report.repairs.append(f"interpolated {st.nan_count} NaN/inf samples in '{lab}'")
    if inspector.nonuniform:
        n = grid_count(t0, t0 + report.duration, ts)
        stages.append(lambda b, a=ts, m=n: resample_uniform(b, t0, a, m))
        report.repairs.append(
            f"resampled {inspector.nonuniform} non-uniform steps (max deviation "
            f"{100 * inspector.max_dev:.3g} %) onto a uniform grid of {ts:.6g} s"
        )
    if repair.resample_ts is not None:
        ts_in, ts = ts, float(repair.resample_ts)
        n = grid_count(t0, t0 + (n - 1) * ts_in, ts)
        stages.append(lambda b, a=ts_in, c=ts: resample_record(b, a, c))
        report.repairs.append(f"resampled from {ts_in:.6g} s to {ts:.6g} s (anti-alias low-pass)")
    fit = None
    if repair.remove_mean or repair.detrend:
        fit = TrendFit(n, len(source.labels), repair.detrend)
        for _, x in _run(source, stages, source.chunk_size):
            fit.feed(x)
        report.repairs.append("removed the linear trend" if repair.detrend else "removed the mean")
    q = repair.decimate
    if q > 1:
        n, ts = -(-n // q), ts * q
        report.repairs.append(f"decimated by {q} (order-8 Chebyshev anti-alias low-pass)")
    report.output_n_samples, report.output_ts = int(n), float(ts)
    nu = len(source.inputs)

    def reader(size: int) -> Iterator[Chunk]:
        blocks = _run(source, stages, size)
        blocks = fit.apply(blocks) if fit is not None else blocks
        blocks = decimate_blocks(blocks, q) if q > 1 else blocks
        for t, x in blocks:
            if len(t):
                yield Chunk(t, x[:, :nu], x[:, nu:])

    meta = {**source.meta, "quality": report.to_dict()}
    args = (source.path, source.inputs, source.outputs, ts, int(n), reader, source.chunk_size)
    return Source(*args, meta), report


def _run(source: Source, stages, size: int):
    blocks = (
        (np.asarray(c.t, dtype=float), np.concatenate([c.u, c.y], axis=1).astype(float))
        for c in source.iter_chunks(size)
    )
    for stage in stages:
        blocks = stage(blocks)
    return blocks
