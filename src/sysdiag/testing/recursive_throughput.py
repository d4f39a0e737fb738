"""Samples per second of the recursive estimators on a synthetic record.

Test and benchmark support, not public API: the test suite checks that it runs; call it by hand
to compare the plain-Python and the numba-compiled kernels.
"""

from __future__ import annotations

import time

import numpy as np
from scipy import signal

from sysdiag.data import IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.recursive.estimators import fit_recursive

#: Samples of the untimed warm-up run (triggers the numba compilation when jit is on).
WARMUP_SAMPLES = 100


def throughput(
    method: str = "rls",
    n_samples: int = 1_000_000,
    n_params: int = 8,
    jit: bool | None = None,
    seed: int = 0,
) -> float:
    """Samples per second of :func:`~sysdiag.identify.recursive.estimators.fit_recursive`.

    Parameters
    ----------
    method : {"rls", "kalman", "prefiltered", "gradient"}
        The recursion (the last two are the rpem forms).
    n_samples : int, optional
        Record length.
    n_params : int, optional
        Even number of parameters: ``na = nb = n_params / 2`` (ARX) or ``nb = nf = n_params /
        2`` (OE), one input and one output.
    jit : bool, optional
        As in ``fit_recursive``; compilation happens on a short warm-up run, not timed.
    seed : int, optional
        Seed of the white input and noise.

    Returns
    -------
    float
        ``n_samples`` divided by the wall-clock time of one estimation.
    """
    half = n_params // 2
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n_samples)
    radii = np.linspace(0.9, 0.5, half)
    poles = radii * np.exp(1j * np.linspace(0.3, 2.5, half))
    den = np.real(np.poly(np.concatenate([poles[: (half + 1) // 2], poles[: half // 2].conj()])))
    y = signal.lfilter(np.r_[0.0, np.ones(half)], den, u) + 0.1 * rng.standard_normal(n_samples)
    data = IOData(u, y, 1.0)
    if method in ("rls", "kalman"):
        cfg = IdentifyConfig(structure="rls", rls_method=method, na=half, nb=half, nk=1,
                             forgetting=0.999, drift=1e-8)  # fmt: skip
        kw = {}
    else:
        cfg = IdentifyConfig(structure="rls", rls_method="rpem", nb=half, nf=half, nk=1,
                             forgetting=0.999)  # fmt: skip
        kw = {"oe_form": method}
    fit_recursive(data.select(0, WARMUP_SAMPLES), cfg, jit=jit, **kw)
    start = time.perf_counter()
    fit_recursive(data, cfg, jit=jit, **kw)
    return n_samples / (time.perf_counter() - start)
