"""Model validation: residual whiteness and independence, fit on validation data, PSD and coherence,
checks of the model itself, and the verdict.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "validate": ["DatasetResult", "ValidationReport"],
        "config": ["ValidateConfig"],
    },
)
