"""FRF forms of a mechanical response: receptance, mobility and accelerance.

A force-to-motion FRF comes in three forms, one per measured motion: receptance
(displacement / force), mobility (velocity / force) and accelerance (acceleration / force).
They differ by powers of ``j w`` (``w = 2 pi f``): with the form's power ``k`` (0, 1, 2), the
form of power ``k'`` is ``H (j w)^(k' - k)``. Integrating (a negative difference) is undefined
at 0 Hz, where the converted response is NaN.

The form of a response is its ``info["form"]`` when set (by :func:`convert_form`, a UFF file
or an impact estimate), else the unit suffix of its output columns (``_m``, ``_m_s``,
``_m_s2``), else unknown.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sysdiag.errors import ConfigError, InputDataError

FORMS = ("receptance", "mobility", "accelerance")
#: Power of ``j w`` of each form relative to receptance.
FORM_POWER = {"receptance": 0, "mobility": 1, "accelerance": 2}
#: Motion quantity of the output in each form.
FORM_QUANTITY = {
    "receptance": "displacement",
    "mobility": "velocity",
    "accelerance": "acceleration",
}
QUANTITY_FORM = {q: f for f, q in FORM_QUANTITY.items()}
#: SI unit of each form's output.
FORM_UNIT = {"receptance": "m", "mobility": "m/s", "accelerance": "m/s^2"}
#: Output-column unit suffixes that tell the form, longest first.
_SUFFIX_FORM = (("_m_s2", "accelerance"), ("_m_s", "mobility"), ("_m", "receptance"))


def form_factor(freq_hz, power: int) -> np.ndarray:
    """``(j 2 pi f)^power``, NaN where ``f = 0`` and ``power < 0``.

    Parameters
    ----------
    freq_hz : array_like, shape (n,)
    power : int

    Returns
    -------
    ndarray of complex, shape (n,)
    """
    jw = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    if power >= 0:
        return jw**power
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 1.0 / jw ** (-power)
    return np.where(jw == 0, np.nan + 0j, out)


def form_of(fr) -> str | None:
    """The form of a :class:`~sysdiag.frequency.FrequencyResponse` (see the module docstring).

    Returns
    -------
    str or None
        One of :data:`FORMS`, or None when neither the info nor the output names tell (or
        the outputs disagree).
    """
    form = fr.info.get("form")
    if form in FORMS:
        return form
    found = {_suffix_form(name) for name in fr.outputs}
    return found.pop() if len(found) == 1 and None not in found else None


def _suffix_form(name: str) -> str | None:
    return next((form for suffix, form in _SUFFIX_FORM if name.endswith(suffix)), None)


def check_form(form: str) -> str:
    """``form`` if it is one of :data:`FORMS`, else ConfigError."""
    if form not in FORMS:
        raise ConfigError(f"unknown FRF form {form!r}", hint=f"use one of {', '.join(FORMS)}")
    return form


def convert_response(freq_hz, response, source: str, target: str) -> np.ndarray:
    """A response array converted from form ``source`` to ``target``.

    Parameters
    ----------
    freq_hz : array_like, shape (n,)
    response : array_like of complex, shape (n, ...)
    source, target : str
        Forms (:data:`FORMS`).

    Returns
    -------
    ndarray of complex, shape of `response`
    """
    power = FORM_POWER[check_form(target)] - FORM_POWER[check_form(source)]
    h = np.asarray(response, dtype=complex)
    factor = form_factor(freq_hz, power).reshape((-1,) + (1,) * (h.ndim - 1))
    return h * factor


def convert_form(fr, target: str, source: str | None = None):
    """A frequency response in another form.

    The response and its band limits are multiplied by ``(j w)^(k_target - k_source)``: the
    magnitude band shifts by the same dB as the response, the phase by ``90 deg`` per power,
    the coherence is unchanged, the standard deviation of ``|H|`` scales by ``w^power``.

    Parameters
    ----------
    fr : FrequencyResponse
    target : str
        Form wanted (:data:`FORMS`).
    source : str, optional
        Form of ``fr``; default :func:`form_of`.

    Returns
    -------
    FrequencyResponse
        With ``info["form"] = target`` (``fr`` itself when the forms are the same).

    Raises
    ------
    InputDataError
        The form of ``fr`` is not known and not given.
    """
    check_form(target)
    source = source or form_of(fr)
    if source is None:
        raise InputDataError(
            f"the form of the response {', '.join(fr.pair_names())} is not known: its outputs "
            "carry no unit suffix _m, _m_s or _m_s2",
            hint="name the form of the frf (receptance, mobility or accelerance)",
        )
    check_form(source)
    if source == target:
        return replace(fr, info={**fr.info, "form": target})
    power = FORM_POWER[target] - FORM_POWER[source]
    factor = form_factor(fr.freq_hz, power)[:, None, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        db = 20.0 * np.log10(np.abs(factor)) if power else 0.0
    changes: dict = {"response": fr.response * factor}
    for name in ("mag_db_low", "mag_db_high"):
        if getattr(fr, name) is not None:
            changes[name] = getattr(fr, name) + db
    for name in ("phase_deg_low", "phase_deg_high"):
        if getattr(fr, name) is not None:
            changes[name] = getattr(fr, name) + 90.0 * power
    if fr.std_mag is not None:
        changes["std_mag"] = fr.std_mag * np.abs(factor)
    info = {**fr.info, "form": target, "form_converted_from": source}
    return replace(fr, **changes, info=info)
