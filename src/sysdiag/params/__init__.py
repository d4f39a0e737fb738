"""Physical parameters with 95 % intervals: the SDOF template by the exact pole map and by the
nozzle paper's FRF reading, rigid-stage and user templates from time data, and the truth to compare.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "sdof": ["sdof_from_model"],
        "result": ["PhysicalParameters"],
        "config": ["ExtractParamsConfig"],
        "frf_measured": ["read_frf_sdof"],
        "stage": ["rigid_stage_from_data"],
        "user_template": ["linear_template_from_data", "parse_template"],
        "truth": ["sdof_truth"],
        "modal": ["modal_parameters", "pole_zero_data"],
    },
)
