"""Modal parameters: of identified models (modes, time constants, zeros, delays) and of measured
FRFs (LSCF / PolyMAX with a stabilization chart, LSFD residues and the MAC).
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "analysis": ["ModalReport", "channel_modal", "modal_analysis"],
        "lscf": ["LscfResult", "lscf_fit", "stabilization_chart_data"],
        "lsfd": ["lsfd_residues", "mac"],
    },
)
