"""Plant configurations of ``sysdiag acquire``: SDOF, transfer function, state space, polynomial.

Polynomial layout
-----------------
``PolynomialPlant`` describes, for each output ``i`` and input ``j``::

    A_i(q) y_i(t) = sum_j B_ij(q) / F_ij(q) q^-nk_ij u_j(t) + C_i(q) / D_i(q) e_i(t)

with all polynomials in ``q^-1`` given as coefficient lists starting at the ``q^0`` term (``A``,
``C``, ``D``, ``F`` monic). One output: put ``A, B, C, D, F, nk`` at the top level. Several inputs:
``B`` is a list of lists (one per input), ``F`` a list of lists or one list shared by every
input, ``nk`` a list or one int shared by every input. Several outputs: give ``outputs``, a list
of ``PolynomialOutput`` blocks with those same fields (all with the same number of inputs), and
none of them at the top level. The innovations ``e_i`` are independent between outputs.
"""

from __future__ import annotations

from typing import Annotated, Literal

import lazy_loader
from pydantic import Field, TypeAdapter, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.model.types import PolyBlock

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

Coeffs = list[float]


class SdofPlant(StrictModel):
    """Mass-spring-damper ``m x'' + c x' + k x = F`` driven by a force in N."""

    type: Literal["sdof"]
    m: float = Field(gt=0, description="Mass in kg.")
    k: float = Field(gt=0, description="Stiffness in N/m.")
    c: float = Field(ge=0, description="Viscous damping in N s/m.")
    output: Literal["displacement", "velocity", "acceleration"] = "displacement"


class TransferFunctionPlant(StrictModel):
    """Transfer function(s) in ``s`` (continuous) or ``z`` (when ``ts`` is given).

    ``num`` and ``den`` are coefficient lists in descending powers; for MIMO nested lists
    ``[ny][nu][coeffs]``. A flat ``den`` is shared by every element. ``delay`` (seconds, applied
    to every input) must be an integer number of samples.
    """

    type: Literal["tf"]
    num: Coeffs | list[list[Coeffs]]
    den: Coeffs | list[list[Coeffs]]
    ts: float | None = Field(None, gt=0)
    delay: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _check(self) -> TransferFunctionPlant:
        self.elements()
        return self

    def elements(self) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """``[ny][nu]`` list of ``(num, den)`` arrays, leading zeros of ``num`` stripped."""
        num = [[self.num]] if _is_flat(self.num) else self.num
        if not num or not num[0] or any(len(row) != len(num[0]) for row in num):
            raise ValueError("tf 'num' must be a list of coefficients or a [ny][nu] nested list")
        den = [[self.den] * len(num[0]) for _ in num] if _is_flat(self.den) else self.den
        if len(den) != len(num) or any(len(r) != len(num[0]) for r in den):
            raise ValueError("tf 'den' must be one list or a nested list shaped like 'num'")
        out = []
        for i, (nrow, drow) in enumerate(zip(num, den, strict=True)):
            row = []
            for j, (n_, d_) in enumerate(zip(nrow, drow, strict=True)):
                n_ = np.trim_zeros(np.asarray(n_, float), "f")
                d_ = np.asarray(d_, float)
                if d_.size == 0 or d_[0] == 0.0:
                    raise ValueError(f"tf element [{i}][{j}]: den must start non-zero")
                if n_.size > d_.size:
                    raise ValueError(f"tf element [{i}][{j}] is improper (num degree > den)")
                row.append((n_ if n_.size else np.zeros(1), d_))
            out.append(row)
        return out


class StateSpacePlant(StrictModel):
    """``x' = A x + B u`` (or ``x[k+1] = ...`` when ``ts`` is given), ``y = C x + D u``."""

    type: Literal["ss"]
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]] | None = None
    ts: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _check(self) -> StateSpacePlant:
        self.matrices()
        return self

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The matrices as 2-D float arrays (``D`` zeros when not given)."""
        try:
            a, b, c = (np.array(m, dtype=float, ndmin=2) for m in (self.A, self.B, self.C))
            d = np.zeros((c.shape[0], b.shape[1])) if self.D is None else np.array(self.D, float)
        except ValueError as exc:
            raise ValueError("ss matrices must be rectangular lists of rows") from exc
        n = a.shape[0]
        if a.ndim != 2 or n == 0 or a.shape != (n, n):
            raise ValueError("ss 'A' must be a non-empty square matrix")
        if b.shape[0] != n or c.ndim != 2 or c.shape[1] != n or b.shape[1] == 0:
            raise ValueError(f"ss 'B' must have {n} rows and 'C' {n} columns")
        if d.ndim != 2 or d.shape != (c.shape[0], b.shape[1]):
            raise ValueError(f"ss 'D' must be {c.shape[0]} x {b.shape[1]}")
        return a, b, c, d


def _is_flat(v) -> bool:
    return all(not isinstance(x, list) for x in v)


def _poly_block(A, B, C, D, F, nk, where: str) -> PolyBlock:
    bs = [B] if _is_flat(B) else B
    nu = len(bs)
    fs = [[1.0]] * nu if F is None else ([F] * nu if _is_flat(F) else F)
    nks = [nk] * nu if isinstance(nk, int) else nk
    if nu == 0 or len(fs) != nu or len(nks) != nu:
        raise ValueError(f"{where}: B, F and nk must describe the same number of inputs")
    for name, p in [("A", A), ("C", C), ("D", D)] + [("F", f) for f in fs]:
        if len(p) == 0 or p[0] != 1.0:
            raise ValueError(f"{where}: polynomial {name} must be monic (start with 1)")
    if any(len(b) == 0 for b in bs) or any(k < 0 for k in nks):
        raise ValueError(f"{where}: B lists must be non-empty and nk >= 0")
    return PolyBlock(A, bs, C, D, fs, nks)


class PolynomialOutput(StrictModel):
    """One output of a polynomial model (see the module docstring for the layout)."""

    A: Coeffs = [1.0]
    B: Coeffs | list[Coeffs]
    C: Coeffs = [1.0]
    D: Coeffs = [1.0]
    F: Coeffs | list[Coeffs] | None = None
    nk: int | list[int] = 1

    @model_validator(mode="after")
    def _check(self) -> PolynomialOutput:
        self.block()
        return self

    def block(self, where: str = "polynomial output") -> PolyBlock:
        """Normalised arrays: B, F and nk as per-input lists."""
        return _poly_block(self.A, self.B, self.C, self.D, self.F, self.nk, where)


class PolynomialPlant(StrictModel):
    """Discrete general polynomial (ARX/ARMAX/OE/BJ) model, sample time ``ts`` required.

    ``nk`` defaults to 1 (no direct feedthrough), as in MATLAB's ``idpoly``.
    """

    type: Literal["polynomial"]
    ts: float = Field(gt=0)
    A: Coeffs = [1.0]
    B: Coeffs | list[Coeffs] | None = None
    C: Coeffs = [1.0]
    D: Coeffs = [1.0]
    F: Coeffs | list[Coeffs] | None = None
    nk: int | list[int] = 1
    outputs: list[PolynomialOutput] | None = Field(None, min_length=1)

    @model_validator(mode="after")
    def _check(self) -> PolynomialPlant:
        if self.outputs is not None:
            clash = {"A", "B", "C", "D", "F", "nk"} & self.model_fields_set
            if clash:
                raise ValueError(f"give 'outputs' or top-level {sorted(clash)}, not both")
        elif self.B is None:
            raise ValueError("polynomial plant needs 'B' (one output) or 'outputs'")
        if len({len(b.B) for b in self.blocks()}) != 1:
            raise ValueError("every polynomial output must have the same number of inputs")
        return self

    def blocks(self) -> list[PolyBlock]:
        """One normalised block per output."""
        if self.outputs is not None:
            return [o.block(f"outputs[{i}]") for i, o in enumerate(self.outputs)]
        return [_poly_block(self.A, self.B, self.C, self.D, self.F, self.nk, "polynomial")]


PlantConfig = Annotated[
    SdofPlant | TransferFunctionPlant | StateSpacePlant | PolynomialPlant,
    Field(discriminator="type"),
]
_PLANT_ADAPTER: TypeAdapter = TypeAdapter(PlantConfig)


def parse_plant(plant) -> SdofPlant | TransferFunctionPlant | StateSpacePlant | PolynomialPlant:
    """Validate a plant given as a model or a plain dict.

    Parameters
    ----------
    plant : PlantConfig or dict
        A validated plant (returned as it is) or its plain form.

    Returns
    -------
    SdofPlant, TransferFunctionPlant, StateSpacePlant or PolynomialPlant
    """
    return _PLANT_ADAPTER.validate_python(plant)
