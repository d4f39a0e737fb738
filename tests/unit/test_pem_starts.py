"""Several PEM starts (issue 14, item 5): a high-order OE whose default start ends in a local
minimum on some seeds, where the ARX, IV and subspace starts find the global one.

The plant is OE(4,4,1) with two lightly damped modes (poles 0.99 at +/-0.3 rad and 0.98 at
+/-0.9 rad), white input, 1000 samples, white output noise at 5 dB SNR. The reference minimum is
the search started from the true parameters. Measured on seeds 0-9: the Steiglitz-McBride start
alone stops above it (by 1.3-7.8 % of the loss) on seeds 1, 3, 5, 7, 8, 9; the multi-start
reaches it on all ten, and its noise-free response error (NRMSE) falls from 0.097-0.152 to
0.039-0.061 on those six.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem, minimize
from sysdiag.identify.pem.start import start_candidates, wants_multi_start
from sysdiag.model.types import PolyOrders

N = 1000
SNR_DB = 5.0
B_TRUE = np.array([1.0, -0.5, 0.3, 0.2])
SEEDS = range(10)
#: Seeds where the single default start ends in a local minimum (measured, see above).
LOCAL_SEEDS = (1, 3, 5, 7, 8, 9)
#: A loss this much (relative) above the reference minimum is another minimum.
LOCAL_MIN_RTOL = 5e-3
#: The multi-start's loss equals the reference minimum to this (relative).
SAME_MIN_RTOL = 1e-6
#: Its noise-free response error on the local-minimum seeds is at most this fraction of the
#: single start's (measured: 0.36-0.62).
NRMSE_GAIN = 0.7
ORDERS = PolyOrders(0, (4,), 0, 0, (4,), (1,))


def _mode(r: float, theta: float) -> np.ndarray:
    return np.real(np.poly([r * np.exp(1j * theta), r * np.exp(-1j * theta)]))


F_TRUE = np.convolve(_mode(0.99, 0.3), _mode(0.98, 0.9))


def _data(seed: int):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(N)
    x = lfilter(np.r_[0.0, B_TRUE], F_TRUE, u)
    y = x + rng.standard_normal(N) * np.std(x) * 10 ** (-SNR_DB / 20)
    return IOData(u[:, None], y[:, None], 1.0), u, x


def _cfg(starts: str) -> IdentifyConfig:
    return IdentifyConfig(
        structure="oe", nb=4, nf=4, nk=1, starts=starts, max_iter=200, allow_unconverged=True
    )


def _nrmse(model, u, x) -> float:
    b = model.poly[0]
    xs = lfilter(np.r_[0.0, b.B[0]], b.F[0], u)
    return float(np.sqrt(np.mean((xs - x) ** 2)) / np.std(x))


@pytest.fixture(scope="module")
def results():
    out = {}
    for seed in SEEDS:
        data, u, x = _data(seed)
        recs = [(u[None, :].copy(), data.y[:, 0].copy())]
        ref = minimize(np.r_[B_TRUE, F_TRUE[1:]], ORDERS, recs, 200, 1e-8)
        single, multi = fit_pem(data, _cfg("single")), fit_pem(data, _cfg("auto"))
        out[seed] = {
            "ref": ref.sse / ref.n_samples,
            "single": single,
            "multi": multi,
            "nrmse": (_nrmse(single, u, x), _nrmse(multi, u, x)),
        }
    return out


def test_single_start_ends_in_a_local_minimum_on_some_seeds(results):
    local = [
        s for s, r in results.items() if r["single"].fit["loss"] > r["ref"] * (1 + LOCAL_MIN_RTOL)
    ]
    assert tuple(local) == LOCAL_SEEDS


def test_multi_start_finds_the_reference_minimum_on_every_seed(results):
    for seed, r in results.items():
        loss = r["multi"].fit["loss"]
        assert loss <= r["ref"] * (1 + SAME_MIN_RTOL), (seed, loss, r["ref"])
        assert r["multi"].info["converged"]


def test_multi_start_models_are_better_where_the_single_start_was_stuck(results):
    for seed in LOCAL_SEEDS:
        single, multi = results[seed]["nrmse"]
        assert multi <= NRMSE_GAIN * single, (seed, single, multi)


def test_the_winning_start_is_recorded(results):
    names = {"smb", "iv", "arx", "subspace"}
    for seed, r in results.items():
        info = r["multi"].info
        tried = info["per_output"][0]["starts"]
        assert [t["init"] for t in tried] == ["smb", "iv", "arx", "subspace"]
        assert info["start_won"] == info["init"] in names and info["starts"] == "auto"
        won = min(t["loss"] for t in tried if t["loss"] is not None)
        assert r["multi"].fit["loss"] == pytest.approx(won, rel=SAME_MIN_RTOL)
        if seed in LOCAL_SEEDS:
            assert info["init"] != "smb"
        assert r["single"].info["per_output"][0]["starts"] == []
        assert r["single"].info["init"] == "smb"


def test_auto_tries_several_starts_only_for_high_order_transfers():
    low = PolyOrders(0, (2,), 0, 0, (2,), (1,))
    assert not wants_multi_start(low, "auto") and wants_multi_start(low, "all")
    assert wants_multi_start(ORDERS, "auto") and not wants_multi_start(ORDERS, "single")
    data, u, _ = _data(0)
    recs = [(u[None, :].copy(), data.y[:, 0].copy())]
    assert len(start_candidates("oe", low, recs, "auto", "auto")) == 1
    assert [n for _, n in start_candidates("oe", low, recs, "auto", "all")] == [
        "smb", "iv", "arx", "subspace",
    ]  # fmt: skip


def test_armax_and_bj_multi_start_include_the_subspace_start():
    data, u, _ = _data(2)
    recs = [(u[None, :].copy(), data.y[:, 0].copy())]
    armax = PolyOrders(4, (4,), 2, 0, (0,), (1,))
    names = [n for _, n in start_candidates("armax", armax, recs, "auto", "all")]
    assert names[0] == "hannan_rissanen" and "subspace" in names and "iv" in names
    bj = PolyOrders(0, (4,), 1, 1, (4,), (1,))
    names = [n for _, n in start_candidates("bj", bj, recs, "auto", "all")]
    assert names[0] == "sriv" and "subspace" in names and "arx" in names
    model = fit_pem(data, IdentifyConfig(structure="bj", nb=4, nc=1, nd=1, nf=4, nk=1))
    assert len(model.info["per_output"][0]["starts"]) == len(names)
