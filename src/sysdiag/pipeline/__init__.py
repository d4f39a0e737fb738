"""One runner per command: files and config in, artifacts out (reading, checks of the inputs and
outputs, the envelope, atomic writes). No numerics, no click, no rich.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "acquire": ["run_acquire"],
        "identify": ["run_identify"],
        "bode": ["run_bode"],
        "extract_params": ["run_extract_params"],
        "validate": ["run_validate"],
        "diagnose": ["run_diagnose"],
        "shape": ["run_shape"],
        "pid": ["run_pid"],
    },
)
