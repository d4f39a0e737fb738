"""identify writes its model, export and trajectory all or none: an export that fails after the
model was written takes the model away again (make then sees no stale target)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"


def test_a_failing_export_leaves_no_model(sysdiag, tmp_path, monkeypatch):
    import sysdiag.pipeline.identify as runner

    data = tmp_path / "d.h5"
    assert sysdiag("acquire", "-c", CONFIG, "-e", "estimation", "-o", data, "-q").code == 0

    def broken(path, model, envelope=None):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(runner, "export_mat", broken)
    r = sysdiag("identify", data, "-c", CONFIG, "-o", tmp_path / "m.json", "--export",
                tmp_path / "m.mat")  # fmt: skip
    assert r.code != 0 and len(r.err_lines) == 1
    assert not (tmp_path / "m.json").exists()
