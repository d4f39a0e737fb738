"""The one model type every estimator returns, and what needs nothing but a model: simulation and
k-step prediction, the state-space engine, poles as modes, delta-method uncertainty.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "types": ["Model", "PolyBlock", "PolyOrders", "StateSpaceBlock"],
        "simulate": ["predict", "residuals"],
        "poles": [
            "PoleModes",
            "continuous_poles",
            "frequency_damping",
            "pole_modes",
            "slowest_time_constant",
        ],
        "statespace": ["simulate_discrete_ss"],
        "realize": ["noise_transfer", "realize"],
        "delta": ["delta_method", "model_with_parameters"],
    },
)
