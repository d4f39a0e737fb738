"""``identify --threads N`` is honest: the estimator of every structure runs with N BLAS threads
(PEM included, which pins its own limit), the model records N, and N does not change the
estimate beyond rounding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from sysdiag.artifacts.model_io import read_model

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"  # identify: OE, nb = 3, nf = 2, nk = 0
#: Threads may reorder BLAS reductions, which moves an estimate by rounding only.
SAME_ESTIMATE_ATOL = 1e-10


def _blas_threads() -> set[int]:
    return {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}


def _spy(monkeypatch, module, name: str) -> list[set[int]]:
    """Replace ``module.name`` by a wrapper noting the BLAS threads each call runs with."""
    seen: list[set[int]] = []
    original = getattr(module, name)

    def noting(*args, **kwargs):
        seen.append(_blas_threads())
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, noting)
    return seen


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    from sysdiag.cli.main import run

    path = tmp_path_factory.mktemp("threads") / "data.h5"
    assert run(["acquire", "-c", str(CONFIG), "-e", "estimation", "-o", str(path), "-q"]) == 0
    return path


def _identify(sysdiag, record, out: Path, threads: int, *extra) -> np.ndarray:
    r = sysdiag("identify", record, "-c", CONFIG, "-o", out, "--threads", threads, "-q", *extra)
    assert r.code == 0, r.err
    model, _ = read_model(out)
    assert model.info["blas_threads"] == threads
    return model.parameter_vector()


def test_pem_runs_with_the_requested_threads_and_gives_the_same_estimate(
    sysdiag, record, tmp_path, monkeypatch
):
    import sysdiag.identify.pem.estimator as pem

    seen = _spy(monkeypatch, pem, "_fit")
    theta2 = _identify(sysdiag, record, tmp_path / "m2.json", 2)
    theta1 = _identify(sysdiag, record, tmp_path / "m1.json", 1)
    assert seen == [{2}, {1}]
    np.testing.assert_allclose(theta2, theta1, rtol=0, atol=SAME_ESTIMATE_ATOL)


def test_arx_runs_with_the_requested_threads(sysdiag, record, tmp_path, monkeypatch):
    import sysdiag.identify.arx as arx

    seen = _spy(monkeypatch, arx, "fit_arx")
    theta2 = _identify(sysdiag, record, tmp_path / "a2.json", 2, "--set", "identify.structure=arx",
                       "--set", "identify.na=2")  # fmt: skip
    theta1 = _identify(sysdiag, record, tmp_path / "a1.json", 1, "--set", "identify.structure=arx",
                       "--set", "identify.na=2")  # fmt: skip
    assert seen == [{2}, {1}]
    np.testing.assert_allclose(theta2, theta1, rtol=0, atol=SAME_ESTIMATE_ATOL)


def test_pem_called_as_a_library_keeps_its_default_of_one_thread(record, monkeypatch):
    from threadpoolctl import threadpool_limits

    import sysdiag.identify.pem.estimator as pem
    from sysdiag.artifacts.dataset import read_dataset
    from sysdiag.identify.config import IdentifyConfig

    seen = _spy(monkeypatch, pem, "_fit")
    cfg = IdentifyConfig(structure="oe", nb=3, nf=2, nk=0)
    with threadpool_limits(limits=2, user_api="blas"):
        pem.fit_pem(read_dataset(record), cfg)
        pem.fit_pem(read_dataset(record), cfg, threads=2)
    assert seen == [{pem.BLAS_THREADS}, {2}]


def test_threads_below_one_is_a_usage_error(sysdiag, record, tmp_path):
    r = sysdiag("identify", record, "-c", CONFIG, "-o", tmp_path / "m.json", "--threads", 0)
    assert r.code == 2 and len(r.err_lines) == 1 and "--threads" in r.err
    assert not (tmp_path / "m.json").exists()
