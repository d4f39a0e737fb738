"""The truth of a simulated plant, and how extracted parameters are compared with it.

When the config holds the plant the data were simulated from (``acquire.plant``), the
``extract-params`` artifact carries its truth:

* an SDOF plant: its m, k, c with fn, zeta, wn and the compliance derived
  (:func:`sdof_truth`); each extracted value gets its error in percent of the true one
  (:func:`error_percent`);
* any plant: the modal analysis of the plant discretised at the model's sample time
  (:func:`plant_modal`). An estimated mode is compared with the truth mode nearest in frequency
  within :data:`TRUTH_MATCH` of it (:func:`match_mode`), a pole or zero with the nearest one in
  the z-plane (:func:`nearest`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sysdiag.errors import SysdiagError

# The numerical modules are imported where they are needed: the command line's tables use the
# matching helpers here without loading numpy.

#: An estimated mode is compared with the truth mode nearest in frequency within this fraction.
TRUTH_MATCH = 0.2


def sdof_truth(plant) -> dict | None:
    """m, k, c of an SDOF plant with fn, zeta, wn and the compliance derived.

    Parameters
    ----------
    plant : PlantConfig or None
        The config's ``acquire.plant``.

    Returns
    -------
    dict or None
        ``source``, ``output`` (the measured quantity) and ``values`` (name -> value, names
        and order of :data:`sysdiag.params.frf_reading.SDOF_NAMES`); None when there is no
        plant or it is not an SDOF.
    """
    from sysdiag.params.frf_reading import SDOF_NAMES

    if plant is None or getattr(plant, "type", None) != "sdof":
        return None
    m, k, c = float(plant.m), float(plant.k), float(plant.c)
    wn = math.sqrt(k / m)
    fn, zeta = wn / (2 * math.pi), c / (2 * math.sqrt(k * m))
    values = dict(zip(SDOF_NAMES, (m, k, c, fn, zeta, wn, 1 / k), strict=True))
    return {"source": "acquire.plant (sdof)", "output": plant.output, "values": values}


def sdof_comparison(
    plant, primary, frf_reading=None, quantity: str | None = None
) -> tuple[dict | None, list[str]]:
    """The SDOF truth with the errors of the extracted parameters, and the checks it raises.

    Parameters
    ----------
    plant : PlantConfig or None
        The config's ``acquire.plant``.
    primary : PhysicalParameters
        The extracted parameters.
    frf_reading : PhysicalParameters, optional
        The frf reading shown beside them (``method: both``), if it is another result.
    quantity : str, optional
        What the template read the output as.

    Returns
    -------
    (dict or None, list of str)
        :func:`sdof_truth` with ``error_percent`` (``parameters`` and, with a separate frf
        reading, ``frf_reading``: :func:`error_percent`); None when there is no SDOF truth
        or it shares no parameter with ``primary``. The checks note a truth measured as
        another quantity than the template read.
    """
    truth = sdof_truth(plant)
    if truth is None or not any(n in primary.parameters for n in truth["values"]):
        return None, []
    truth["error_percent"] = {"parameters": error_percent(primary.parameters, truth["values"])}
    if frf_reading is not None and frf_reading is not primary:
        truth["error_percent"]["frf_reading"] = error_percent(
            frf_reading.parameters, truth["values"]
        )
    checks = []
    if quantity and truth["output"] != quantity:
        checks.append(
            f"truth from acquire.plant measured {truth['output']}, the template read {quantity}"
        )
    return truth, checks


def plant_modal(plant, like, ts: float) -> dict | None:
    """Modal analysis of a plant discretised at ``ts``, on the channels of ``like``.

    Parameters
    ----------
    plant : PlantConfig or None
        The config's ``acquire.plant``.
    like : object with ``inputs`` and ``outputs`` (lists of Channel)
        The model or frf the truth is compared with.
    ts : float
        Its sample time in s.

    Returns
    -------
    dict or None
        :meth:`ModalReport.to_dict` of the plant; None without a plant, or for a plant of
        other channels or another sample time (no truth to compare with).
    """
    if plant is None:
        return None
    from sysdiag.modal.analysis import modal_analysis
    from sysdiag.model.types import Model, StateSpaceBlock
    from sysdiag.plants.simulate import discretize

    try:
        d = discretize(plant, ts)
        truth = Model("ss", ts, like.inputs, like.outputs, ss=StateSpaceBlock(d.A, d.B, d.C, d.D))
        return modal_analysis(truth, uncertainty=False).to_dict()
    except (SysdiagError, ValueError, IndexError):
        return None


def error_percent(parameters: dict, values: dict) -> dict:
    """``name -> 100 (estimate - truth) / truth`` for every parameter with a nonzero truth.

    Parameters
    ----------
    parameters : dict
        ``name -> {"value", ...}`` (:attr:`PhysicalParameters.parameters`).
    values : dict
        ``name -> true value``.
    """
    return {
        n: 100.0 * (p["value"] - values[n]) / values[n]
        for n, p in parameters.items()
        if n in values and values[n] and p["value"] is not None
    }


def percent_error(estimate: float | None, truth: float | None) -> float | None:
    """``100 (estimate - truth) / truth``; None without an estimate or a nonzero truth."""
    if not truth or estimate is None:
        return None
    return 100 * (estimate - truth) / truth


def as_complex(v) -> complex:
    """A pole or zero as stored in an artifact (a number, or ``[re, im]``) as a complex."""
    return complex(v) if isinstance(v, (int, float)) else complex(*v)


def nearest(items: Sequence[dict], key: str, target: complex) -> dict | None:
    """The item whose ``key`` (a pole or zero, :func:`as_complex`) is nearest ``target``."""
    if not items:
        return None
    return min(items, key=lambda it: abs(as_complex(it[key]) - target))


def match_mode(modes: Sequence[dict], freq_hz: float) -> dict | None:
    """The truth mode nearest in frequency, if within :data:`TRUTH_MATCH` of it."""
    t = min(modes, key=lambda tm: abs(tm["freq_hz"] - freq_hz))
    return t if abs(t["freq_hz"] - freq_hz) <= TRUTH_MATCH * t["freq_hz"] else None


def truth_channel(truth: dict | None, pair: str | None = None) -> dict:
    """The truth's modal channel for ``pair``, or its only channel; ``{}`` when there is none.

    Parameters
    ----------
    truth : dict or None
        The ``truth`` block of a params artifact.
    pair : str, optional
        ``"output/input"`` of the estimate.
    """
    modal = (truth or {}).get("modal")
    if not modal or not modal.get("channels"):
        return {}
    chans = modal["channels"]
    if pair in chans:
        return chans[pair]
    return next(iter(chans.values())) if len(chans) == 1 else {}
