"""Statistical tests shared by validation and diagnosis: residual whiteness (Ljung-Box) and the
split of a false-alarm rate over several tests.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "whiteness": ["LjungBox", "autocorrelation", "ljung_box"],
        "multiple": ["alpha_split"],
    },
)
