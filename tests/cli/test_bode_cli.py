"""``sysdiag bode`` through the command line: the frf artifacts against independent truths
(python-control for the model, the true SDOF plant for the data), plots, summary, bad input."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest

from sysdiag.artifacts.frf_io import read_frf
from sysdiag.artifacts.model_io import read_model
from sysdiag.cli.main import run

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_USAGE, EXIT_ESTIMATION, EXIT_INTERNAL = 2, 3, 4
MODEL_DB_TOL = 1e-9  # model magnitude vs python-control, dB
DATA_DB_TOL = 1.0  # H1 vs the true SDOF FRF where the coherence is high, dB
DATA_COHERENCE = 0.95
DATA_BAND_HZ = (5.0, 200.0)
MIN_COMPARED_BINS = 100  # the comparison must cover most of the band, not a few bins
FN_HZ = 8.72  # sqrt(k / m) / (2 pi) of the nozzle, m = 2, k = 6000
FN_TOL_HZ = 0.1
SDOF = {"m": 2.0, "c": 5.0, "k": 6000.0}
TS = 0.002
NPERSEG = "1024"  # 0.49 Hz resolution, 18 segments: a random error well below 1 dB
#: The channel pair as commands name it, and as the frf CSV columns name it (with units).
PAIR = "accel/force"
COLUMNS = "accel_m_s2/force_N"
#: The true accelerance peak of the nozzle (continuous plant): at fn / sqrt(1 - 2 zeta^2), of
#: level 1 / (2 zeta sqrt(1 - zeta^2) m): 8.722 Hz, 20.79 dB.
TRUE_ZETA = SDOF["c"] / (2 * np.sqrt(SDOF["k"] * SDOF["m"]))
TRUE_PEAK_HZ = np.sqrt(SDOF["k"] / SDOF["m"]) / (2 * np.pi) / np.sqrt(1 - 2 * TRUE_ZETA**2)
TRUE_PEAK_DB = 20 * np.log10(1 / (2 * TRUE_ZETA * np.sqrt(1 - TRUE_ZETA**2) * SDOF["m"]))
PEAK_FREQ_REL = 0.01
PEAK_LEVEL_DB = 1.0
PEAK_BIAS_WARN_DB = 1.0  # bode warns beyond it (sysdiag.frequency.resolution)


@pytest.fixture(scope="module")
def nozzle(tmp_path_factory):
    """A nozzle dataset and its OE model, made through the command line."""
    tmp = tmp_path_factory.mktemp("nozzle")
    data, model = tmp / "data.h5", tmp / "model.json"
    cfg = str(CONFIGS / "nozzle.yaml")
    assert run(["acquire", "-c", cfg, "-e", "estimation", "-o", str(data), "-q"]) == 0
    assert run(["identify", str(data), "-c", cfg, "-o", str(model), "-q"]) == 0
    return data, model


@pytest.fixture(scope="module")
def bode_png(nozzle, tmp_path_factory):
    """``bode --data --plot DIR`` (the frf's own folder) run once for the tests that only read
    its outputs; the SISO plot is DIR/bode.png."""
    data, model = nozzle
    out = tmp_path_factory.mktemp("bode")
    frf = out / "frf.csv"
    args = ["bode", model, "--data", data, "-o", frf, "--plot", out, "--nperseg", NPERSEG, "-q"]
    assert run([str(a) for a in args]) == 0
    return frf, out / "frf_data.csv", out / "bode.png"


def _true_accel_frf(freq_hz: np.ndarray) -> np.ndarray:
    plant = control.tf([1.0, 0.0, 0.0], [SDOF["m"], SDOF["c"], SDOF["k"]])
    g = control.c2d(plant, TS, "zoh")
    return np.asarray(g(np.exp(2j * np.pi * freq_hz * TS)))


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def test_model_magnitude_equals_python_control(nozzle, bode_png):
    _, model_path = nozzle
    frame = pd.read_csv(bode_png[0], comment="#")
    f = frame["freq_hz"].to_numpy()
    model, _ = read_model(model_path)
    resp = control.frequency_response(model.to_control(), 2 * np.pi * f)
    expected = 20 * np.log10(np.abs(np.asarray(resp.complex)).reshape(-1))
    got = frame[f"mag_db_{COLUMNS}"].to_numpy()
    assert f.size == 500 and f[-1] == pytest.approx(0.5 / TS)
    np.testing.assert_allclose(got, expected, rtol=0, atol=MODEL_DB_TOL)
    assert np.all(frame[f"mag_db_low_{COLUMNS}"] <= got) and np.all(
        frame[f"mag_db_high_{COLUMNS}"] >= got
    )


def test_data_h1_matches_true_sdof_where_coherent(bode_png):
    frame = pd.read_csv(bode_png[1], comment="#")
    f = frame["freq_hz"].to_numpy()
    coherent = frame[f"coherence_{COLUMNS}"].to_numpy() > DATA_COHERENCE
    mask = coherent & (f > DATA_BAND_HZ[0]) & (f < DATA_BAND_HZ[1])
    assert mask.sum() >= MIN_COMPARED_BINS
    truth_db = 20 * np.log10(np.abs(_true_accel_frf(f[mask])))
    error = np.abs(frame[f"mag_db_{COLUMNS}"].to_numpy()[mask] - truth_db)
    assert error.max() < DATA_DB_TOL


def test_artifacts_envelope_and_companions(nozzle, bode_png):
    data, model = nozzle
    fr, env = read_frf(bode_png[0])
    dfr, denv = read_frf(bode_png[1])
    assert env["kind"] == denv["kind"] == "frf"
    paths = [i["path"] for i in env["inputs"]]
    assert paths == [Path(model).name, Path(data).name]
    assert all(len(i["sha256"]) == 64 for i in env["inputs"])
    assert env["config"]["bode"]["method"] == "h1" and env["config"]["bode"]["nperseg"] == 1024
    assert env["seed"] == 0
    assert fr.method == "model" and fr.band_method == "delta"
    assert dfr.method == "h1" and dfr.coherence is not None
    assert fr.info["companion"] == "frf_data.csv" and dfr.info["companion"] == "frf.csv"


def test_png_plot_is_a_valid_image(bode_png):
    import matplotlib.image

    png = bode_png[2]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    height, width, channels = matplotlib.image.imread(png).shape
    assert height > 0 and width > 0 and channels in (3, 4)


def test_svg_plot_in_a_new_folder(nozzle, tmp_path):
    data, model = nozzle
    plots = tmp_path / "plots"
    code = run([str(a) for a in ["bode", model, "--data", data, "-o", tmp_path / "f.csv",
                                 "--plot", plots, "--plot-format", "svg", "-q"]])  # fmt: skip
    assert code == 0
    svg = plots / "bode.svg"
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg") and svg.stat().st_size > 0
    assert _files(tmp_path) == {"f.csv", "f_data.csv", "plots"}
    assert _files(plots) == {"bode.svg"}


def test_plot_names_a_folder_not_a_file(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    taken = tmp_path / "bode.png"
    taken.write_bytes(b"")
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv", "--plot", taken)
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "folder" in r.err
    assert _files(tmp_path) == {"bode.png"}
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv", "--plot", tmp_path, "--plot-format", "pdf")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "--plot-format" in r.err


def test_json_summary(sysdiag, nozzle, tmp_path):
    data, model = nozzle
    r = sysdiag("bode", model, "--data", data, "-o", tmp_path / "f.csv", "--json")
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    pair = payload["pairs"][PAIR]
    assert pair["model"]["peak_hz"] == pytest.approx(FN_HZ, abs=FN_TOL_HZ)
    assert pair["model"]["modes"][0]["fn_hz"] == pytest.approx(FN_HZ, abs=FN_TOL_HZ)
    assert pair["model"]["band_method"] == "delta"
    bands = pair["data"]["coherent_bands"]
    assert bands and all(lo <= hi for lo, hi in bands)
    assert payload["files"] == {
        "frf": (tmp_path / "f.csv").as_posix(),
        "frf_data": (tmp_path / "f_data.csv").as_posix(),
        "plots": [],
    }


@pytest.mark.parametrize("method", ["h1", "spa"])
def test_default_data_peak_is_the_true_resonance(sysdiag, nozzle, tmp_path, method):
    """Issue 11 item 4: with the default segment (lag) the data's peak is the resonance of the
    simulated plant; it was 8.33 Hz / 14.3 dB for h1 (the edge of a coherent band, 0.225 Hz
    resolution) and none near it for spa (lag 30, coherent above 25 Hz). Measured: h1 20.86 dB
    at 8.716 Hz (5000 samples), spa 20.83 dB at 8.722 Hz (lag 5325)."""
    data, model = nozzle
    out = tmp_path / "f.csv"
    r = sysdiag("bode", model, "--data", data, "--method", method, "-o", out, "--json")
    assert r.code == 0, r.err
    assert r.err == ""  # no warning: the resolution suits the mode
    d = json.loads(r.out)["pairs"][PAIR]["data"]
    assert abs(d["peak_hz"] / TRUE_PEAK_HZ - 1) <= PEAK_FREQ_REL, d["peak_hz"]
    assert abs(d["peak_db"] - TRUE_PEAK_DB) <= PEAK_LEVEL_DB, d["peak_db"]
    assert d["peak_note"] is None and d["setting_from"].startswith("modes")
    (mode,) = d["modes"]
    assert abs(mode["peak_bias_db"]) < PEAK_BIAS_WARN_DB


def test_a_too_coarse_segment_warns_and_reports_no_peak(sysdiag, nozzle, tmp_path):
    data, model = nozzle
    args = ["bode", model, "--data", data, "--nperseg", "2222", "-o", tmp_path / "f.csv"]
    r = sysdiag(*args, "--json")
    assert r.code == 0, r.err
    d = json.loads(r.out)["pairs"][PAIR]["data"]
    assert d["peak_hz"] is None and d["peak_db"] is None
    assert "edge of the coherent band" in d["peak_note"] and d["setting_from"] == "given"
    assert "too coarse for the mode at 8.717 Hz" in r.err
    assert "smoothed down by about 2.2 dB" in r.err and "no resolved peak" in r.err
    for p in (tmp_path / "f.csv", tmp_path / "f_data.csv"):
        p.unlink()
    r = sysdiag(*args)
    assert r.code == 0 and "not resolved" in r.out and "2222 samples (as given)" in r.out


def test_table_for_a_person(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv", "--confidence-band", "montecarlo")
    assert r.code == 0, r.err
    for text in ("peak", "DC gain", "modes", "montecarlo 95 %", PAIR):
        assert text in r.out
    assert r.err == ""


def test_grid_flags(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    out = tmp_path / "f.csv"
    args = ["--points", "50", "--linear", "--fmin", "1", "--fmax", "100"]
    args += ["--confidence-band", "none"]
    r = sysdiag("bode", model, "-o", out, *args, "-q")
    assert r.code == 0, r.err
    fr, env = read_frf(out)
    np.testing.assert_allclose(fr.freq_hz, np.linspace(1.0, 100.0, 50), rtol=1e-12)
    assert not fr.has_band and env["config"]["bode"]["scale"] == "linear"


def test_old_band_spelling_is_a_hidden_alias(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv", "--band", "none", "--json")
    assert r.code == 0, r.err
    assert "--band is now --confidence-band" in r.err
    assert not read_frf(tmp_path / "f.csv")[0].has_band
    assert "--band " not in sysdiag("bode", "--help").out


def test_welch_and_spa_settings_have_flags(sysdiag, nozzle, tmp_path):
    data, model = nozzle
    out = tmp_path / "f.csv"
    flags = ["--nperseg", "512", "--overlap", "128", "--window", "hamming"]
    r = sysdiag("bode", model, "--data", data, "-o", out, *flags, "-q")
    assert r.code == 0, r.err
    cfg = read_frf(out)[1]["config"]["bode"]
    assert (cfg["nperseg"], cfg["noverlap"], cfg["window"]) == (512, 128, "hamming")
    fr = read_frf(tmp_path / "f_data.csv")[0]
    # 512-sample segments at ts 0.002 s: lines every 1/(512 * 0.002) Hz
    np.testing.assert_allclose(np.diff(fr.freq_hz[:3]), 1 / (512 * 0.002), rtol=1e-9)
    r = sysdiag("bode", model, "--data", data, "-o", out, "--method", "spa", "--lag", "77", "-q")
    assert r.code == 0, r.err
    assert read_frf(out)[1]["config"]["bode"]["lag"] == 77


def test_same_inputs_give_byte_identical_csv(nozzle, tmp_path):
    data, model = nozzle
    folders = [tmp_path / "a", tmp_path / "b"]
    for folder in folders:
        folder.mkdir()
        args = ["bode", model, "--data", data, "-o", folder / "frf.csv"]
        args += ["--confidence-band", "montecarlo"]
        assert run([str(a) for a in [*args, "-q"]]) == 0
    for name in ("frf.csv", "frf_data.csv"):
        assert (folders[0] / name).read_bytes() == (folders[1] / name).read_bytes()


def _other_channels_dataset(folder: Path) -> Path:
    path = folder / "displacement.h5"
    cfg = str(CONFIGS / "nozzle-displacement.yaml")
    assert run(["acquire", "-c", cfg, "-e", "estimation", "-o", str(path), "-q"]) == 0
    return path


@pytest.mark.parametrize(
    "case", ["dataset_as_model", "model_as_data", "file_as_folder", "channels"]
)
def test_bad_input_is_exit_2_one_line_nothing_left(sysdiag, nozzle, tmp_path, case):
    data, model = nozzle
    work = tmp_path / "work"
    work.mkdir()
    out = work / "frf.csv"
    if case == "dataset_as_model":
        args, named = [data, "-o", out], data.name
    elif case == "model_as_data":
        args, named = [model, "--data", model, "-o", out], model.name
    elif case == "file_as_folder":
        out = model / "frf.csv"
        args, named = [model, "-o", out], "not a folder"
    else:
        other = _other_channels_dataset(tmp_path)
        args, named = [model, "--data", other, "-o", out], other.name
    r = sysdiag("bode", *args, "--plot", work / "plots")
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and r.err_lines[0].startswith("error: ")
    assert named in r.err
    if case == "channels":
        assert "'accel' (m/s^2)" in r.err and "'disp' (m)" in r.err
    assert _files(work) == set()


def test_failed_plot_leaves_no_partial_output(sysdiag, nozzle, tmp_path, monkeypatch):
    from sysdiag.plotting import common as plotting  # where pipeline/bode.py takes save_figure

    def broken(fig, path, fmt):
        Path(path).write_bytes(b"half a picture")
        raise RuntimeError("disk full")

    monkeypatch.setattr(plotting, "save_figure", broken)
    data, model = nozzle
    r = sysdiag(
        "bode", model, "--data", data, "-o", tmp_path / "f.csv", "--plot", tmp_path / "plots"
    )
    assert r.code == EXIT_INTERNAL and len(r.err_lines) == 1
    assert _files(tmp_path) == set()  # nor the plot folder the run created


def test_no_coherent_band_warns_or_exits_3(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    noisy = tmp_path / "noisy.h5"
    overrides = ["--set", "acquire.noise.snr_db=-30", "--set", "acquire.noise.seed=3"]
    cfg = CONFIGS / "nozzle.yaml"
    assert (
        sysdiag("acquire", "-c", cfg, "-e", "estimation", *overrides, "-o", noisy, "-q").code == 0
    )
    out = tmp_path / "f.csv"
    r = sysdiag("bode", model, "--data", noisy, "-o", out, "--json")
    assert r.code == 0
    assert len(r.err_lines) == 1 and "warning: " in r.err and "no coherent band" in r.err
    data = json.loads(r.out)["pairs"][PAIR]["data"]
    assert data["coherent_bands"] == [] and "no coherent band" in data["no_coherent_band"]
    out.unlink()
    (tmp_path / "f_data.csv").unlink()
    r = sysdiag("bode", model, "--data", noisy, "-o", out, "--require-coherence")
    assert r.code == EXIT_ESTIMATION
    assert len(r.err_lines) == 1 and "no coherent band" in r.err and "largest coherence" in r.err
    assert not out.exists()


def test_periodic_needs_a_period(sysdiag, nozzle, tmp_path):
    data, model = nozzle
    r = sysdiag("bode", model, "--data", data, "--method", "periodic", "-o", tmp_path / "f.csv")
    assert r.code == EXIT_USAGE and "bode.period_samples" in r.err and len(r.err_lines) == 1


def test_help_has_examples(sysdiag):
    r = sysdiag("bode", "--help")
    assert r.code == 0
    assert "$ sysdiag bode" in r.out and "_data.csv" in r.out and "--require-coherence" in r.out
