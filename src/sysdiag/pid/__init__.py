"""PID control of a model or a configured plant: the sampled controller and its loop, tuning rules
and the Ms-constrained optimiser, loop metrics, and cross-checks against python-control.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "loop": ["Pid", "simulate_loop"],
        "plant": ["LoopPlant"],
        "design": ["tune_and_verify"],
        "config": ["PidConfig"],
    },
)
