"""A grey-box model: named physical parameters and the continuous model written as expressions.

The ``identify.model`` config block names the parameters (unit, initial value, bounds, fixed
flag) and writes the continuous model as expressions of them (:mod:`sysdiag.model.expr`), as
state-space matrices or as a transfer function. :class:`GreyboxModel` parses and evaluates it;
a model artifact stores the block, so every command rebuilds the model from it (the estimation
is :func:`sysdiag.identify.greybox.model.fit_greybox`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import signal

from sysdiag.errors import InputDataError
from sysdiag.model.continuous import ContinuousModel
from sysdiag.model.expr import Expression

WHERE = "identify.model"


class GreyboxModel:
    """A parsed grey-box model (see the module docstring).

    Parameters
    ----------
    spec : dict
        The ``identify.model`` block as plain data (``GreyboxConfig.model_dump()``).

    Raises
    ------
    InputDataError
        A typo or a construct outside the expression language in any expression (naming the
        matrix entry), duplicate parameter names, neither matrices nor a transfer function,
        matrices of inconsistent sizes, an initial value outside its bounds.
    """

    def __init__(self, spec: dict):
        self.spec = spec
        params = spec["parameters"]
        self.names = [p["name"] for p in params]
        if len(set(self.names)) != len(self.names):
            raise InputDataError(f"{WHERE}.parameters: a parameter name is given twice")
        self.values = np.array([float(p["value"]) for p in params])
        self.units = [p.get("unit") or "" for p in params]
        self.fixed = np.array([bool(p.get("fixed")) for p in params])
        self.lower = np.array([-np.inf if p.get("min") is None else p["min"] for p in params])
        self.upper = np.array([np.inf if p.get("max") is None else p["max"] for p in params])
        for k, name in enumerate(self.names):
            if not self.lower[k] <= self.values[k] <= self.upper[k]:
                raise InputDataError(
                    f"{WHERE}.parameters: '{name}' starts at {self.values[k]}, outside its "
                    f"bounds [{self.lower[k]}, {self.upper[k]}]"
                )
        allowed = set(self.names)
        has_ss = spec.get("A") is not None
        has_tf = spec.get("num") is not None or spec.get("den") is not None
        if has_ss == has_tf:
            raise InputDataError(
                f"{WHERE}: give either the matrices A, B, C (and D) or num and den"
            )
        self.is_state_space = has_ss
        if has_ss:
            for key in ("B", "C"):
                if spec.get(key) is None:
                    raise InputDataError(f"{WHERE}: matrix {key} is missing")
            self._mats = {
                key: _matrix(spec[key], key, allowed)
                for key in ("A", "B", "C", "D")
                if spec.get(key) is not None
            }
            n = len(self._mats["A"])
            m = len(self._mats["B"][0]) if self._mats["B"] else 0
            ny = len(self._mats["C"])
            _shape(self._mats["A"], "A", n, n)
            _shape(self._mats["B"], "B", n, m)
            _shape(self._mats["C"], "C", ny, n)
            if "D" in self._mats:
                _shape(self._mats["D"], "D", ny, m)
            self.n_inputs, self.n_outputs = m, ny
        else:
            if spec.get("num") is None or spec.get("den") is None:
                raise InputDataError(f"{WHERE}: a transfer function needs both num and den")
            self._num = [
                Expression(t, allowed, f"{WHERE}.num[{i}]") for i, t in enumerate(spec["num"])
            ]
            self._den = [
                Expression(t, allowed, f"{WHERE}.den[{i}]") for i, t in enumerate(spec["den"])
            ]
            if len(self._num) > len(self._den):
                raise InputDataError(f"{WHERE}: num has a higher degree than den (improper)")
            self.n_inputs = self.n_outputs = 1
        self.free = ~self.fixed
        if not np.any(self.free):
            raise InputDataError(f"{WHERE}.parameters: every parameter is fixed")

    @classmethod
    def from_config(cls, cfg: Any) -> GreyboxModel:
        """From the validated config block (``GreyboxConfig``)."""
        return cls(cfg.model_dump(mode="json"))

    @classmethod
    def from_spec(cls, spec: dict) -> GreyboxModel:
        """From the plain block stored in a model artifact."""
        return cls(spec)

    # --- the free parameter vector --------------------------------------------------------

    @property
    def free_names(self) -> list[str]:
        """Names of the free parameters, in order."""
        return [n for n, f in zip(self.names, self.free, strict=True) if f]

    @property
    def free_units(self) -> list[str]:
        """Units of the free parameters."""
        return [u for u, f in zip(self.units, self.free, strict=True) if f]

    def initial(self) -> np.ndarray:
        """Initial values of the free parameters."""
        return self.values[self.free].copy()

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the free parameters."""
        return self.lower[self.free].copy(), self.upper[self.free].copy()

    def _values(self, theta) -> dict[str, float]:
        full = self.values.copy()
        full[self.free] = np.asarray(theta, dtype=float)
        return dict(zip(self.names, full.tolist(), strict=True))

    def matrices(self, theta) -> tuple[np.ndarray, ...]:
        """Continuous ``(A, B, C, D)`` at the free parameters ``theta``."""
        v = self._values(theta)
        mats = {
            k: np.array([[e.evaluate(v) for e in row] for row in rows], dtype=float)
            for k, rows in self._mats.items()
        }
        if "D" not in mats:
            mats["D"] = np.zeros((self.n_outputs, self.n_inputs))
        n = mats["A"].shape[0]
        return (
            mats["A"].reshape(n, n),
            mats["B"].reshape(n, -1),
            mats["C"].reshape(-1, n),
            mats["D"].reshape(self.n_outputs, self.n_inputs),
        )

    def tf(self, theta) -> tuple[np.ndarray, np.ndarray, float]:
        """``(num, den, 0)`` normalised to a monic ``den`` (transfer-function form)."""
        if self.is_state_space:
            a, b, c, d = self.matrices(theta)
            num, den = signal.ss2tf(a, b, c, d)
            return np.ravel(num[0]), den, 0.0
        v = self._values(theta)
        num = np.array([e.evaluate(v) for e in self._num])
        den = np.array([e.evaluate(v) for e in self._den])
        if den[0] == 0:
            raise InputDataError(f"{WHERE}.den[0] evaluates to zero")
        return num / den[0], den / den[0], 0.0

    def continuous(self, theta, hold: str, covariance=None) -> ContinuousModel:
        """The :class:`ContinuousModel` at ``theta``."""
        return ContinuousModel(
            kind="greybox",
            hold=hold,
            names=self.free_names,
            values=np.asarray(theta, dtype=float),
            covariance=covariance,
            units=self.free_units,
            spec=self.spec,
        )


def _matrix(rows, key: str, allowed) -> list[list[Expression]]:
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise InputDataError(f"{WHERE}.{key}: must be a list of rows")
    return [
        [Expression(t, allowed, f"{WHERE}.{key}[{i}][{j}]") for j, t in enumerate(row)]
        for i, row in enumerate(rows)
    ]


def _shape(mat, key: str, rows: int, cols: int) -> None:
    if len(mat) != rows or any(len(r) != cols for r in mat):
        raise InputDataError(f"{WHERE}.{key}: must be {rows} x {cols}")
