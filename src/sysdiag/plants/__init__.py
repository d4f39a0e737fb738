"""Simulated plants for ``acquire``: plant configs (SDOF, tf, ss, polynomial), their discretisation
and simulation, measurement noise, and sensor, actuator and parameter faults.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "config": ["PlantConfig", "parse_plant"],
        "simulate": ["SimulationResult", "discretize"],
        "noise": ["NoiseConfig", "generate_noise"],
        "faults": ["FaultConfig", "parse_faults"],
    },
)
