"""User templates linear in their physical parameters, declared as equations over the signals.

Template grammar (:func:`parse_template`)
-----------------------------------------
An equation ``target = term + term - term ...`` (no ``eval``: a tokenizer and a recursive-
descent parser). A term is a product of factors joined by ``*``: at most one parameter name,
numbers, and signals. A signal is a channel name, ``d(name)/dt``, ``d2(name)/dt2``,
``sign(signal)`` or ``abs(signal)``. A term without a signal is a constant regressor (an
offset); a term without a parameter is a known contribution moved to the target. Names that
are channels of the data are signals, all other names parameters. Example::

    force = m * d2(x)/dt2 + c * d(x)/dt + k * x + f0

Signals are conditioned as in :mod:`sysdiag.params.stage` (one zero-phase low-pass filter for
every channel, short Savitzky-Golay differentiators); a nonlinear term (``sign``, ``abs``, a
product of signals) is formed from the filtered signals and filtered once more, so that every
regressor column is the common filter applied to the raw regressor.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.params.result import PhysicalParameters
from sysdiag.params.stage import (
    SAVGOL_POLYORDER,
    SAVGOL_WINDOW,
    Conditioner,
    as_records,
    fit_result,
    least_squares_hac,
    raw_signal,
)

_RESERVED = {"d", "d2", "dt", "dt2", "sign", "abs"}

_TOKEN = re.compile(
    r"\s*(?:(\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)|([A-Za-z_]\w*)|(.))"
)


@dataclass(frozen=True)
class Signal:
    """A template signal: channel, derivative order and an optional ``sign``/``abs``."""

    channel: str
    deriv: int = 0
    func: str | None = None

    def text(self) -> str:
        """The signal as written in the grammar."""
        base = self.channel
        if self.deriv == 1:
            base = f"d({base})/dt"
        elif self.deriv == 2:
            base = f"d2({base})/dt2"
        return f"{self.func}({base})" if self.func else base


@dataclass(frozen=True)
class Term:
    """``coef * param * prod(signals)`` (``param`` None: a known term)."""

    coef: float
    param: str | None
    signals: tuple[Signal, ...]


@dataclass(frozen=True)
class Template:
    """A parsed linear template: ``target = sum(terms)``."""

    target: tuple[Signal, ...]
    terms: tuple[Term, ...]

    @property
    def parameters(self) -> list[str]:
        """Parameter names in order of first appearance."""
        out: list[str] = []
        for t in self.terms:
            if t.param is not None and t.param not in out:
                out.append(t.param)
        return out


def _tokenize(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:  # pragma: no cover - the regex matches any character
            break
        num, name, op = m.groups()
        if num is not None:
            out.append(("num", num))
        elif name is not None:
            out.append(("name", name))
        elif op is not None and not op.isspace():
            if op not in "+-*/()=":
                raise ConfigError(f"template: unexpected character '{op}' in '{text}'")
            out.append(("op", op))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, text: str, channels: set[str]):
        self.text, self.toks, self.i, self.channels = text, _tokenize(text), 0, channels

    def error(self, msg: str) -> ConfigError:
        return ConfigError(f"template '{self.text}': {msg}")

    def peek(self, k: int = 0):
        j = self.i + k
        return self.toks[j] if j < len(self.toks) else ("end", "")

    def take(self, kind: str, value: str | None = None) -> str:
        tok = self.peek()
        if tok[0] != kind or (value is not None and tok[1] != value):
            want = value or kind
            raise self.error(f"expected '{want}' but found '{tok[1] or 'end of text'}'")
        self.i += 1
        return tok[1]

    def signal(self) -> Signal:
        kind, val = self.peek()
        if kind != "name":
            raise self.error(f"expected a signal, found '{val or 'end of text'}'")
        if val in ("sign", "abs") and self.peek(1) == ("op", "("):
            self.i += 2
            inner = self.signal()
            self.take("op", ")")
            if inner.func:
                raise self.error("nested sign/abs is not supported")
            return Signal(inner.channel, inner.deriv, val)
        if val in ("d", "d2") and self.peek(1) == ("op", "("):
            self.i += 2
            ch = self.take("name")
            self.take("op", ")")
            self.take("op", "/")
            self.take("name", "dt" if val == "d" else "dt2")
            return Signal(self.known(ch), 1 if val == "d" else 2)
        self.i += 1
        return Signal(self.known(val))

    def is_call(self, name: str) -> bool:
        """``d(``, ``d2(``, ``sign(`` or ``abs(`` at the current token."""
        return name in ("d", "d2", "sign", "abs") and self.peek(1) == ("op", "(")

    def known(self, name: str) -> str:
        if name not in self.channels:
            raise InputDataError(
                f"template '{self.text}': '{name}' is not a channel of the data "
                f"(channels: {', '.join(sorted(self.channels))})"
            )
        return name

    def term(self, sign: float) -> Term:
        coef, param, sigs = sign, None, []
        while True:
            kind, val = self.peek()
            if kind == "num":
                self.i += 1
                coef *= float(val)
            elif kind == "name" and (val in self.channels or self.is_call(val)):
                sigs.append(self.signal())
            elif kind == "name":
                if val in _RESERVED:
                    raise self.error(f"'{val}' is reserved and cannot name a parameter")
                if param is not None:
                    raise self.error(
                        f"'{param} * {val}': a term may hold one parameter only "
                        "(the template must be linear in its parameters)"
                    )
                param = val
                self.i += 1
            else:
                raise self.error(f"expected a number, parameter or signal, found '{val}'")
            if self.peek() != ("op", "*"):
                return Term(coef, param, tuple(sigs))
            self.i += 1

    def equation(self) -> Template:
        target = [self.signal()]
        while self.peek() == ("op", "*"):
            self.i += 1
            target.append(self.signal())
        self.take("op", "=")
        terms, sign = [], 1.0
        if self.peek() in (("op", "+"), ("op", "-")):
            sign = -1.0 if self.take("op") == "-" else 1.0
        while True:
            terms.append(self.term(sign))
            kind, val = self.peek()
            if kind == "end":
                break
            if (kind, val) not in (("op", "+"), ("op", "-")):
                raise self.error(f"expected '+' or '-' between terms, found '{val}'")
            self.i += 1
            sign = -1.0 if val == "-" else 1.0
        if not any(t.param for t in terms):
            raise self.error("the template has no parameter")
        return Template(tuple(target), tuple(terms))


def parse_template(regressors: str | dict[str, str], channels, target: str | None = None):
    """Parse a linear template (grammar in the module docstring).

    Parameters
    ----------
    regressors : str or dict
        An equation ``"force = m * d2(x)/dt2 + c * d(x)/dt + k * x"``, or ``{parameter:
        signal expression}`` (then `target` gives the left-hand side).
    channels : iterable of str
        Channel names of the data.
    target : str, optional
        Left-hand-side signal when `regressors` is a dict.

    Returns
    -------
    Template

    Raises
    ------
    ConfigError
        Malformed expressions, non-linear terms, reserved names.
    InputDataError
        A derivative, sign or target of a name that is not a channel.
    """
    chans = set(channels)
    if isinstance(regressors, dict):
        if target is None:
            raise ConfigError("a dict of regressors needs target= (the left-hand side signal)")
        if not regressors:
            raise ConfigError("the template has no regressor")
        for p in regressors:
            if not re.fullmatch(r"[A-Za-z_]\w*", p) or p in _RESERVED or p in chans:
                raise ConfigError(f"template parameter name '{p}' is not allowed")
        eq = " + ".join(f"{p} * {e}" if e.strip() != "1" else p for p, e in regressors.items())
        return _Parser(f"{target} = {eq}", chans).equation()
    if not isinstance(regressors, str) or "=" not in regressors:
        raise ConfigError("a template is an equation 'target = p1 * signal1 + ...'")
    return _Parser(regressors, chans).equation()


def _signal_values(rec: IOData, sig: Signal, cond: Conditioner, zoh: bool) -> np.ndarray:
    x = cond(raw_signal(rec, sig.channel, zoh), sig.deriv)
    if sig.func == "sign":
        return np.sign(x)
    if sig.func == "abs":
        return np.abs(x)
    return x


def _signal_unit(rec: IOData, sig: Signal) -> str:
    unit = {c.name: c.unit for c in rec.channels}[sig.channel]
    if sig.func == "sign":
        return ""
    if sig.deriv and unit:
        return f"{unit}/s" if sig.deriv == 1 else f"{unit}/s^2"
    return unit


def linear_template_from_data(
    data: IOData | list[IOData],
    regressors: str | dict[str, str],
    target: str | None = None,
    cutoff_hz: float | None = None,
    prefilter: bool = True,
    window: int = SAVGOL_WINDOW,
    polyorder: int = SAVGOL_POLYORDER,
    hac_lags: int | None = None,
    units: dict[str, str] | None = None,
    zoh_inputs: bool = False,
) -> PhysicalParameters:
    """Least-squares estimate of a user template linear in its physical parameters.

    Parameters
    ----------
    data : IOData or list of IOData
        Records holding the channels the template names.
    regressors : str or dict
        The template (see :func:`parse_template`).
    target : str, optional
        Left-hand side when `regressors` is a dict.
    cutoff_hz : float, optional
        Cut-off of the common zero-phase low-pass filter (default ``DEFAULT_CUTOFF_FRACTION``
        of the sampling frequency).
    prefilter : bool, optional
        Apply the low-pass filter.
    window, polyorder : int, optional
        Savitzky-Golay differentiator.
    hac_lags : int, optional
        Newey-West lags (default ``HAC_PERIODS`` periods of the cut-off).
    units : dict, optional
        Units of the parameters; by default ``target unit / regressor unit`` from the channel
        units.
    zoh_inputs : bool, optional
        The input channels were applied through a zero-order hold (module docstring).

    Returns
    -------
    PhysicalParameters
        One entry per parameter; ``info["template"]`` the normalised equation.

    Raises
    ------
    ConfigError, InputDataError
        See :func:`parse_template`; records too short for the window.
    EstimationError
        Too few samples, or regressors that are zero or linearly dependent.
    """
    recs = as_records(data)
    tpl = parse_template(regressors, [c.name for c in recs[0].channels], target)
    params = tpl.parameters
    cond = Conditioner.make(recs[0].ts, cutoff_hz, prefilter, window, polyorder)
    e = cond.edge
    xs, ys, masks = [], [], []
    for rec in recs:
        cond.check_length(rec.n_samples)
        cache: dict[Signal, np.ndarray] = {}

        def val(sig: Signal, rec=rec, cache=cache) -> np.ndarray:
            if sig not in cache:
                cache[sig] = _signal_values(rec, sig, cond, zoh_inputs)
            return cache[sig]

        def column(sigs: tuple[Signal, ...], val=val) -> np.ndarray | float:
            if not sigs:
                return 1.0
            if len(sigs) == 1 and sigs[0].func is None:
                return val(sigs[0])
            return cond.lowpass(np.prod([val(s) for s in sigs], axis=0))  # nonlinear term

        n = rec.n_samples
        y = column(tpl.target) * np.ones(n)
        x = np.zeros((n, len(params)))
        for t in tpl.terms:
            reg = t.coef * column(t.signals)
            if t.param is None:
                y = y - reg
            else:
                x[:, params.index(t.param)] += reg
        xs.append(x[e:-e])
        ys.append(y[e:-e])
        masks.append(np.ones(n - 2 * e, dtype=bool))
    lags = hac_lags or cond.default_lags()
    fit = least_squares_hac(xs, ys, masks, params, lags, "linear template")
    r0 = recs[0]
    tu = "*".join(u for u in (_signal_unit(r0, s) for s in tpl.target) if u)
    auto = {}
    for t in tpl.terms:
        if t.param is not None and t.param not in auto:
            su = "*".join(u for u in (_signal_unit(r0, s) for s in t.signals) if u)
            auto[t.param] = (f"{tu}/({su})" if su else tu) if tu or su else ""
            if su and not tu:
                auto[t.param] = f"1/({su})"
    auto.update(units or {})
    text = (
        " * ".join(s.text() for s in tpl.target)
        + " = "
        + " + ".join(
            "*".join(
                ([f"{t.coef:g}"] if t.coef != 1.0 else [])
                + ([t.param] if t.param else [])
                + [s.text() for s in t.signals]
            )
            or "1"
            for t in tpl.terms
        )
    )
    info = {"template": text, **cond.describe(), "zoh_inputs": zoh_inputs}
    return fit_result("linear", params, auto, fit, "least squares (filtered derivatives)", info)
