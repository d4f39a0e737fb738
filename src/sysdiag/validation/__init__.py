"""Model validation: residual whiteness and independence, fit, PSD, coherence, model checks.

:func:`sysdiag.validation.validate.validate` runs every test and returns the report.
"""
