"""The Bode figure, inspected through its Axes objects (never pixels)."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.data import Channel, IOData
from sysdiag.errors import OutputPathError
from sysdiag.frequency import model_frequency_response, spectral_estimate
from sysdiag.frequency.peaks import model_modes
from sysdiag.model.types import Model, PolyBlock
from sysdiag.pipeline.bode import plot_paths
from sysdiag.plotting.bode import MODE_GID, MODE_LABEL_GID, bode_figure
from sysdiag.plotting.common import pretty_unit, save_figure

TS = 0.002
M, C, K = 2.0, 5.0, 6000.0
FN_HZ = np.sqrt(K / M) / (2 * np.pi)  # 8.72 Hz
ZETA = C / (2 * np.sqrt(K * M))
FN_RTOL = 1e-3  # ZOH pole mapping is exact; fn of z = exp(s ts) recovers |s| to rounding
MODE_A = [1.0, -1.6, 0.9]  # a second mode from a plain polynomial
FORCE, ACCEL = Channel("force", "N", "force", "input"), Channel("accel", "m/s^2", "acceleration")


def _sdof_model(covariance: bool = True) -> Model:
    """The ZOH image of s^2 / (m s^2 + c s + k) as an OE model."""
    from scipy import signal

    num, den, _ = signal.cont2discrete(([1.0, 0.0, 0.0], [M, C, K]), TS, method="zoh")
    num = np.asarray(num).reshape(-1)
    block = PolyBlock([1.0], [num], [1.0], [1.0], [den], [0])
    cov = 1e-10 * np.eye(block.parameter_vector().size) if covariance else None
    return Model("oe", TS, [FORCE], [ACCEL], poly=[block], covariance=cov)


def _sdof_data(model: Model) -> IOData:
    from scipy import signal

    rng = np.random.default_rng(0)
    u = rng.standard_normal(8192)
    b, f = model.poly[0].B[0], model.poly[0].F[0]
    y = signal.lfilter(b, f, u) + 0.01 * rng.standard_normal(u.size)
    return IOData(u, y, TS, [FORCE], [ACCEL])


def _mode_lines(ax) -> list[float]:
    return [float(line.get_xdata()[0]) for line in ax.lines if line.get_gid() == MODE_GID]


def test_model_modes_of_the_sdof():
    modes = model_modes(_sdof_model(), 0, 0)
    assert len(modes) == 1
    assert modes[0].fn_hz == pytest.approx(FN_HZ, rel=FN_RTOL)
    assert modes[0].zeta == pytest.approx(ZETA, rel=FN_RTOL)


def test_three_axes_with_coherence_and_mode_lines_on_each():
    model = _sdof_model()
    fr = model_frequency_response(model)
    data = spectral_estimate(_sdof_data(model), "h1", nperseg=1024)
    modes = [(m.fn_hz, m.zeta) for m in model_modes(model, 0, 0)]
    fig = bode_figure(
        fr,
        data=data,
        modes=modes,
        coherent_bands=[(5.0, 200.0)],
        threshold=0.9,
        output_channel=("accel", "m/s^2"),
        input_channel=("force", "N"),
    )
    axes = fig.get_axes()
    assert len(axes) == 3
    for ax in axes:
        np.testing.assert_allclose(_mode_lines(ax), [FN_HZ], rtol=FN_RTOL)
        assert ax.get_xscale() == "log"
    labels = [t.get_text() for t in axes[0].texts if t.get_gid() == MODE_LABEL_GID]
    assert labels == [f"fn {modes[0][0]:.4g} Hz, ζ {modes[0][1]:.3g}"]
    mag, phase, coh = axes
    assert mag.get_ylabel() == "Magnitude [dB re 1 (m/s²)/N]"
    assert phase.get_ylabel() == "Phase [deg]" and coh.get_ylabel() == "Coherence [-]"
    assert coh.get_xlabel() == "Frequency [Hz]" and coh.get_ylim() == (0.0, 1.05)
    assert fig.get_suptitle() == "accel [m/s²] / force [N]"
    legend = [t.get_text() for t in mag.get_legend().get_texts()]
    assert legend == ["model (oe)", "data H1", "model 95 % band (delta)"]
    assert len(mag.collections) == 1  # the shaded band
    assert mag.get_xlim() == pytest.approx((fr.freq_hz[0], fr.freq_hz[-1]))


def test_two_axes_without_data_and_modes_outside_the_range_skipped():
    fr = model_frequency_response(_sdof_model(covariance=False), band=None)
    fig = bode_figure(fr, modes=[(FN_HZ, ZETA), (1e4, 0.1)])
    axes = fig.get_axes()
    assert len(axes) == 2
    for ax in axes:
        np.testing.assert_allclose(_mode_lines(ax), [FN_HZ])
    assert len(axes[0].collections) == 0  # no band


def test_two_axes_when_the_estimate_has_no_coherence():
    model = _sdof_model()
    data = spectral_estimate(_sdof_data(model), "etfe")  # raw ETFE: no coherence
    assert data.coherence is None
    assert len(bode_figure(model_frequency_response(model), data=data).get_axes()) == 2


def test_several_modes_of_one_pair():
    block = PolyBlock(np.polymul([1.0, -1.9, 0.95], MODE_A), [[0.0, 1.0]], [1.0], [1.0], [[1]], [0])
    model = Model("arx", 0.01, [FORCE], [ACCEL], poly=[block])
    modes = model_modes(model, 0, 0)
    expected = []
    for den in ([1.0, -1.9, 0.95], MODE_A):
        z = np.roots(den)
        s = np.log(z[np.imag(z) > 0][0]) / 0.01
        expected.append(abs(s) / (2 * np.pi))
    np.testing.assert_allclose([m.fn_hz for m in modes], sorted(expected), rtol=1e-9)
    fig = bode_figure(
        model_frequency_response(model, band=None), modes=[(m.fn_hz, m.zeta) for m in modes]
    )
    np.testing.assert_allclose(_mode_lines(fig.get_axes()[1]), sorted(expected), rtol=1e-9)


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_save_figure_writes_the_given_format_to_any_name(tmp_path, fmt):
    fig = bode_figure(model_frequency_response(_sdof_model(), band=None))
    path = tmp_path / "figure.part"
    save_figure(fig, path, fmt)
    head = path.read_bytes()[:64]
    assert head.startswith(b"\x89PNG") if fmt == "png" else b"<svg" in path.read_bytes()[:400]
    with pytest.raises(ValueError, match="unsupported"):
        save_figure(fig, tmp_path / "x.jpg", "jpg")


def test_one_plot_file_per_pair_for_mimo(tmp_path):
    blocks = [PolyBlock(MODE_A, [[0.0, 1.0], [0.0, 0.5]], [1.0], [1.0], [[1], [1]], [0, 0])] * 2
    ins = [Channel("f1", "N", role="input"), Channel("f2", "N", role="input")]
    outs = [Channel("x1", "m"), Channel("x 2", "m")]
    model = Model("arx", 0.01, ins, outs, poly=blocks)
    paths = [p for _, _, p in plot_paths(tmp_path, model, "svg")]
    assert [p.name for p in paths] == [
        "bode_x1-f1.svg", "bode_x1-f2.svg", "bode_x_2-f1.svg", "bode_x_2-f2.svg"
    ]  # fmt: skip
    assert all(p.parent == tmp_path for p in paths)
    assert [p.name for _, _, p in plot_paths(tmp_path, _sdof_model())] == ["bode.png"]
    with pytest.raises(OutputPathError):
        plot_paths(tmp_path, model, "pdf")


def test_pretty_unit():
    assert pretty_unit("m/s^2") == "m/s²" and pretty_unit("rad s^-1") == "rad s⁻¹"
