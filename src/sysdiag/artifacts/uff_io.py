"""The frf artifact as Universal File Format dataset 58 (``.uff``), and UFF58 time data.

What :func:`write_frf_uff` writes, per channel pair ``output/input`` (output ``i`` is response
node ``i + 1``, input ``j`` reference node ``j + 1``, direction 0, scalar; the channel names in
ID line 2): the FRF (function type 4, complex), its coherence (6) when known, with several
inputs the multiple coherence per output (a coherence record of reference node 0: pyuff
writes no function type 26, which is read too), and any auto spectra given (2, real, per
channel). The abscissa is written uneven and every record in binary double precision
(dataset 58b), so the round trip is exact: UFF's even abscissa keeps only six digits of the
frequency step. ID line 1 names the function, ID line 3 holds ``key=value`` metadata (method,
sample time, averages, form) read back by :func:`read_frf_uff`; ID line 4 the sysdiag
version. Ordinate units: the specific data type of the output's quantity (8 displacement, 11
velocity, 12 acceleration, 13 force) and its SI units label; the denominator force in N.

:func:`read_frf_uff` reads any UFF58 file with FRF records (sysdiag's, pyuff's, sdypy's or a
measurement system's): one FRF per response/reference pair, coherence records matched by
their nodes, the units converted to SI (:mod:`sysdiag.acquire.formats.uff`). FRFs of several
pairs must share one frequency axis.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sysdiag.acquire.formats.uff import (
    FUNC_AUTO,
    FUNC_COHERENCE,
    FUNC_FRF,
    FUNC_MULT_COHERENCE,
    FUNC_TIME,
    SPEC_OF_QUANTITY,
    read_records,
)
from sysdiag.acquire.units import QUANTITY_OF_UNIT, unit_from_name
from sysdiag.artifacts.atomic import check_output_file, write_all
from sysdiag.data import column_name
from sysdiag.errors import InputDataError
from sysdiag.frequency.forms import FORM_UNIT, QUANTITY_FORM
from sysdiag.frequency.response import FrequencyResponse

UFF_SUFFIXES = (".uff", ".unv")
#: Relative tolerance on the frequencies of FRF records that must share one axis.
FREQ_MATCH_TOL = 1e-9
_FUNC_NAMES = {
    FUNC_TIME: "time response",
    FUNC_AUTO: "auto spectrum",
    FUNC_FRF: "frequency response function",
    FUNC_COHERENCE: "coherence",
    FUNC_MULT_COHERENCE: "multiple coherence",
}
_META_KEYS = ("method", "ts", "n_averages", "form", "role", "tau")


def is_uff_path(path: str | os.PathLike) -> bool:
    """Whether a path names a UFF file by its suffix."""
    return Path(path).suffix.lower() in UFF_SUFFIXES


def check_uff_path(path: str | os.PathLike) -> Path:
    """Refuse a UFF output that cannot be written or does not end in ``.uff``/``.unv``."""
    return check_output_file(path, UFF_SUFFIXES, "a UFF58 file")


def _split(column: str) -> tuple[str, str, str]:
    """(name, unit, quantity) of a channel column (``accel_m_s2`` -> accel, m/s^2, ...)."""
    found = unit_from_name(column)
    if found is None:
        return column, "", "other"
    return found


def _dset(func: int, x, data, rsp: tuple, ref: tuple | None, ids: list[str]) -> dict:
    """A pyuff dataset-58 dictionary; ``rsp``/``ref`` = (node, column) of the channels."""
    _, r_unit, r_q = _split(rsp[1])
    d = {
        "type": 58,
        "binary": 1,
        "func_type": func,
        "rsp_node": rsp[0],
        "rsp_dir": 0,
        "rsp_ent_name": "sysdiag",
        "ref_node": ref[0] if ref else 0,
        "ref_dir": 0,
        "ref_ent_name": "sysdiag",
        "abscissa_spacing": 0,
        "abscissa_spec_data_type": 17 if func == FUNC_TIME else 18,
        "abscissa_axis_units_lab": "s" if func == FUNC_TIME else "Hz",
        "id1": ids[0],
        "id2": ids[1],
        "id3": ids[2] or "NONE",
        "id4": f"sysdiag {_version()}",
        "id5": "NONE",
        "x": np.asarray(x, dtype=float),
        "data": data,
        "ordinate_spec_data_type": 0,
        "orddenom_spec_data_type": 0,
    }
    if func in (FUNC_TIME, FUNC_AUTO, FUNC_FRF):
        d["ordinate_spec_data_type"] = SPEC_OF_QUANTITY.get(r_q, 1)
        unit = r_unit if func != FUNC_AUTO else f"({r_unit})^2/Hz" if r_unit else "NONE"
        d["ordinate_axis_units_lab"] = unit or "NONE"
    if func == FUNC_FRF and ref is not None:
        _, f_unit, f_q = _split(ref[1])
        d["orddenom_spec_data_type"] = SPEC_OF_QUANTITY.get(f_q, 1)
        d["orddenom_axis_units_lab"] = f_unit or "NONE"
    return d


def _version() -> str:
    from sysdiag import __version__

    return str(__version__)


def _meta_line(fr: FrequencyResponse, extra: dict) -> str:
    meta = {"method": fr.method, "ts": fr.ts, "n_averages": fr.n_averages, **extra}
    return " ".join(
        f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}"
        for k, v in meta.items()
        if v is not None
    )[:80]


def frf_datasets(
    fr: FrequencyResponse, auto_spectra: dict | None = None, form: str | None = None
) -> list[dict]:
    """The pyuff dataset-58 dictionaries of a frequency response (see the module docstring).

    Parameters
    ----------
    fr : FrequencyResponse
    auto_spectra : dict of str to ndarray, optional
        Auto spectrum (shape (n,), real) per channel column name, e.g. an impact test's
        force and response power spectral densities.
    form : str, optional
        Form of the response (recorded in ID line 3).
    """
    tau = fr.info.get("exp_window_tau_s")
    extra = {"form": form or fr.info.get("form"), "tau": None if tau is None else f"{tau:.10g}"}
    meta = _meta_line(fr, extra)
    f = fr.freq_hz
    sets = []
    for i, out in enumerate(fr.outputs):
        for j, inp in enumerate(fr.inputs):
            rsp, ref = (i + 1, out), (j + 1, inp)
            pair = f"{out}/{inp}"
            ids = [_FUNC_NAMES[FUNC_FRF], pair, meta]
            sets.append(_dset(FUNC_FRF, f, fr.response[:, i, j].astype(complex), rsp, ref, ids))
            if fr.coherence is not None:
                ids = [_FUNC_NAMES[FUNC_COHERENCE], pair, meta]
                data = np.asarray(fr.coherence[:, i, j], dtype=float)
                sets.append(_dset(FUNC_COHERENCE, f, data, rsp, ref, ids))
        if fr.n_inputs > 1 and fr.multiple_coherence is not None:
            ids = [_FUNC_NAMES[FUNC_MULT_COHERENCE], out, meta]
            data = np.asarray(fr.multiple_coherence[:, i], dtype=float)
            # pyuff writes no function type 26: a coherence with reference node 0
            sets.append(_dset(FUNC_COHERENCE, f, data, (i + 1, out), None, ids))
    nodes = {c: k + 1 for k, c in enumerate(fr.outputs)}
    nodes.update({c: k + 1 for k, c in enumerate(fr.inputs)})
    for column, spectrum in (auto_spectra or {}).items():
        ids = [_FUNC_NAMES[FUNC_AUTO], column, meta]
        node = nodes.get(column, 0)
        sets.append(
            _dset(FUNC_AUTO, f, np.asarray(spectrum, dtype=float), (node, column), None, ids)
        )
    return sets


def time_datasets(t, columns: list[str], data) -> list[dict]:
    """pyuff dataset-58 dictionaries of time records (function type 1), one per column.

    The abscissa is written even (half the size) when its step and start survive the six
    digits UFF keeps of them (``1e-3`` s does, ``1/2048`` s does not), uneven otherwise.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time stamps in s.
    columns : list of str
        Channel column names (``force_N``, ``accel_m_s2``).
    data : array_like, shape (n, len(columns))
    """
    values = np.asarray(data, dtype=float)
    t = np.asarray(t, dtype=float)
    step = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 0.0
    exact = [float(f"{v:13.5e}") == v for v in (step, t[0])]
    grid = t[0] + step * np.arange(t.size)
    even = t.size > 1 and all(exact) and np.allclose(t, grid, rtol=1e-12, atol=1e-12 * step)
    sets = []
    for k, c in enumerate(columns):
        ids = [_FUNC_NAMES[FUNC_TIME], c, ""]
        d = _dset(FUNC_TIME, t, values[:, k].copy(), (k + 1, c), None, ids)
        d["abscissa_spacing"] = int(even)
        sets.append(d)
    return sets


def uff_writer(datasets: list[dict]):
    """A writer ``write(tmp_path)`` of UFF datasets (for :func:`~.atomic.write_all`)."""

    def write(tmp: Path) -> None:
        import pyuff

        # pyuff's "overwrite" reopens a binary record's file with "wb", dropping its header:
        # start from an empty file and add every record
        Path(tmp).write_bytes(b"")
        pyuff.UFF(str(tmp)).write_sets(datasets, mode="add")

    return write


def write_uff(path: str | os.PathLike, datasets: list[dict]) -> Path:
    """Write UFF datasets to ``path`` atomically.

    Raises
    ------
    OutputPathError
        The path does not end in ``.uff``/``.unv`` or cannot be written.
    """
    p = check_uff_path(path)
    write_all([(p, uff_writer(datasets))])
    return p


def _meta(ids: list[str]) -> dict:
    out: dict = {}
    for token in (ids[2] if len(ids) > 2 else "").split():
        key, eq, value = token.partition("=")
        if eq and key in _META_KEYS:
            out[key] = value
    for key in ("ts", "n_averages", "tau"):
        if key in out:
            try:
                out[key] = float(out[key])
            except ValueError:
                out.pop(key)
    return out


def _column(name: str, unit: str) -> str:
    """The column of a channel read from UFF: sysdiag's own name as it is, else name_unit."""
    if unit_from_name(name) is not None or not unit:
        return name
    return column_name(name, unit)


def read_frf_uff(path: str | os.PathLike) -> tuple[FrequencyResponse, dict]:
    """Read the FRF records of a UFF58 file into a :class:`FrequencyResponse`.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    (FrequencyResponse, dict)
        The response (``info``: ``source: "uff"``, ``form`` from the ordinate quantity, the
        records' ``nodes``) and ``extras``: ``auto_spectra`` (column -> (freq_hz, values)) and
        ``time`` (column -> (t, values)) of the file's other records.

    Raises
    ------
    InputDataError
        Not a UFF file, no FRF record, FRFs on different frequency axes, two records for one
        pair; one line naming the file.
    """
    p = Path(path)
    label = str(path)
    if not p.is_file():
        raise InputDataError(f"{label}: no such file")
    records = read_records(str(p), label)
    frfs = [r for r in records if r.func_type == FUNC_FRF]
    if not frfs:
        kinds = sorted({_FUNC_NAMES.get(r.func_type, f"type {r.func_type}") for r in records})
        raise InputDataError(
            f"{label}: no frequency response record (UFF58 function type 4); it holds "
            f"{', '.join(kinds)}",
            hint="acquire --from reads UFF time records; bode writes FRFs as .uff",
        )
    f = frfs[0].x
    outputs: list[str] = []
    inputs: list[str] = []
    keyed: dict[tuple, object] = {}
    for r in frfs:
        if r.x.shape != f.shape or not np.allclose(r.x, f, rtol=FREQ_MATCH_TOL, atol=0):
            raise InputDataError(
                f"{label}: FRF {r.response}/{r.reference} is on another frequency axis than "
                f"{frfs[0].response}/{frfs[0].reference} ({r.x.size} vs {f.size} lines)"
            )
        out, inp = _column(r.response, r.response_unit), _column(r.reference, r.reference_unit)
        if (out, inp) in keyed:
            raise InputDataError(f"{label}: two FRF records for the pair {out}/{inp}")
        keyed[(out, inp)] = r
        outputs += [out] if out not in outputs else []
        inputs += [inp] if inp not in inputs else []
    n, ny, nu = f.size, len(outputs), len(inputs)
    response = np.full((n, ny, nu), np.nan + 0j)
    for (out, inp), r in keyed.items():
        response[:, outputs.index(out), inputs.index(inp)] = r.data
    by_nodes = {
        (r.nodes["rsp_node"], r.nodes["rsp_dir"], r.nodes["ref_node"], r.nodes["ref_dir"]): k
        for k, r in keyed.items()
    }
    coherence = np.full((n, ny, nu), np.nan)
    multiple = np.full((n, ny), np.nan)
    extras: dict = {"auto_spectra": {}, "time": {}}
    for r in records:
        nodes = (r.nodes["rsp_node"], r.nodes["rsp_dir"], r.nodes["ref_node"], r.nodes["ref_dir"])
        multiple_record = r.func_type == FUNC_MULT_COHERENCE or (
            r.func_type == FUNC_COHERENCE and r.nodes["ref_node"] == 0
        )
        if r.func_type == FUNC_COHERENCE and not multiple_record:
            key = by_nodes.get(nodes)
            if key is not None and r.x.size == n:
                coherence[:, outputs.index(key[0]), inputs.index(key[1])] = np.real(r.data)
        elif multiple_record:
            out = next(
                (o for (o, _), k in keyed.items() if k.nodes["rsp_node"] == r.nodes["rsp_node"]),
                None,
            )
            if out is not None and r.x.size == n:
                multiple[:, outputs.index(out)] = np.real(r.data)
        elif r.func_type == FUNC_AUTO:
            extras["auto_spectra"][r.response] = (r.x, np.real(r.data))
        elif r.func_type == FUNC_TIME:
            extras["time"][_column(r.response, r.response_unit)] = (r.x, np.real(r.data))
    meta = _meta(frfs[0].ids)
    quantities = {
        QUANTITY_OF_UNIT.get(keyed[k].response_unit) or keyed[k].response_quantity for k in keyed
    }
    form = meta.get("form")
    if form is None and len(quantities) == 1:
        form = QUANTITY_FORM.get(quantities.pop())
    info = {
        "source": "uff",
        "form": form,
        "nodes": {f"{o}/{i}": r.nodes for (o, i), r in keyed.items()},
        "role": meta.get("role", "data"),
        "companion": None,
    }
    if meta.get("tau") is not None:
        info["exp_window_tau_s"] = meta["tau"]
    if form is not None:
        info["form_unit"] = FORM_UNIT[form]
    coh = None if np.all(np.isnan(coherence)) else coherence
    mult = None if np.all(np.isnan(multiple)) else multiple
    if mult is None and coh is not None and nu == 1:
        mult = coh[:, :, 0].copy()
    fr = FrequencyResponse(
        freq_hz=f,
        response=response,
        method=meta.get("method", "uff"),
        inputs=inputs,
        outputs=outputs,
        coherence=coh,
        multiple_coherence=mult,
        n_averages=meta.get("n_averages"),
        ts=meta.get("ts"),
        info=info,
    )
    return fr, extras
