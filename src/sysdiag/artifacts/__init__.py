"""Reading and writing the artifact kinds: the envelope, deterministic JSON, atomic writes (one file
or several, all or none), datasets (CSV/HDF5, chunked), models and FRFs.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "envelope": ["check_envelope", "make_envelope"],
        "atomic": ["atomic_output", "write_all"],
        "dataset": ["DatasetReader", "DatasetWriter", "read_dataset", "write_dataset"],
        "model_io": ["export_mat", "read_model", "write_model"],
        "frf_io": ["read_frf", "write_frf"],
    },
)
