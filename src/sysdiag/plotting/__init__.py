"""Matplotlib (Agg) figures drawn from result objects: Bode, validation, diagnosis, modal, shaping
and PID plots, and the atomic figure writer they share. Draws; computes nothing.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "common": ["save_figure", "write_figure"],
        "bode": ["bode_figure"],
        "validation": ["write_validation_plots"],
        "diagnosis": ["save_diagnosis_plots"],
        "modal": ["plot_pole_zero", "plot_stabilization"],
        "control": ["save_pid_plots", "save_shape_plots"],
    },
)
