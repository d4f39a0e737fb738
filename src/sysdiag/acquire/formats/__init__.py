"""The file readers behind :func:`sysdiag.acquire.importers.open_source`, one module a format; the
read plan, column lookup and messages they share are in :mod:`.common`.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "common": ["open_csv"],
        "hdf5": ["open_hdf5", "open_mat"],
        "lvm": ["open_lvm"],
        "npy": ["open_npy"],
        "tdms": ["open_tdms"],
    },
)
