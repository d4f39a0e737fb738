"""Reading any frequency response ``identify`` accepts: sysdiag's frf CSV, UFF58, a plain table.

A plain table is a CSV (``#`` comment lines allowed) with a frequency column (``freq_hz``,
``freq``, ``frequency``, ``f``; Hz) and either ``real``/``imag`` columns or a magnitude
(``mag_db`` in dB, or ``mag``/``magnitude`` linear) and a phase (``phase_deg`` or ``phase`` in
degrees, ``phase_rad`` in radians); optional ``coherence`` and ``std_mag`` columns. One channel
pair, named ``u`` to ``y`` unless the config's system names one input and one output.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sysdiag.errors import InputDataError
from sysdiag.frequency.response import FrequencyResponse

FREQ_NAMES = ("freq_hz", "freq", "frequency", "frequency_hz", "f", "f_hz")
TABLE_SUFFIXES = (".csv", ".txt", ".tsv")


def frf_kind(path: str | os.PathLike) -> str | None:
    """``"frf"`` (sysdiag's frf CSV), ``"uff"``, ``"table"`` (a plain FRF table) or None (not
    a frequency response: a dataset)."""
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        from sysdiag.artifacts.uff_io import UFF_SUFFIXES

        if suffix in UFF_SUFFIXES:
            return "uff"
    except ImportError:  # pragma: no cover - UFF support absent
        pass
    if suffix not in TABLE_SUFFIXES or not p.is_file():
        return None
    try:
        with p.open(encoding="utf-8") as fh:
            first = fh.readline().strip()
            if first.startswith("# sysdiag-frf"):
                return "frf"
            line = first
            while line.startswith("#"):
                line = fh.readline().strip()
    except (OSError, UnicodeDecodeError):
        return None
    cols = [c.strip().lower() for c in line.replace("\t", ",").split(",")]
    return "table" if cols and cols[0] in FREQ_NAMES else None


def read_any_frf(path: str | os.PathLike, inputs=None, outputs=None) -> FrequencyResponse:
    """The frequency response of an frf CSV, a UFF58 file or a plain table.

    Raises
    ------
    InputDataError
        Not a frequency response, or a table without the needed columns (naming the file).
    """
    kind = frf_kind(path)
    if kind == "frf":
        from sysdiag.artifacts.frf_io import read_frf

        return read_frf(path)[0]
    if kind == "uff":
        from sysdiag.artifacts.uff_io import read_frf_uff

        return read_frf_uff(path)[0]
    if kind == "table":
        return read_frf_table(path, inputs, outputs)
    raise InputDataError(f"{path}: not a frequency response (frf CSV, UFF58 or table)")


def read_frf_table(path, inputs=None, outputs=None) -> FrequencyResponse:
    """A plain FRF table (module docstring)."""
    import pandas as pd

    p = Path(path)
    try:
        frame = pd.read_csv(p, comment="#", sep=None, engine="python")
    except (ValueError, OSError) as exc:
        raise InputDataError(f"{p}: not a readable table ({exc})") from exc
    cols = {c.strip().lower(): c for c in frame.columns}

    def col(*names):
        for n in names:
            if n in cols:
                try:
                    return frame[cols[n]].to_numpy(dtype=float)
                except ValueError as exc:
                    raise InputDataError(f"{p}: column '{cols[n]}' is not numeric") from exc
        return None

    freq = col(*FREQ_NAMES)
    re, im = col("real", "re"), col("imag", "im")
    if re is not None and im is not None:
        h = re + 1j * im
    else:
        mag_db, mag = col("mag_db", "magnitude_db"), col("mag", "magnitude", "amplitude")
        ph_deg, ph_rad = col("phase_deg", "phase"), col("phase_rad")
        if (mag_db is None and mag is None) or (ph_deg is None and ph_rad is None):
            raise InputDataError(
                f"{p}: an FRF table needs columns real and imag, or a magnitude (mag_db, mag) "
                "and a phase (phase_deg, phase_rad)"
            )
        amp = 10 ** (mag_db / 20) if mag_db is not None else mag
        phase = np.radians(ph_deg) if ph_deg is not None else ph_rad
        h = amp * np.exp(1j * phase)
    if freq is None or freq.size < 2 or np.any(np.diff(freq) <= 0):
        raise InputDataError(f"{p}: the frequency column must increase strictly")

    def pair(arr):
        return None if arr is None else arr[:, None, None]

    return FrequencyResponse(
        freq_hz=freq,
        response=h[:, None, None],
        method="table",
        inputs=list(inputs or ["u"]),
        outputs=list(outputs or ["y"]),
        std_mag=pair(col("std_mag")),
        coherence=pair(col("coherence")),
        n_averages=None,
        ts=None,
        info={"source": "table"},
    )
