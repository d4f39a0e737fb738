"""Modal parameters as extract-params results: a model's modes, time constants and delay, its
poles and zeros, and the modes an LSCF fit of a frf selected.

* :func:`modal_parameters`: per mode of one channel pair ``fn`` and ``zeta`` with their
  delta-method standard deviations from the modal analysis (:mod:`sysdiag.modal.analysis`,
  pole map ``s = ln(z) / ts``); per real pole its time constant ``tau = ts / |ln z|`` with the
  delta method on the model covariance; the delay from the leading zero Markov parameters.
* :func:`pole_zero_data`: the poles and zeros of every channel pair, for the pole-zero map.
* :func:`lscf_parameters`: per selected LSCF mode ``fn`` and ``zeta``; the interval is
  ``value +/- 1.96 spread`` over the stable orders (a stability measure, not a sampling
  interval).
"""

from __future__ import annotations

import math

import numpy as np

from sysdiag.errors import EstimationError
from sysdiag.model.delta import delta_method
from sysdiag.params.result import PhysicalParameters


def modal_parameters(model, report, i: int = 0, j: int = 0) -> PhysicalParameters:
    """Modes (fn, zeta), real-pole time constants (delta-method std) and delay of one pair.

    Parameters
    ----------
    model : Model
        The model the report was computed from (its covariance gives the time constants' std).
    report : ModalReport
        :func:`sysdiag.modal.analysis.modal_analysis` of ``model``.
    i, j : int
        Output and input index of the pair.

    Returns
    -------
    PhysicalParameters
        Template ``modal``: ``mode<k>_fn_hz``, ``mode<k>_zeta``, ``pole<k>_tau_s``, ``delay_s``;
        the checks are the channel's flags.
    """
    ch = report.channels[f"{model.outputs[i].name}/{model.inputs[j].name}"]
    out = PhysicalParameters(template="modal", checks=list(ch.flags))
    label = "pole map s = ln(z) / ts"
    for k, m in enumerate(ch.modes, 1):
        out.add(f"mode{k}_fn_hz", m["freq_hz"], "Hz", m["freq_std_hz"], label)
        out.add(f"mode{k}_zeta", m["damping_ratio"], "", m["damping_std"], label)
    lags = [p for p in ch.real_poles if p["tau_s"] is not None]
    nominal = np.array([p["pole_z"] for p in lags])

    def taus(mdl) -> np.ndarray:
        roots = np.roots(np.asarray(mdl.transfer(i, j)[1], dtype=float))
        near = [roots[np.argmin(np.abs(roots - z))].real for z in nominal]
        return np.array([model.ts / abs(math.log(abs(z))) for z in near])

    if lags:
        values, cov = delta_method(model, taus)
        std = np.sqrt(np.clip(np.diag(cov), 0, None)) if cov is not None else [None] * len(lags)
        for k, (v, s) in enumerate(zip(values, std, strict=True), 1):
            out.add(f"pole{k}_tau_s", v, "s", s, "tau = ts / |ln z|")
    out.add("delay_s", ch.delay_s, "s", None, "leading zero Markov parameters")
    out.info = {"pair": ch.pair, "delay_samples": ch.delay_samples}
    return out


def pole_zero_data(report) -> dict:
    """Poles, zeros and non-minimum-phase flags per channel pair of a modal report.

    Parameters
    ----------
    report : ModalReport
        :func:`sysdiag.modal.analysis.modal_analysis`'s result.

    Returns
    -------
    dict
        ``ts`` and ``pairs``: ``"output/input"`` -> ``poles`` (both members of each mode's pair,
        the real poles, the poles at the origin) and ``zeros`` as ``[re, im]``, and
        ``non_minimum_phase`` (one bool per zero); what the pole-zero map draws.
    """
    pairs = {}
    for name, ch in report.channels.items():
        poles = []
        for m in ch.modes:
            z = complex(*m["pole_z"])
            poles += [z, z.conjugate()]
        poles += [complex(p["pole_z"]) for p in ch.real_poles] + [0j] * ch.poles_at_origin
        zeros = [complex(*z["zero_z"]) for z in ch.zeros]
        nmp = [any(f.startswith("non-minimum") for f in z["flags"]) for z in ch.zeros]
        pairs[name] = {
            "poles": [[p.real, p.imag] for p in poles],
            "zeros": [[z.real, z.imag] for z in zeros],
            "non_minimum_phase": nmp,
        }
    return {"ts": report.ts, "pairs": pairs}


def require_mode(report, pair: str, path) -> None:
    """Refuse a channel pair without an oscillatory pole pair for the SDOF template.

    Raises
    ------
    EstimationError
        The pair of ``report`` has no mode: m, k and c are undefined (exit 3).
    """
    ch = report.channels.get(pair)
    if ch is not None and not ch.modes:
        real = ", ".join(f"{p['pole_z']:.4g}" for p in ch.real_poles) or "none"
        raise EstimationError(
            f"{path}: no oscillatory pole pair in {pair}: the model is not a spring-mass-damper "
            f"(real poles: {real}), so m, k and c are undefined",
            hint="identify a model with a complex pole pair (e.g. nf = 2) or use --template modal",
        )


def lscf_parameters(lscf) -> PhysicalParameters:
    """The selected modes of an LSCF fit as parameters ``mode<k>_fn_hz``, ``mode<k>_zeta``.

    Parameters
    ----------
    lscf : LscfResult
        :func:`sysdiag.modal.analysis.lscf_fit`'s result.
    """
    out = PhysicalParameters(template="lscf")
    label = "lscf (interval from the spread over the stable orders)"
    for k, m in enumerate(lscf.selected, 1):
        out.add(f"mode{k}_fn_hz", m["freq_hz"], "Hz", m["freq_spread_hz"], label)
        out.add(f"mode{k}_zeta", m["damping_ratio"], "", m["damping_spread"], label)
    return out
