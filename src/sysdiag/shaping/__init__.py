"""Command shaping from a model's modes: filter and impulse-shaper design, the commands they shape,
and the judgement of each shaped command (residual vibration, move time, robustness).
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "design": ["Shaper", "TargetMode"],
        "evaluate": ["evaluate"],
        "config": ["ShapeConfig"],
    },
)
