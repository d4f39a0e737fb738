"""sysdiag: system identification and model-based fault diagnosis."""

__version__ = "0.1.0"
