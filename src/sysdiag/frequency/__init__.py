"""Frequency responses: the computations behind ``sysdiag bode``.

Public API (implemented in the modules named below and re-exported here):

* :class:`FrequencyResponse` -- response ``(n, ny, nu)`` with optional bands and coherence,
  and :func:`frequency_grid`, a log or linear grid in Hz up to Nyquist
  (:mod:`sysdiag.frequency.response`);
* :func:`frf_columns` -- the CSV export columns, and :func:`coherent_band` -- frequency ranges
  where the coherence exceeds a threshold (:mod:`sysdiag.frequency.report`);
* :func:`model_frequency_response` -- a model's response with delta-method or Monte Carlo
  bands (:mod:`sysdiag.frequency.model`);
* :func:`spectral_estimate` -- H1, H2, Hv (Welch), ETFE and spa estimates from data with
  coherence and random-error bands (:mod:`sysdiag.frequency.spectral`, on the spectral
  matrices of :mod:`sysdiag.frequency.spectra`);
* :func:`periodic_estimate` -- period averaging of a multisine response
  (:mod:`sysdiag.frequency.periodic`).

What ``bode`` reports per channel pair (modes, peaks, DC gain) is in
:mod:`sysdiag.frequency.peaks`.
"""

from __future__ import annotations

from sysdiag.frequency.model import model_frequency_response, state_space_response
from sysdiag.frequency.periodic import periodic_estimate
from sysdiag.frequency.report import PAIR_QUANTITIES, coherent_band, frf_column_name, frf_columns
from sysdiag.frequency.response import (
    DEFAULT_CONFIDENCE,
    LINEAR_BAND_MAX_EPS,
    FrequencyResponse,
    frequency_grid,
)
from sysdiag.frequency.spectra import SpectralMatrices, etfe_spectra, spa_spectra, welch_spectra
from sysdiag.frequency.spectral import METHODS, frf_from_spectra, spectral_estimate

__all__ = [
    "DEFAULT_CONFIDENCE",
    "LINEAR_BAND_MAX_EPS",
    "METHODS",
    "PAIR_QUANTITIES",
    "FrequencyResponse",
    "SpectralMatrices",
    "coherent_band",
    "etfe_spectra",
    "frequency_grid",
    "frf_column_name",
    "frf_columns",
    "frf_from_spectra",
    "model_frequency_response",
    "periodic_estimate",
    "spa_spectra",
    "spectral_estimate",
    "state_space_response",
    "welch_spectra",
]
