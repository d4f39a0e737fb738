"""Modal parameters: of identified models (:mod:`sysdiag.modal.analysis`) and of measured FRFs
(LSCF / PolyMAX, :mod:`sysdiag.modal.lscf`, with LSFD mode shapes, :mod:`sysdiag.modal.lsfd`)."""
