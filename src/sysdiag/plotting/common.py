"""What every plotting module shares: unit labels and writing a figure to a file.

Figures are written with an explicit format, because the path may be a temporary name
(``.part``, :func:`sysdiag.artifacts.atomic.atomic_output`), and without a date, so the same
figure gives the same file. matplotlib is imported by the figures' modules, inside their
functions; nothing here imports it.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Raster resolution of a saved figure unless its module chooses another.
PNG_DPI = 150
FORMATS = ("png", "svg")
_SUPERSCRIPTS = {"^-1": "\u207b\u00b9", "^-2": "\u207b\u00b2", "^2": "\u00b2", "^3": "\u00b3"}


def pretty_unit(unit: str) -> str:
    """``"m/s^2"`` -> ``"m/s²"`` for axis labels (display only)."""
    for plain, sup in _SUPERSCRIPTS.items():
        unit = unit.replace(plain, sup)
    return unit


def save_figure(fig, path: str | os.PathLike, fmt: str, dpi: float = PNG_DPI) -> None:
    """Write ``fig`` to ``path`` in ``fmt`` (``"png"`` at ``dpi``, or ``"svg"``).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path-like
        Any name; the format is ``fmt``.
    fmt : {"png", "svg"}
    dpi : float, optional
        Raster resolution.

    Raises
    ------
    ValueError
        Another format.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unsupported figure format {fmt!r}, use one of {FORMATS}")
    # No date in the SVG, so the same figure gives the same file.
    metadata = {"Date": None} if fmt == "svg" else None
    fig.savefig(path, format=fmt, dpi=dpi, metadata=metadata)


def write_figure(fig, path: str | os.PathLike, fmt: str = "png", dpi: float = PNG_DPI) -> Path:
    """:func:`save_figure` to ``path`` atomically: the file appears only once it is complete.

    Returns
    -------
    Path
        ``path``.
    """
    from sysdiag.artifacts.atomic import atomic_output

    with atomic_output(path) as tmp:
        save_figure(fig, tmp, fmt, dpi)
    return Path(path)
