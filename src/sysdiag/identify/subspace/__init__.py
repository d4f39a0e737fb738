"""Subspace identification (MOESP, N4SID) of innovations-form state-space models: the chunked
block-Hankel compression and the realisation from its R factor.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "estimators": ["fit_subspace"],
    },
)
