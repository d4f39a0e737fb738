"""The modal plots render from core data to valid image files, whatever the file name."""

from __future__ import annotations

import numpy as np

from sysdiag.data import Channel
from sysdiag.modal.analysis import lscf_fit, modal_analysis, stabilization_chart_data
from sysdiag.model.types import Model, PolyBlock
from sysdiag.params.modal import pole_zero_data
from sysdiag.plotting.modal import plot_pole_zero, plot_stabilization

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: A rendered figure is far larger than an empty PNG.
MIN_PNG_BYTES = 10_000
FN_HZ, ZETA = 8.0, 0.02


def _sdof_frf(f: np.ndarray) -> np.ndarray:
    w, wn = 2 * np.pi * f, 2 * np.pi * FN_HZ
    return 1.0 / (wn**2 - w**2 + 2j * ZETA * wn * w)


def _nmp_model() -> Model:
    """A pair of lightly damped poles, one real pole and a zero outside the unit circle."""
    den = np.convolve([1.0, -1.8, 0.9], [1.0, -0.5])
    blk = PolyBlock([1.0], [np.array([1.0, -1.5])], [1.0], [1.0], [den], [1])

    return Model("oe", 0.1, [Channel("u", role="input")], [Channel("y")], poly=[blk])


def test_stabilization_chart_png_on_a_temporary_name(tmp_path):
    f = np.linspace(1.0, 20.0, 400)
    res = lscf_fit(f, _sdof_frf(f), band=(1.0, 20.0), orders=range(2, 16))
    chart = stabilization_chart_data(res)
    assert chart["selected_freq_hz"] and abs(chart["selected_freq_hz"][0] - FN_HZ) < 1e-3
    path = tmp_path / ".chart.png.part"  # what atomic_output hands out
    plot_stabilization(chart, path, fmt="png")
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > MIN_PNG_BYTES


def test_pole_zero_map_png_and_svg(tmp_path):
    pz = pole_zero_data(modal_analysis(_nmp_model()))
    ((_, pair),) = pz["pairs"].items()
    assert len(pair["poles"]) == 3 and pair["non_minimum_phase"] == [True]
    png, svg = tmp_path / "pz.bin", tmp_path / "pz.svg"
    plot_pole_zero(pz, png, fmt="png")
    plot_pole_zero(pz, svg, fmt="svg")
    assert png.read_bytes().startswith(PNG_MAGIC) and png.stat().st_size > MIN_PNG_BYTES
    assert b"<svg" in svg.read_bytes()[:2000]


def test_plots_leave_no_pyplot_figures(tmp_path):
    import matplotlib.pyplot as plt

    pz = {
        "ts": 1.0,
        "pairs": {"y/u": {"poles": [[0.5, 0.0]], "zeros": [], "non_minimum_phase": []}},
    }
    plot_pole_zero(pz, tmp_path / "a.png")
    assert plt.get_fignums() == []
