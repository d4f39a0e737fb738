"""Fault diagnosis against a healthy baseline model: detection, isolation, sizing, calibration.

:func:`sysdiag.diagnosis.diagnose.diagnose` diagnoses records;
:func:`sysdiag.diagnosis.calibration.calibrate` measures the detectors on healthy ones.
"""
