"""Frequency responses: the container and grids, a model's response with bands, H1/H2/Hv/ETFE/spa
and periodic estimates from data, coherent bands, and what ``bode`` reports per pair (modes, peaks).
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "response": [
            "DEFAULT_CONFIDENCE",
            "LINEAR_BAND_MAX_EPS",
            "FrequencyResponse",
            "frequency_grid",
        ],
        "model": ["model_frequency_response", "state_space_response"],
        "periodic": ["periodic_estimate"],
        "report": ["PAIR_QUANTITIES", "coherent_band", "frf_column_name", "frf_columns"],
        "spectra": ["SpectralMatrices", "etfe_spectra", "spa_spectra", "welch_spectra"],
        "spectral": ["METHODS", "frf_from_spectra", "spectral_estimate"],
        "peaks": ["Mode", "data_peak", "model_modes", "model_peak"],
        "config": ["BodeConfig"],
    },
)
