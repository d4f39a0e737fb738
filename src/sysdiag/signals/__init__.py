"""Excitation signals: one config model per type (PRBS, multisine, chirp, 3211, ...), the generator
with amplitude and rate limits, and each signal's figures of merit.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "config": ["parse_signal"],
        "generate": ["apply_limits", "generate", "signal_duration"],
        "summary": ["SignalSummary", "summarize"],
    },
)
