"""The result type of the physical-parameter templates (:mod:`sysdiag.params.sdof`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysdiag.model.delta import normal_interval


@dataclass
class PhysicalParameters:
    """Physical parameters of a template with uncertainties and physical checks.

    Attributes
    ----------
    template : str
        ``"sdof"``, ``"rigid_stage"``, ``"linear"`` ...
    parameters : dict
        ``name -> {"value", "unit", "ci95": [lo, hi] or None, "std" or None, "method"}``.
    checks : list of str
        Physical-plausibility findings (each one line, e.g. "damping ratio 1.3 >= 1:
        overdamped, flagged").
    info : dict
        Template details (readings of the frf-reading method, pole used, regressors ...).
    """

    template: str
    parameters: dict[str, dict] = field(default_factory=dict)
    checks: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def value(self, name: str) -> float:
        """The value of one parameter."""
        return self.parameters[name]["value"]

    def add(self, name: str, value: float, unit: str, std: float | None, method: str) -> None:
        """Add a parameter with a normal 95 % interval from its std."""
        std = None if std is None or not np.isfinite(std) else float(std)
        self.parameters[name] = {
            "value": float(value),
            "unit": unit,
            "ci95": normal_interval(value, std),
            "std": std,
            "method": method,
        }

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "template": self.template,
            "parameters": self.parameters,
            "checks": list(self.checks),
            "info": self.info,
        }
