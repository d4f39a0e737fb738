"""Write the example recordings ``rig_raw.csv`` and ``shaker.mat`` (deterministic, seed 7).

``rig_raw.csv`` is what a DAQ gives for the nozzle rig (m = 2 kg, k = 6000 N/m, c = 5 N s/m,
500 Hz, 10 s): the force in N, the accelerometer in volts (100 mV/g) and the displacement in mm.
``shaker.mat`` is a shaker test stored the MATLAB way: ``Force`` (1 x N, N) and ``Acceleration``
(3 x N, m/s^2: the drive point and two points on a 3-mass chain), 400 Hz, 10 s.

Run from the project root: ``python examples/make_examples.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.io
import scipy.signal

HERE = Path(__file__).parent
G = 9.80665
SEED = 7


def _state_space(m: np.ndarray, k: np.ndarray, c: np.ndarray):
    """Continuous A, B of a mass chain driven at its first mass (states: positions, speeds)."""
    n = m.size
    minv = np.diag(1.0 / m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    b = np.zeros((2 * n, 1))
    b[n, 0] = 1.0 / m[0]
    return a, b, minv


def rig_raw(rng: np.random.Generator) -> None:
    """The SDOF rig: force N, accelerometer V (100 mV/g), displacement mm."""
    ts, n = 0.002, 5000
    a, b, _ = _state_space(np.array([2.0]), np.array([[6000.0]]), np.array([[5.0]]))
    c = np.vstack([a[1:2], [[1.0, 0.0]]])  # acceleration, displacement
    d = np.vstack([b[1:2], [[0.0]]])
    force = 10.0 * rng.standard_normal(n)
    t = ts * np.arange(n)
    _, y, _ = scipy.signal.lsim((a, b, c, d), force, t, interp=False)
    accel = y[:, 0] + 0.05 * np.std(y[:, 0]) * rng.standard_normal(n)
    disp = y[:, 1] + 0.02 * np.std(y[:, 1]) * rng.standard_normal(n)
    volts = accel / G * 0.1  # 100 mV per g
    rows = np.column_stack([t, force, volts, 1e3 * disp])
    header = "time_s,force_N,accel_raw,disp_mm"
    np.savetxt(HERE / "rig_raw.csv", rows, delimiter=",", header=header, comments="", fmt="%.9g")


def shaker_mat(rng: np.random.Generator) -> None:
    """A 3-mass chain on a shaker: Force (1 x N) and Acceleration (3 x N) as MATLAB stores them."""
    ts, n = 1 / 400, 4000
    m = np.array([1.0, 0.8, 0.6])
    k = 4e4 * np.array([[2, -1, 0], [-1, 2, -1], [0, -1, 1]], dtype=float)
    c = 2e-4 * k + 0.5 * np.diag(m)
    a, b, minv = _state_space(m, k, c)
    cc, dd = a[3:], b[3:]  # accelerations of the three masses
    force = 20.0 * rng.standard_normal(n)
    t = ts * np.arange(n)
    _, y, _ = scipy.signal.lsim((a, b, cc, dd), force, t, interp=False)
    y = y + 0.02 * np.std(y, axis=0) * rng.standard_normal(y.shape)
    path = HERE / "shaker.mat"
    scipy.io.savemat(path, {"Force": force[None, :], "Acceleration": y.T, "Fs": 1 / ts})
    with open(path, "r+b") as fh:  # the header holds the creation time: fix it
        fh.write(b"MATLAB 5.0 MAT-file, sysdiag example".ljust(116))


if __name__ == "__main__":
    generator = np.random.default_rng(SEED)
    rig_raw(generator)
    shaker_mat(generator)
