"""Fault diagnosis against a healthy baseline: residual and parameter-change detectors, change
detection and online monitoring, isolation and sizing of the fault, calibration on healthy records.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "diagnose": ["diagnose_dataset"],
        "calibration": ["calibrate"],
        "types": ["DatasetDiagnosis", "DetectorResult", "Diagnosis", "Fault"],
        "config": ["DiagnoseConfig"],
    },
)
