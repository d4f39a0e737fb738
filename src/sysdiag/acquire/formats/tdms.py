"""Reader for NI TDMS files (npTDMS, streaming: channel data is read a slice at a time).

Channels are ``"group/channel"`` or a channel name unique in the file. Without a time channel
the sample time comes from the ``wf_increment`` property and the start from ``wf_start_offset``.
A channel's unit is its ``unit_string`` property (``NI_UnitDescription`` if that is empty), its
quantity a ``quantity`` property if present.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.acquire.formats.common import (
    Block,
    Plan,
    check_distinct,
    did_you_mean,
    fail,
    listing,
    short,
    time_scale,
)
from sysdiag.errors import SysdiagError

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig


def _open(file: str, path: str):
    from nptdms import TdmsFile

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return TdmsFile.open(file)
    except Exception as exc:
        raise fail(path, f"not a TDMS file or corrupt ({short(exc, 80)})") from exc


def _index(tf) -> dict[str, tuple[str, str]]:
    """``"group/channel"`` -> (group, channel) for every channel."""
    out = {}
    for g in tf.groups():
        for c in g.channels():
            out[f"{g.name}/{c.name}"] = (g.name, c.name)
    return out


def _resolve(sel, index: dict[str, tuple[str, str]], path: str) -> str:
    if isinstance(sel, int):
        raise fail(path, f"channel {sel}: TDMS channels are selected by name, not by index")
    name = str(sel).strip()
    if name in index:
        return name
    base = [k for k, (_, c) in index.items() if c == name]
    if len(base) == 1:
        return base[0]
    names = list(index)
    if len(base) > 1:
        raise fail(path, f"channel '{name}' is in several groups ({listing(base)}); use group/name")
    hint = did_you_mean(name, names + [c for _, c in index.values()])
    raise fail(path, f"no channel '{name}' (channels: {listing(names)}{hint})")


def _prop_float(props: dict, key: str) -> float | None:
    try:
        x = float(props[key])
    except (KeyError, TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


_UNIT_PROPS = ("unit_string", "NI_UnitDescription")


def _prop_text(props: dict, keys: tuple[str, ...]) -> str:
    """The first non-empty text property of ``keys``, else ``""``."""
    for key in keys:
        value = props.get(key)
        if isinstance(value, str) and value.strip():
            return value.strip()
    return ""


def open_tdms(cfg: ImportConfig, path: str) -> Plan:
    """Plan the streamed reading of channels of a TDMS file."""
    tf = _open(cfg.path, path)
    try:
        with tf:
            index = _index(tf)
            keys = [_resolve(s, index, path) for s in [*cfg.inputs, *cfg.outputs]]
            t_key = None
            if cfg.time is not None:
                t_key = _resolve(cfg.time, index, path)
            else:
                group = index[keys[0]][0] if keys else None
                hits = [k for k, (g, c) in index.items() if g == group and time_scale(c)]
                t_key = hits[0] if len(hits) == 1 and hits[0] not in keys else None
            info = {}
            for k in [*keys, *([t_key] if t_key else [])]:
                g, c = index[k]
                ch = tf[g][c]
                dtype = np.dtype(ch.dtype) if ch.dtype is not None else np.dtype(object)
                if k != t_key and dtype.kind not in "fiub":
                    raise fail(path, f"channel '{k}' is not numeric (dtype {dtype})")
                if k == t_key and dtype.kind not in "fiuM":
                    raise fail(path, f"time channel '{k}' is not numeric (dtype {dtype})")
                info[k] = (len(ch), dict(ch.properties), dtype)
    except SysdiagError:
        raise
    except Exception as exc:
        raise fail(path, f"cannot be read: truncated or corrupt ({short(exc, 80)})") from exc
    n = info[keys[-1]][0]
    for k, (m, _, _) in info.items():
        if m != n:
            raise fail(path, f"channel '{k}' has {m} samples but '{keys[-1]}' has {n}")
    if n == 0:
        raise fail(path, f"channel '{keys[-1]}' is empty")
    with_wf = [info[k][1] for k in keys if _prop_float(info[k][1], "wf_increment")]
    props = with_wf[0] if with_wf else {}
    labels = [index[k][1] for k in keys]
    t_label = index[t_key][1] if t_key else None
    check_distinct(labels, t_label, path)
    scale = (time_scale(t_label) or 1.0) if t_label else 1.0
    ts = _prop_float(props, "wf_increment")
    units = {index[k][1]: _prop_text(info[k][1], _UNIT_PROPS) for k in keys}
    quantities = {index[k][1]: _prop_text(info[k][1], ("quantity",)) for k in keys}

    def blocks(size: int) -> Iterator[Block]:
        yield from _tdms_blocks(cfg.path, path, index, keys, t_key, info, scale, n, size)

    return Plan(
        labels,
        t_label,
        blocks,
        ts=ts if ts and ts > 0 else None,
        t0=_prop_float(props, "wf_start_offset") or 0.0,
        n=n,
        units={k: v for k, v in units.items() if v},
        quantities={k: v for k, v in quantities.items() if v},
        time_note="it has no time channel and no wf_increment property",
    )


def _tdms_blocks(file, path, index, keys, t_key, info, scale, n, size) -> Iterator[Block]:
    tf = _open(file, path)
    with tf:
        chans = {k: tf[index[k][0]][index[k][1]] for k in [*keys, *([t_key] if t_key else [])]}
        t_first = None
        for start in range(0, n, size):
            stop = min(start + size, n)
            data = np.empty((stop - start, len(keys)))
            current = keys[0]
            try:
                for j, k in enumerate(keys):
                    current = k
                    data[:, j] = chans[k].read_data(start, stop - start)
                t = None
                if t_key is not None:
                    current = t_key
                    raw = np.asarray(chans[t_key].read_data(start, stop - start))
                    if raw.dtype.kind == "M":
                        if t_first is None:
                            t_first = raw[0]
                        t = (raw - t_first) / np.timedelta64(1, "ns") * 1e-9
                    else:
                        t = raw.astype(float) * scale
            except Exception as exc:
                raise fail(
                    path,
                    f"channel '{current}' rows {start + 1}-{stop}: cannot be read "
                    f"(truncated or corrupt: {short(exc, 80)})",
                ) from exc
            yield start, t, data
