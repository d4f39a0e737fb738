"""Where a dataset comes from: file import (CSV, HDF5, MAT, TDMS, LVM, NPY), serial streaming, data
checks and streaming repairs, and the ``acquire:`` config section.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "config": ["AcquireConfig", "ExperimentConfig"],
        "importers": ["open_source"],
        "checks": ["QualityReport", "check_and_repair"],
        "serial_stream": ["open_serial_source"],
    },
)
