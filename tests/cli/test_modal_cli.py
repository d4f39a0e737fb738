"""The hammer-test pipeline on the command line: acquire a UFF58 recording, bode --method
impact to .uff and .csv, extract-params on the UFF58 FRF with the window's damping removed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sysdiag.cli.main import run

ROOT = Path(__file__).resolve().parents[2]
#: examples/hammer.uff's modes (make_hammer.py: bilinear discretisation at 1 kHz moves them
#: to 34.86 Hz and 114.8 Hz) and the damping ratio's tolerance after the correction.
FN_HZ = (34.86, 114.76)
FN_REL_TOL = 0.01
ZETA_ABS_TOL = 0.005
ZETAS = (0.02, 0.01)


@pytest.fixture
def hits(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(ROOT / "examples" / "hammer.uff", tmp_path / "hammer.uff")
    assert run(["acquire", "--from", "hammer.uff", "--input", "force_N",
                "--output", "accel_m_s2", "-o", "hits.h5", "-q"]) == 0  # fmt: skip
    return tmp_path


def test_impact_bode_and_modes_from_uff(hits, capsys):
    capsys.readouterr()
    code = run(["bode", "--data", "hits.h5", "--method", "impact", "--exp-window", "0.5",
                "-o", "frf.uff", "--json"])  # fmt: skip
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    assert [h["accepted"] for h in summary["hits"]] == [True, True, False, True]
    assert "double hit" in summary["hits"][2]["note"]
    assert summary["form"] == "accelerance" and summary["exp_window_tau_s"] > 0
    assert run(["extract-params", "frf.uff", "--template", "lscf", "--fmin", "10",
                "--fmax", "300", "-o", "modes.json", "-q"]) == 0  # fmt: skip
    modes = json.loads(Path("modes.json").read_text())
    sel = modes["lscf"]["selected"]
    assert len(sel) == 2
    for m, fn, zeta in zip(sel, FN_HZ, ZETAS, strict=True):
        assert abs(m["freq_hz"] / fn - 1) < FN_REL_TOL
        assert abs(m["damping_ratio"] - zeta) < ZETA_ABS_TOL
        assert m["windowed_damping_ratio"] > m["damping_ratio"]


def test_impact_csv_in_another_form(hits):
    assert run(["bode", "--data", "hits.h5", "--method", "impact", "--form", "mobility",
                "-o", "frf.csv", "-q"]) == 0  # fmt: skip
    from sysdiag.artifacts.frf_io import read_frf

    fr, _ = read_frf("frf.csv")
    assert fr.info["form"] == "mobility" and fr.info["form_converted_from"] == "accelerance"


def test_bode_without_model_needs_the_impact_method(hits):
    assert run(["bode", "--data", "hits.h5", "-o", "frf.csv", "-q"]) == 2


def test_extract_params_plots_the_automac_of_a_multi_output_frf(tmp_path, monkeypatch, capsys):
    import numpy as np
    from scipy.linalg import eigh

    from sysdiag.artifacts.uff_io import frf_datasets, write_uff
    from sysdiag.frequency.response import FrequencyResponse

    monkeypatch.chdir(tmp_path)
    K = 1000.0 * np.array([[2, -1, 0], [-1, 2, -1], [0, -1, 1]])
    w2, phi = eigh(K, np.eye(3))
    f = np.linspace(0.5, 15.0, 1500)
    s = 2j * np.pi * f[:, None]
    zeta = 0.01
    modal = 1.0 / (s**2 + 2 * zeta * np.sqrt(w2) * s + w2)  # (n, modes)
    h = np.einsum("im,jm,nm->nij", phi, phi[:1], modal) * s[:, :, None] ** 2
    fr = FrequencyResponse(f, h, "model", ["force_N"], [f"a{k}_m_s2" for k in range(3)])
    write_uff("chain.uff", frf_datasets(fr))
    capsys.readouterr()
    assert run(["extract-params", "chain.uff", "--template", "lscf", "-o", "p.json",
                "--plot", "plots"]) == 0  # fmt: skip
    assert "AutoMAC" in capsys.readouterr().out
    payload = json.loads(Path("p.json").read_text())
    mac = np.array(payload["mac"]["values"])
    assert mac.shape == (3, 3)
    np.testing.assert_allclose(np.diag(mac), 1.0, atol=1e-9)
    assert np.max(mac - np.eye(3)) < 0.5
    assert Path("plots/p_mac.png").is_file()
