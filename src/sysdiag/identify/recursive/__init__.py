"""Recursive estimation sample by sample (RLS, its Kalman form, recursive OE): the per-output
driver, the kernels (compiled with numba when present), their shared steps, and parameter
trajectories.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "estimators": ["fit_recursive"],
        "trajectory": ["RecursiveTrajectory"],
    },
)
