"""Write ``hammer.uff``: a simulated impact-hammer test as UFF58 time records.

A two-mode structure (35 Hz, damping ratio 0.02; 120 Hz, 0.01; accelerance per unit modal
mass 1 and 0.5) hit four times, one second apart, by 3 ms half-sine pulses of about 100 N at
1000 Hz; the third hit bounces (a second, smaller pulse 8 ms after the first), so the impact
method rejects it. Gaussian noise (seed 7) on both channels. ``python examples/make_hammer.py``
writes the file again, byte for byte.
"""

from pathlib import Path

import numpy as np
from scipy import signal

from sysdiag.artifacts.uff_io import time_datasets, write_uff

FS = 1000.0
MODES = ((35.0, 0.02, 1.0), (120.0, 0.01, 0.5))


def hammer_record(seed: int = 7):
    rng = np.random.default_rng(seed)
    t = np.arange(int(4.2 * FS)) / FS
    force = np.zeros_like(t)
    pulse = np.sin(np.pi * np.arange(4) / 3)  # 3 ms half sine
    for k, (t0, amp) in enumerate(((0.1, 100.0), (1.1, 90.0), (2.1, 110.0), (3.1, 95.0))):
        i = int(round(t0 * FS))
        force[i : i + 4] += amp * pulse
        if k == 2:
            force[i + 8 : i + 12] += 0.3 * amp * pulse
    accel = np.zeros_like(t)
    for fn, zeta, gain in MODES:
        wn = 2 * np.pi * fn
        # acceleration of a unit-mass mode: s^2 / (s^2 + 2 zeta wn s + wn^2)
        sys = signal.cont2discrete(([gain, 0, 0], [1, 2 * zeta * wn, wn**2]), 1 / FS, "bilinear")
        accel += signal.lfilter(np.ravel(sys[0]), sys[1], force)
    force += 0.05 * rng.standard_normal(t.size)
    accel += 0.02 * rng.standard_normal(t.size)
    return t, force, accel


if __name__ == "__main__":
    t, force, accel = hammer_record()
    out = Path(__file__).with_name("hammer.uff")
    write_uff(out, time_datasets(t, ["force_N", "accel_m_s2"], np.column_stack([force, accel])))
    print(f"wrote {out}")
