"""The one model type every estimator returns: polynomial (per output) or state space.

A polynomial model holds one multi-input block per output ``i`` (sysdiag's MIMO polynomial form:
outputs are not coupled through A)::

    A_i(q) y_i(t) = sum_j B_ij(q) / F_ij(q) q^-nk_ij u_j(t) + C_i(q) / D_i(q) e_i(t)

with polynomials in ``q^-1`` stored as coefficient arrays starting at the ``q^0`` term (A, C, D, F
monic; B starts at its first coefficient, the delay ``nk_ij`` kept apart). ARX, ARMAX, OE, BJ and
the general family are special cases. A state-space model holds ``A, B, C, D`` and the Kalman gain
``K`` of the innovations form ``x+ = A x + B u + K e``, ``y = C x + D u + e``.

The free parameters of each block are ordered ``a_1..a_na, b_j (per input), c_1..c_nc,
d_1..d_nd, f_j (per input)`` and concatenated over outputs; ``covariance`` refers to that vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import lazy_loader

from sysdiag.data import Channel
from sysdiag.errors import InputDataError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it


@dataclass(frozen=True)
class PolyOrders:
    """Orders of one polynomial block: ``na, nc, nd`` and, one entry per input, ``nb, nf, nk``.

    ``nb_j`` counts the coefficients of ``B_j`` (the delay ``nk_j`` apart); the others are
    degrees of monic polynomials.
    """

    na: int
    nb: tuple[int, ...]
    nc: int
    nd: int
    nf: tuple[int, ...]
    nk: tuple[int, ...]

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return len(self.nb)

    @property
    def n_params(self) -> int:
        """Number of free parameters of the block."""
        return self.na + sum(self.nb) + self.nc + self.nd + sum(self.nf)

    @property
    def has_noise_filter(self) -> bool:
        """Whether the one-step predictor filters through ``D / C``."""
        return self.nc > 0 or self.nd > 0

    @property
    def n_start(self) -> int:
        """First sample ``n0 = na + nd`` of the one-step prediction errors."""
        return self.na + self.nd

    def label(self) -> str:
        """The orders as people write them: ``na=4 nb=4 nc=1 nk=1``.

        ``nb`` and ``nk`` always print; ``na``, ``nc``, ``nd``, ``nf`` only when nonzero;
        per-input orders print comma-separated (``nb=2,3``).

        Examples
        --------
        >>> PolyOrders(na=0, nb=(2,), nc=0, nd=0, nf=(2,), nk=(1,)).label()
        'nb=2 nf=2 nk=1'
        """
        parts = []
        for key in ("na", "nb", "nc", "nd", "nf", "nk"):
            value = getattr(self, key)
            values = value if isinstance(value, tuple) else (value,)
            if key in ("nb", "nk") or any(values):
                parts.append(f"{key}={','.join(str(int(v)) for v in values)}")
        return " ".join(parts)

    def to_dict(self) -> dict:
        """``na, nb, nc, nd, nf, nk`` with the per-input orders as lists (artifact form)."""
        return {
            "na": self.na,
            "nb": list(self.nb),
            "nc": self.nc,
            "nd": self.nd,
            "nf": list(self.nf),
            "nk": list(self.nk),
        }


@dataclass
class PolyBlock:
    """The polynomials of one output: A, C, D (arrays) and B, F, nk (one entry per input).

    The free parameters (:meth:`parameter_vector`) are the coefficients after the leading 1 of
    the monic ``A, C, D, F_j`` and every coefficient of ``B_j``; :meth:`from_parameters` and
    :meth:`with_parameters` are the inverse.
    """

    A: np.ndarray
    B: list[np.ndarray]
    C: np.ndarray
    D: np.ndarray
    F: list[np.ndarray]
    nk: list[int]

    def __post_init__(self):
        self.A = np.atleast_1d(np.asarray(self.A, dtype=float))
        self.C = np.atleast_1d(np.asarray(self.C, dtype=float))
        self.D = np.atleast_1d(np.asarray(self.D, dtype=float))
        self.B = [np.atleast_1d(np.asarray(b, dtype=float)) for b in self.B]
        self.F = [np.atleast_1d(np.asarray(f, dtype=float)) for f in self.F]
        self.nk = [int(k) for k in self.nk]
        if not (len(self.B) == len(self.F) == len(self.nk)):
            raise ValueError("B, F and nk need one entry per input")

    @property
    def poly_orders(self) -> PolyOrders:
        """The block's orders."""
        return PolyOrders(
            na=len(self.A) - 1,
            nb=tuple(len(b) for b in self.B),
            nc=len(self.C) - 1,
            nd=len(self.D) - 1,
            nf=tuple(len(f) - 1 for f in self.F),
            nk=tuple(self.nk),
        )

    @property
    def orders(self) -> dict:
        """``na, nb, nc, nd, nf, nk`` (nb, nf, nk as lists over inputs)."""
        return self.poly_orders.to_dict()

    def parameter_vector(self) -> np.ndarray:
        """Free parameters in the documented order."""
        parts = [self.A[1:], *self.B, self.C[1:], self.D[1:], *(f[1:] for f in self.F)]
        return np.concatenate([np.asarray(p, dtype=float) for p in parts])

    @classmethod
    def from_parameters(cls, theta: np.ndarray, orders: PolyOrders) -> PolyBlock:
        """The block of the given orders whose free parameters are `theta`.

        Parameters
        ----------
        theta : ndarray
            Parameters in the documented order ``a, b_j, c, d, f_j``.
        orders : PolyOrders
            Orders and delays of the block.

        Returns
        -------
        PolyBlock
            Coefficient arrays copied from `theta`.

        Raises
        ------
        ValueError
            `theta` does not have ``orders.n_params`` entries.
        """
        theta = np.asarray(theta, dtype=float)
        if theta.size != orders.n_params:
            raise ValueError(
                f"parameter vector has {theta.size} entries, the block needs {orders.n_params}"
            )
        pos = 0

        def take(n: int) -> np.ndarray:
            nonlocal pos
            out = theta[pos : pos + n].copy()
            pos += n
            return out

        one = np.ones(1)
        a = np.concatenate([one, take(orders.na)])
        b = [take(n) for n in orders.nb]
        c = np.concatenate([one, take(orders.nc)])
        d = np.concatenate([one, take(orders.nd)])
        f = [np.concatenate([one, take(n)]) for n in orders.nf]
        return cls(a, b, c, d, f, list(orders.nk))

    def with_parameters(self, theta: np.ndarray) -> PolyBlock:
        """A copy of the block (same orders and delays) with the free parameters `theta`."""
        return PolyBlock.from_parameters(theta, self.poly_orders)

    def parameter_names(self, output: int = 0, n_outputs: int = 1) -> list[str]:
        """Names like ``a1``, ``b1_2`` (input 1, coefficient 2), ``c1``; output prefix if MIMO."""
        pre = f"y{output + 1}." if n_outputs > 1 else ""
        names = [f"{pre}a{i}" for i in range(1, len(self.A))]
        for j, b in enumerate(self.B):
            names += [f"{pre}b{j + 1}_{i}" for i in range(len(b))]
        names += [f"{pre}c{i}" for i in range(1, len(self.C))]
        names += [f"{pre}d{i}" for i in range(1, len(self.D))]
        for j, f in enumerate(self.F):
            names += [f"{pre}f{j + 1}_{i}" for i in range(1, len(f))]
        return names

    def transfer(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Input ``j`` to the output as (num, den) in ``q^-1``, delay included in num."""
        num = np.concatenate([np.zeros(self.nk[j]), self.B[j]])
        return num, np.polymul(self.A, self.F[j])

    def transfer_z(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Input ``j`` to the output as (num, den) in descending powers of ``z``, same length.

        A polynomial in ``q^-1`` of degree ``n`` times ``z^n`` is the same coefficients in
        descending powers of ``z``; padding the shorter one with trailing zeros gives both the
        common degree.
        """
        num, den = self.transfer(j)
        n = max(len(num), len(den))
        return np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den)))

    def to_dict(self) -> dict:
        """Plain form for the model artifact."""
        return {
            "A": self.A,
            "B": self.B,
            "C": self.C,
            "D": self.D,
            "F": self.F,
            "nk": self.nk,
        }

    @classmethod
    def from_dict(cls, d: dict) -> PolyBlock:
        """Inverse of :meth:`to_dict`."""
        return cls(d["A"], d["B"], d["C"], d["D"], d["F"], d["nk"])


@dataclass
class StateSpaceBlock:
    """Discrete innovations-form state space ``(A, B, C, D, K)``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray | None = None

    def __post_init__(self):
        self.A = np.atleast_2d(np.asarray(self.A, dtype=float))
        n = self.A.shape[0]
        self.B = np.asarray(self.B, dtype=float).reshape(n, -1)
        self.C = np.asarray(self.C, dtype=float).reshape(-1, n)
        self.D = np.asarray(self.D, dtype=float).reshape(self.C.shape[0], self.B.shape[1])
        if self.K is not None:
            self.K = np.asarray(self.K, dtype=float).reshape(n, self.C.shape[0])

    def predictor(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The one-step (Kalman) predictor as a system driven by ``[u, y]``.

        Returns
        -------
        tuple of ndarray
            ``(A - K C, [B - K D, K], C, [D, 0])``: its output is ``y_hat(t|t-1)`` (``K = 0``
            when the model has no Kalman gain).
        """
        ny = self.C.shape[0]
        k = np.zeros((self.A.shape[0], ny)) if self.K is None else self.K
        a = self.A - k @ self.C
        b = np.hstack([self.B - k @ self.D, k])
        d = np.hstack([self.D, np.zeros((ny, ny))])
        return a, b, self.C, d

    def to_dict(self) -> dict:
        """Plain form for the model artifact."""
        return {"A": self.A, "B": self.B, "C": self.C, "D": self.D, "K": self.K}

    @classmethod
    def from_dict(cls, d: dict) -> StateSpaceBlock:
        """Inverse of :meth:`to_dict`."""
        return cls(d["A"], d["B"], d["C"], d["D"], d.get("K"))


@dataclass
class Model:
    """An identified (or given) discrete-time model with its uncertainty and fit summary.

    Parameters
    ----------
    structure : str
        ``"arx"``, ``"armax"``, ``"oe"``, ``"bj"``, ``"poly"``, ``"iv"``, ``"rls"`` (polynomial)
        or ``"ss"`` (state space).
    ts : float
        Sample time in seconds.
    inputs, outputs : list of Channel
        Channel descriptions (from the dataset).
    poly : list of PolyBlock, optional
        One block per output, for polynomial models.
    ss : StateSpaceBlock, optional
        For state-space models.
    noise_variance : ndarray
        Innovation variance per output (or covariance matrix for state space).
    covariance : ndarray, optional
        Covariance of :meth:`parameter_vector`.
    fit : dict
        Loss, AIC, AICc, BIC, FPE, fit percent, number of samples ...
    preprocessing : dict
        What was done to the data before estimation (mean removal, detrend, prefilter ...).
    offsets : dict, optional
        The operating point the model's dynamics are about: ``{"u": [...], "y": [...]}``, one
        level per input and output (the estimation data's means when ``identify.preprocess.
        remove_mean`` removed them). The model maps ``u - u0`` to ``y - y0``; simulation and
        prediction (:mod:`sysdiag.model.simulate`) apply them. None: none recorded (a model
        written before offsets existed, or by hand), the same as zeros.
    info : dict
        Estimator details: method, iterations, convergence, data sha256 ...
    """

    structure: str
    ts: float
    inputs: list[Channel]
    outputs: list[Channel]
    poly: list[PolyBlock] | None = None
    ss: StateSpaceBlock | None = None
    noise_variance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    covariance: np.ndarray | None = None
    fit: dict = field(default_factory=dict)
    preprocessing: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    offsets: dict | None = None
    continuous: Any = None
    """:class:`sysdiag.model.continuous.ContinuousModel` of a continuous-time estimate (``tf``,
    ``greybox``): the s-domain model whose exact discretisation ``poly`` or ``ss`` holds."""

    def __post_init__(self):
        if (self.poly is None) == (self.ss is None):
            raise ValueError("a model is either polynomial or state space")
        self.noise_variance = np.asarray(self.noise_variance, dtype=float)
        if self.covariance is not None:
            self.covariance = np.asarray(self.covariance, dtype=float)
        if self.offsets is not None:
            self.offsets = {
                key: [float(v) for v in np.atleast_1d(np.asarray(self.offsets[key], dtype=float))]
                for key in ("u", "y")
            }
            if len(self.offsets["u"]) != self.n_inputs or len(self.offsets["y"]) != self.n_outputs:
                raise ValueError(
                    f"offsets need {self.n_inputs} input and {self.n_outputs} output level(s), "
                    f"got {len(self.offsets['u'])} and {len(self.offsets['y'])}"
                )

    def offset_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The operating point ``(u0, y0)`` as arrays of shape ``(nu,)`` and ``(ny,)`` (zeros
        when the model records none)."""
        if self.offsets is None:
            return np.zeros(self.n_inputs), np.zeros(self.n_outputs)
        return np.asarray(self.offsets["u"], dtype=float), np.asarray(self.offsets["y"], float)

    @property
    def has_offsets(self) -> bool:
        """Whether any recorded offset is nonzero."""
        u0, y0 = self.offset_arrays()
        return bool(np.any(u0 != 0) or np.any(y0 != 0))

    def dc_gain(self) -> np.ndarray:
        """Steady-state gain ``G(1)`` of the deterministic part, shape ``(ny, nu)`` (``inf``
        where a transfer integrates)."""
        out = np.empty((self.n_outputs, self.n_inputs))
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                num, den = self.transfer(i, j)
                d = float(np.sum(den))
                out[i, j] = (
                    float(np.sum(num)) / d if abs(d) > 1e-12 * np.sum(np.abs(den)) else np.inf
                )
        return out

    def without_offsets(self) -> Model:
        """A shallow copy whose offsets are zero: the model of the deviations ``u - u0`` to
        ``y - y0`` (for data whose levels were removed otherwise)."""
        from dataclasses import replace

        u0, y0 = self.offset_arrays()
        return replace(self, offsets={"u": np.zeros_like(u0), "y": np.zeros_like(y0)})

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        if self.poly is not None:
            return len(self.poly[0].B)
        return self.ss.B.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return len(self.poly) if self.poly is not None else self.ss.C.shape[0]

    def parameter_vector(self) -> np.ndarray:
        """All free parameters (polynomial models), outputs concatenated."""
        if self.poly is None:
            return np.zeros(0)
        return np.concatenate([b.parameter_vector() for b in self.poly])

    def orders_label(self) -> str:
        """Structure and orders as people write them: ``ARMAX na=4 nb=4 nc=1 nk=1``.

        A multi-output polynomial model names each output's orders (``y1: na=2 ...; y2: ...``);
        a state-space model gives its state dimension (``N4SID nx=4``).
        """
        name = self.structure.upper()
        if self.continuous is not None and self.continuous.kind == "tf":
            cm = self.continuous
            return f"{name} np={cm.n_poles} nz={cm.n_zeros}" + (" +delay" if cm.has_delay else "")
        if self.poly is None:
            return f"{name} nx={int(self.ss.A.shape[0])}"
        labels = [b.poly_orders.label() for b in self.poly]
        if len(labels) == 1:
            return f"{name} {labels[0]}"
        names = [c.name for c in self.outputs] if len(self.outputs) == len(labels) else []
        names = names or [f"y{i + 1}" for i in range(len(labels))]
        return f"{name} " + "; ".join(f"{n}: {lab}" for n, lab in zip(names, labels, strict=True))

    def parameter_names(self) -> list[str]:
        """Names of :meth:`parameter_vector`'s entries."""
        if self.poly is None:
            return []
        ny = len(self.poly)
        return [n for i, b in enumerate(self.poly) for n in b.parameter_names(i, ny)]

    def standard_errors(self) -> np.ndarray | None:
        """Square roots of the covariance diagonal, or None without a covariance."""
        if self.covariance is None or self.covariance.size == 0:
            return None
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def transfer(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Input ``j`` to output ``i`` as (num, den) in ``z`` (descending powers, same length)."""
        if self.poly is not None:
            return self.poly[i].transfer_z(j)
        from scipy import signal

        num, den = signal.ss2tf(self.ss.A, self.ss.B, self.ss.C, self.ss.D, input=j)
        return np.atleast_1d(num[i]), np.atleast_1d(den)

    def pair_name(self, i: int, j: int) -> str:
        """The channel pair from input ``j`` to output ``i`` as every command names it:
        ``"accel/force"`` (channel names; the units go beside it, and into file columns)."""
        return f"{self.outputs[i].name}/{self.inputs[j].name}"

    def poles_zeros(self) -> dict[str, dict[str, Any]]:
        """Poles and zeros per channel pair (:meth:`pair_name`) as ``[re, im]`` lists."""
        out = {}
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                num, den = self.transfer(i, j)
                num = np.trim_zeros(num, "f")
                zeros = np.roots(num) if num.size > 1 else np.zeros(0)
                poles = np.roots(den) if den.size > 1 else np.zeros(0)
                out[self.pair_name(i, j)] = {
                    "poles": _pairs(poles),
                    "zeros": _pairs(zeros),
                }
        return out

    def to_control(self):
        """The model as python-control: a discrete ``TransferFunction`` (polynomial models) or
        ``StateSpace`` (state-space models) with ``dt = ts``, from inputs to outputs."""
        import control

        if self.ss is not None:
            return control.ss(self.ss.A, self.ss.B, self.ss.C, self.ss.D, self.ts)
        nums = [
            [self.transfer(i, j)[0] for j in range(self.n_inputs)] for i in range(self.n_outputs)
        ]
        dens = [
            [self.transfer(i, j)[1] for j in range(self.n_inputs)] for i in range(self.n_outputs)
        ]
        if self.n_inputs == 1 and self.n_outputs == 1:
            return control.tf(nums[0][0], dens[0][0], self.ts)
        return control.tf(nums, dens, self.ts)

    def to_dict(self) -> dict:
        """The model artifact's content (without the envelope).

        ``converged`` and ``iterations`` summarise the estimator's search (from ``info``):
        false for a PEM estimate that stopped at ``max_iter`` or stalled; true and 0 for the
        closed-form estimators.
        """
        d: dict[str, Any] = {
            "structure": self.structure,
            "ts": self.ts,
            "inputs": [c.to_dict() for c in self.inputs],
            "outputs": [c.to_dict() for c in self.outputs],
            "noise_variance": self.noise_variance,
            "parameters": {
                "names": self.parameter_names(),
                "values": self.parameter_vector(),
                "std": self.standard_errors(),
            },
            "covariance": self.covariance,
            "channel_pairs": self.poles_zeros(),
            "fit": self.fit,
            "preprocessing": self.preprocessing,
            "offsets": self.offsets,
            "info": self.info,
            # An iterative estimator's outcome (PEM); closed-form ones converge in 0 iterations.
            "converged": bool(self.info.get("converged", True)),
            "iterations": int(self.info.get("iterations", 0)),
        }
        if self.poly is not None:
            d["polynomial"] = [b.to_dict() for b in self.poly]
            d["orders"] = [b.orders for b in self.poly]
        else:
            d["state_space"] = self.ss.to_dict()
            d["orders"] = {"nx": int(self.ss.A.shape[0])}
        if self.continuous is not None:
            d["continuous"] = self.continuous.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "model") -> Model:
        """Rebuild a model from :meth:`to_dict` output (as read from JSON)."""
        try:
            inputs = [Channel(**c) for c in d["inputs"]]
            outputs = [Channel(**c) for c in d["outputs"]]
            poly = [PolyBlock.from_dict(b) for b in d["polynomial"]] if "polynomial" in d else None
            ss = StateSpaceBlock.from_dict(d["state_space"]) if "state_space" in d else None
            cov = d.get("covariance")
            return cls(
                structure=d["structure"],
                ts=float(d["ts"]),
                inputs=inputs,
                outputs=outputs,
                poly=poly,
                ss=ss,
                noise_variance=np.asarray(d.get("noise_variance") or [], dtype=float),
                covariance=None if cov is None else np.asarray(cov, dtype=float),
                fit=d.get("fit") or {},
                preprocessing=d.get("preprocessing") or {},
                info=d.get("info") or {},
                offsets=d.get("offsets"),  # absent in artifacts written before offsets
                continuous=_continuous_from(d.get("continuous")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputDataError(
                f"{source}: malformed model ({type(exc).__name__}: {exc})"
            ) from exc


def _continuous_from(d: dict | None):
    if d is None:
        return None
    from sysdiag.model.continuous import ContinuousModel

    return ContinuousModel.from_dict(d)


def _pairs(values: np.ndarray) -> list[list[float]]:
    order = np.lexsort((np.imag(values), np.real(values)))
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(values)[order]]
