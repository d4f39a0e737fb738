"""Estimators, ``fit(records, config) -> FitResult`` for every structure through one table
(:mod:`.registry`): ARX, IV4, order and delay search here; PEM, recursive and subspace methods in
their subpackages.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "registry": ["ESTIMATORS", "FitResult", "fit"],
        "config": ["IdentifyConfig"],
        "arx": ["fit_arx"],
        "iv": ["fit_iv"],
        "order": ["estimate_delay", "select_order"],
    },
)
