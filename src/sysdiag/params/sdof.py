"""Physical parameters from identified models and data: the computations of ``extract-params``.

SDOF template (:func:`sdof_from_model`)
---------------------------------------
A spring-mass-damper ``m x'' + c x' + k x = F`` observed as displacement, velocity or
acceleration and sampled with a zero-order-held force has the exact discrete transfer function
of the ZOH map. Its two poles are ``p = exp(s ts)`` with ``s`` the roots of ``m s^2 + c s + k``,
so the continuous pole ``s = ln(p) / ts`` gives ``wn = |s|`` and ``zeta = -Re(s) / |s|`` without
approximation. One gain fixes the scale, each exact under ZOH:

* displacement: the static gain, ``G(z = 1) = 1 / k`` (a ZOH equivalent keeps the DC gain);
* velocity: the first Markov parameter (impulse response at sample 1), ``h_1 = exp(-zeta wn ts)
  sin(wd ts) / (m wd)``: the velocity step response is the displacement impulse response
  ``exp(-zeta wn t) sin(wd t) / (m wd)`` and ``h_1`` is its value at ``ts``;
* acceleration: the direct feedthrough, ``G(z -> oo) = b_0 = 1 / m`` (ZOH keeps ``D``; the
  model must be biproper, ``nk = 0``).

Then ``m = k / wn^2`` (or ``k = m wn^2``), ``c = 2 zeta wn m``. With more than two poles the
pair with the largest resonance peak ``|G(exp(j wd ts))|`` is used and a check says so.

``method="frf-reading"`` follows the graphical procedure of the nozzle paper on the model's FRF
(a dense grid, readings refined by root finding): displacement ``G(0)`` in dB gives ``k =
10^(-G0_dB / 20)``; the -90 degree phase crossing gives ``fn``; ``m = k / (2 pi fn)^2``; the
peak-to-static ratio ``Q = |G_peak| / |G(0)| = 1 / (2 zeta sqrt(1 - zeta^2))`` gives ``zeta``
(``peak_relation="approximate"``: ``zeta = 1 / (2 Q)``) and ``c = 2 zeta sqrt(k m)``.
Acceleration reads the mass line ``|G|`` at the Nyquist frequency (``m = 10^(-Ginf_dB / 20)``),
the +90 degree crossing and ``Q = |G_peak| / |G_inf|`` (the same relation); velocity reads the
0 degree crossing, ``c = 1 / |G_peak|`` and the half-power bandwidth ``c / m``. The readings are
returned in ``info["readings"]``. The FRF read is the model's continuous equivalent (the exact
inverse of the ZOH map, :class:`~sysdiag.params.frf_reading.HoldFreeResponse`): the discrete
FRF lags by half a sample, which puts its -90 degree crossing 0.125 % below fn on the nozzle;
the mass line is then the feedthrough ``G(oo)``.

Uncertainty: the 95 % intervals are ``value +/- 1.96 std`` with ``std`` from the delta method
on the model covariance (:mod:`sysdiag.model.delta`), for either method.

Module layout: the FRF readings are in :mod:`sysdiag.params.frf_reading`, the result type in
:mod:`sysdiag.params.result`, the delta method in :mod:`sysdiag.model.delta`; the templates on
time data -- the rigid stage (:mod:`sysdiag.params.stage`), user-declared linear templates
(:mod:`sysdiag.params.user_template`) -- and the segment bootstrap (:mod:`sysdiag.params.bootstrap`)
are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from sysdiag.errors import EstimationError, InputDataError
from sysdiag.model.delta import Z95, delta_method
from sysdiag.model.poles import continuous_poles
from sysdiag.model.types import Model
from sysdiag.params.bootstrap import bootstrap_intervals
from sysdiag.params.frf_reading import (
    SDOF_NAMES,
    damping_from_peak_ratio,
    frf_reading,
    stiffness_from_static_db,
)
from sysdiag.params.result import PhysicalParameters
from sysdiag.params.stage import rigid_stage_from_data
from sysdiag.params.user_template import linear_template_from_data, parse_template

SDOF_QUANTITIES = ("displacement", "velocity", "acceleration")
SI_OUTPUT_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}
#: Output units that tell the measured quantity (a quantity contradicting them is exit 2).
UNIT_QUANTITY = {
    **{u: q for q, u in SI_OUTPUT_UNITS.items()},
    "mm": "displacement",
    "mm/s": "velocity",
    "m/s2": "acceleration",
    "mm/s^2": "acceleration",
}
#: SDOF parameters that physics makes positive: a value <= 0 or not finite is never a result.
POSITIVE_SDOF = ("m", "k", "c", "fn_hz", "zeta", "wn_rad_s", "compliance")
SDOF_METHODS = ("model", "frf-reading")
#: A pole pair is complex when ``|Im z| > COMPLEX_TOL`` (relative to ``max(1, |z|)``).
COMPLEX_TOL = 1e-7
#: Modes above this fraction of the sampling frequency are flagged as under-sampled.
UNDERSAMPLED_FRACTION = 0.25


def _units(model: Model, quantity: str, i: int, j: int) -> tuple[dict, list[str]]:
    fu, yu = model.inputs[j].unit, model.outputs[i].unit
    notes = []
    if fu == "N" and yu == SI_OUTPUT_UNITS[quantity]:
        u = {"m": "kg", "k": "N/m", "c": "N s/m", "compliance": "m/N"}
    else:
        power = SDOF_QUANTITIES.index(quantity)
        suffix = ["", "/s", "/s^2"][power]
        if not yu:
            xu = ""
        elif suffix and yu.endswith(suffix):
            xu = yu[: -len(suffix)]
        else:
            xu = f"{yu}*s^{power}" if power else yu
        f = fu or "1"
        u = {
            "m": f"{f}*s^2/{xu}" if xu else "",
            "k": f"{f}/{xu}" if xu else "",
            "c": f"{f}*s/{xu}" if xu else "",
            "compliance": f"{xu}/{f}" if xu else "",
        }
        if fu or yu:
            notes.append(
                f"units are the channels' (input '{fu}', output '{yu}'), not SI (N and "
                f"{SI_OUTPUT_UNITS[quantity]})"
            )
    u.update(fn_hz="Hz", zeta="", wn_rad_s="rad/s")
    return u, notes


def _resolve_quantity(model: Model, quantity: str | None, i: int) -> tuple[str, list[str]]:
    """The measured quantity: the one asked for, else the output channel's; never assumed.

    None at all, or one that contradicts the channel's declared quantity or its unit
    (:data:`UNIT_QUANTITY`), is an input-data error.
    """
    ch = model.outputs[i]
    declared = ch.quantity if ch.quantity in SDOF_QUANTITIES else None
    by_unit = UNIT_QUANTITY.get(ch.unit.replace(" ", ""))
    if quantity is None:
        if declared is None:
            guess = by_unit or "displacement|velocity|acceleration"
            raise InputDataError(
                f"output '{ch.name}' (unit '{ch.unit}') has quantity '{ch.quantity}': the SDOF "
                "template needs to know whether it is a displacement, velocity or acceleration",
                hint=f"give --quantity {guess}, or quantity: {guess} for output '{ch.name}' "
                "in the config's system.outputs",
            )
        quantity = declared
    if quantity not in SDOF_QUANTITIES:
        raise InputDataError(
            f"SDOF template quantity '{quantity}' is not one of {', '.join(SDOF_QUANTITIES)}"
        )
    if declared is not None and declared != quantity:
        raise InputDataError(
            f"the model's output '{ch.name}' measures {declared}, but the SDOF "
            f"template was asked for {quantity}",
            hint=f"use quantity '{declared}' or a model of a {quantity} measurement",
        )
    if by_unit is not None and by_unit != quantity:
        raise InputDataError(
            f"the model's output '{ch.name}' is in {ch.unit} ({by_unit}), but the SDOF "
            f"template was asked for {quantity}",
            hint=f"use quantity '{by_unit}', or correct the unit of output '{ch.name}'",
        )
    return quantity, []


def _pair(model: Model, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    num, den = model.transfer(i, j)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def _select_pair(model: Model, i: int, j: int) -> tuple[complex, int]:
    """The complex pole (Im > 0) with the largest resonance peak, and the number of poles."""
    num, den = _pair(model, i, j)
    poles = np.roots(den) if den.size > 1 else np.zeros(0)
    poles = poles[np.abs(poles) > 0]
    cplx = poles[poles.imag > COMPLEX_TOL * np.maximum(1.0, np.abs(poles))]
    if cplx.size == 0:
        desc = ", ".join(f"{p.real:.4g}" for p in poles) or "none"
        raise EstimationError(
            f"model has no complex pole pair: it is not a spring-mass-damper (real poles: {desc})",
            hint="identify a model with an oscillatory mode (e.g. nf = 2) or use another template",
        )
    peaks = np.abs(np.polyval(num, cplx / np.abs(cplx)) / np.polyval(den, cplx / np.abs(cplx)))
    return complex(cplx[int(np.argmax(peaks))]), int(poles.size)


def _nearest_pole(den: np.ndarray, p0: complex) -> complex:
    roots = np.roots(den)
    q = roots[np.argmin(np.abs(roots - p0))]
    return complex(q.real, abs(q.imag))


def _impulse_first(num: np.ndarray, den: np.ndarray) -> float:
    """Impulse response at sample 1 of ``num/den`` (descending powers of z, equal length)."""
    # long division in q^-1: h0 = n0 / d0, h1 = (n1 - d1 h0) / d0
    h0 = num[0] / den[0]
    return float((num[1] - den[1] * h0) / den[0])


def _sdof_from_pole(num, den, p: complex, ts: float, quantity: str) -> np.ndarray:
    s = continuous_poles(p, ts)
    # |s| by the scalar abs (hypot), not pole_modes' np.abs: the two differ in the last bit,
    # which the delta method's finite differences would carry into the intervals.
    wn, sigma, wd = abs(s), -s.real, s.imag
    zeta = sigma / wn
    if quantity == "displacement":
        compliance = np.sum(num) / np.sum(den)
        k = 1.0 / compliance
        m = k / wn**2
    elif quantity == "acceleration":
        b0 = num[0] / den[0]
        m = 1.0 / b0
        k = m * wn**2
        compliance = 1.0 / k
    else:
        h1 = _impulse_first(num, den)
        m = math.exp(-sigma * ts) * math.sin(wd * ts) / (wd * h1)
        k = m * wn**2
        compliance = 1.0 / k
    c = 2.0 * zeta * wn * m
    return np.array([m, k, c, wn / (2 * np.pi), zeta, wn, compliance])


def _sdof_values(model: Model, i: int, j: int, p0: complex, quantity: str) -> np.ndarray:
    num, den = _pair(model, i, j)
    p = _nearest_pole(den, p0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _sdof_from_pole(num, den, p, model.ts, quantity)


# --- the template -----------------------------------------------------------------------------


def sdof_from_model(
    model: Model,
    quantity: str | None = None,
    method: str = "model",
    input: int = 0,  # noqa: A002 - the public name of the option
    output: int = 0,
    peak_relation: str = "exact",
) -> PhysicalParameters:
    """Mass, stiffness and damping of a spring-mass-damper from an identified model.

    Parameters
    ----------
    model : Model
        Discrete model (polynomial or state space) from a force to a displacement, velocity
        or acceleration, sampled with a zero-order hold.
    quantity : {"displacement", "velocity", "acceleration"}, optional
        The measured quantity; default the output channel's quantity (an input-data error
        when the channel does not say: nothing is assumed).
    method : {"model", "frf-reading"}, optional
        Exact pole/gain map, or the graphical reading of the model's FRF (module docstring).
    input, output : int, optional
        Channel pair.
    peak_relation : {"exact", "approximate"}, optional
        frf-reading: the relation between the peak ratio and the damping ratio.

    Returns
    -------
    PhysicalParameters
        ``m``, ``k``, ``c``, ``fn_hz``, ``zeta``, ``wn_rad_s``, ``compliance`` (``1/k``) with
        delta-method intervals; ``info`` holds the quantity, method, pole used (``pole_z``) and
        for frf-reading the ``readings``.

    Raises
    ------
    InputDataError
        The template quantity contradicts the model's output quantity or unit, no quantity is
        known, an unknown quantity or method, or a channel index out of range.
    EstimationError
        No complex pole pair, or an acceleration model without direct feedthrough.
    """
    if method not in SDOF_METHODS:
        raise InputDataError(f"SDOF method '{method}' is not one of {', '.join(SDOF_METHODS)}")
    if not (0 <= output < model.n_outputs and 0 <= input < model.n_inputs):
        raise InputDataError(
            f"channel pair y{output + 1}/u{input + 1} is not in a model with "
            f"{model.n_outputs} output(s) and {model.n_inputs} input(s)"
        )
    quantity, checks = _resolve_quantity(model, quantity, output)
    p0, n_poles = _select_pair(model, output, input)
    num, den = _pair(model, output, input)
    if quantity == "acceleration" and abs(num[0]) <= np.finfo(float).eps * np.max(np.abs(num)):
        raise EstimationError(
            "the acceleration template needs a biproper model (direct feedthrough, nk = 0): "
            "this model has none",
            hint="identify with nk = 0 and nb = nf + 1",
        )

    if method == "model":

        def fun(mdl: Model) -> np.ndarray:
            return _sdof_values(mdl, output, input, p0, quantity)
    else:

        def fun(mdl: Model) -> np.ndarray:
            n_, d_ = _pair(mdl, output, input)
            return frf_reading(n_, d_, mdl.ts, quantity, peak_relation)[0]

    values, cov = delta_method(model, fun)
    readings = (
        frf_reading(num, den, model.ts, quantity, peak_relation)[1] if method != "model" else None
    )
    units, notes = _units(model, quantity, output, input)
    label = "pole/gain map (ZOH exact)" if method == "model" else "frf-reading"
    if method == "frf-reading":
        label += f" ({peak_relation} peak relation)"
    out = PhysicalParameters(template="sdof")
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if cov is not None else [None] * 7
    for name, v, sd in zip(SDOF_NAMES, values, std, strict=True):
        out.add(name, v, units[name], sd, label)
    out.checks = checks + notes + _sdof_checks(out, model, p0, n_poles, input, cov is None)
    s = continuous_poles(p0, model.ts)
    out.info = {
        "quantity": quantity,
        "method": method,
        "pair": f"{model.outputs[output].name}/{model.inputs[input].name}",
        "pole_z": [float(p0.real), float(p0.imag)],
        "pole_s": [float(s.real), float(s.imag)],
        "n_poles": n_poles,
        "gain_from": {
            "displacement": "static gain G(1) = 1/k",
            "velocity": "first Markov parameter h1 = exp(-zeta wn ts) sin(wd ts) / (m wd)",
            "acceleration": "direct feedthrough b0 = 1/m",
        }[quantity]
        if method == "model"
        else "frf readings",
        "interval": "delta method on the model covariance, value +/- 1.96 std"
        if cov is not None
        else None,
        "z95": Z95,
    }
    if readings is not None:
        out.info["readings"] = readings
    return out


def _value_flag(name: str, v: float) -> str | None:
    """The check line of a non-physical m, k or c; None for a positive, finite value."""
    what = {"m": "mass", "k": "stiffness", "c": "damping"}[name]
    if not np.isfinite(v):
        return f"{what} {name} is not finite: the reading failed, flagged"
    if v <= 0:
        return f"{what} {name} = {v:.4g} <= 0: not physical, flagged"
    return None


def nonphysical(params: PhysicalParameters) -> dict[str, str]:
    """The SDOF parameters that physics rules out, each with the reason.

    Parameters
    ----------
    params : PhysicalParameters
        An SDOF result (:func:`sdof_from_model` or a frf reading).

    Returns
    -------
    dict
        ``name -> reason`` (e.g. ``"m = -4.251 <= 0"``) for each of :data:`POSITIVE_SDOF`
        whose value is not finite or not positive; withheld values (None) are skipped.
    """
    bad = {}
    for name in POSITIVE_SDOF:
        v = params.parameters.get(name, {}).get("value")
        if v is None:
            continue
        if not np.isfinite(v):
            bad[name] = f"{name} is not finite"
        elif v <= 0:
            bad[name] = f"{name} = {v:.4g} <= 0"
    return bad


def withhold_nonphysical(params: PhysicalParameters) -> list[str]:
    """Withhold each non-physical SDOF parameter (value, interval and std set to None).

    Parameters
    ----------
    params : PhysicalParameters
        Changed in place: the values of :func:`nonphysical` become None, their "flagged"
        check lines are replaced by one note that gives the value and the reason.

    Returns
    -------
    list of str
        The names withheld.
    """
    bad = nonphysical(params)
    if not bad:
        return []
    flags = set()
    for name in bad:
        p = params.parameters[name]
        if name in ("m", "k", "c"):
            flags.add(_value_flag(name, p["value"]))
        p.update(value=None, ci95=None, std=None)
    params.checks = [c for c in params.checks if c not in flags]
    params.checks.append(
        f"withheld as not physical ({params.parameters[next(iter(bad))]['method']}): "
        + ", ".join(bad.values())
    )
    return list(bad)


def _sdof_checks(out, model, p0, n_poles, j, no_cov) -> list[str]:
    checks = []
    for name in ("m", "k", "c"):
        what = {"m": "mass", "k": "stiffness", "c": "damping"}[name]
        v = out.value(name)
        flag = _value_flag(name, v)
        if flag is not None:
            checks.append(flag)
        else:
            ci = out.parameters[name]["ci95"]
            if ci is not None and ci[0] <= 0:
                checks.append(f"the 95 % interval of {name} includes 0: {what} not significant")
    zeta = out.value("zeta")
    if np.isfinite(zeta) and zeta >= 1:
        checks.append(f"damping ratio {zeta:.3g} >= 1: overdamped, flagged")
    if abs(p0) > 1:
        checks.append(f"the pole pair is unstable (|z| = {abs(p0):.6g} > 1), flagged")
    if n_poles > 2:
        checks.append(
            f"the model has {n_poles} poles; the template uses the pair at "
            f"{out.value('fn_hz'):.4g} Hz (largest resonance peak): modal (apparent) m, k, c"
        )
    if out.value("fn_hz") > UNDERSAMPLED_FRACTION / model.ts:
        checks.append(
            f"natural frequency {out.value('fn_hz'):.4g} Hz above fs/4: under-sampled mode"
        )
    if no_cov:
        checks.append("no parameter covariance in the model: intervals not available")
    in_q = model.inputs[j].quantity
    if in_q not in ("force", "other"):
        checks.append(f"input quantity is '{in_q}', not force: parameters are per input unit")
    return checks


__all__ = [
    "PhysicalParameters",
    "bootstrap_intervals",
    "damping_from_peak_ratio",
    "linear_template_from_data",
    "nonphysical",
    "parse_template",
    "rigid_stage_from_data",
    "sdof_from_model",
    "stiffness_from_static_db",
    "withhold_nonphysical",
]
