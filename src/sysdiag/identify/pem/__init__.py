"""The prediction-error method for ARMAX, OE, BJ and the general polynomial model: starting
points, the predictor's exact gradient, and the damped Gauss-Newton search.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "estimator": ["fit_pem"],
        "start": ["initial_polys"],
    },
)
