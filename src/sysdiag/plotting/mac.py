"""The MAC matrix as a heat map with its values written in the cells."""

from __future__ import annotations

import os

import numpy as np

from sysdiag.plotting.common import save_figure

DPI = 120
#: Figure size in inches per mode, and the smallest size.
INCH_PER_MODE = 0.9
MIN_SIZE = 4.0


def plot_mac(table: dict, path: str | os.PathLike, fmt: str = "png", title: str | None = None):
    """Draw a MAC matrix (rows against columns, 0 white to 1 dark).

    Parameters
    ----------
    table : dict
        :func:`sysdiag.modal.mac.mac_table` output (``rows``, ``columns``, ``values``).
    path : path-like
        Output file (the format is ``fmt``).
    fmt : {"png", "svg"}
    title : str, optional
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    values = np.asarray(table["values"], dtype=float)
    n_rows, n_cols = values.shape
    size = max(MIN_SIZE, INCH_PER_MODE * max(n_rows, n_cols) + 1.5)
    fig = Figure(figsize=(size, size), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    image = ax.imshow(values, vmin=0.0, vmax=1.0, cmap="Blues")
    for i in range(n_rows):
        for j in range(n_cols):
            color = "white" if values[i, j] > 0.6 else "black"
            ax.text(j, i, f"{values[i, j]:.2f}", ha="center", va="center", color=color)
    ax.set_xticks(range(n_cols), table["columns"])
    ax.set_yticks(range(n_rows), table["rows"])
    ax.set_title(title or table.get("title", "MAC"))
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="MAC")
    fig.tight_layout()
    save_figure(fig, path, fmt, dpi=DPI)
