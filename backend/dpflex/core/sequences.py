"""On/off sequences over the horizon and what each does to a building.

With binary inputs the temperature over the horizon is an affine function of the
building's own on/off sequence, so the MPC step reduces to choosing one sequence per
building (docs/solver.md). This module enumerates the sequences and predicts, for every
building and sequence, the temperatures and the comfort cost.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from .thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]

#: Up to this many free decisions per building, sequences are enumerated in full (2^n).
MAX_FREE_BLOCKS = 8


def block_lengths(horizon_steps: int, max_blocks: int = MAX_FREE_BLOCKS) -> tuple[int, ...]:
    """Move blocking: split the horizon into at most ``max_blocks`` blocks of constant u.

    Short horizons keep one block per step. Longer ones merge the latest, shortest
    neighbours first and keep blocks non-decreasing in length, so the steps applied soon
    stay free; the first (applied) step is always a block of its own.
    """
    if horizon_steps < 1 or max_blocks < 2:
        raise ValueError("horizon_steps must be >= 1 and max_blocks >= 2")
    blocks = [1] * horizon_steps
    while len(blocks) > max_blocks:
        sums = {
            i: blocks[i] + blocks[i + 1]
            for i in range(1, len(blocks) - 1)
            if i + 2 >= len(blocks) or blocks[i] + blocks[i + 1] <= blocks[i + 2]
        }
        smallest = min(sums.values())
        i = max(i for i, s in sums.items() if s == smallest)
        blocks[i : i + 2] = [smallest]
    return tuple(blocks)


def _enumerate_sequences(horizon_steps: int, max_blocks: int = MAX_FREE_BLOCKS) -> np.ndarray:
    """All on/off sequences allowed by :func:`block_lengths`, shape (S, H), 0/1 floats.

    Row 0 is all OFF and the last row all ON.
    """
    blocks = block_lengths(horizon_steps, max_blocks)
    rows = [
        np.repeat(np.array(bits, dtype=np.float64), blocks)
        for bits in itertools.product((0.0, 1.0), repeat=len(blocks))
    ]
    seqs = np.vstack(rows)
    seqs.setflags(write=False)
    return seqs


# cached under its public name; the plain function stays reachable by mutation testing
candidate_sequences = lru_cache(maxsize=64)(_enumerate_sequences)


@dataclass(frozen=True)
class ComfortWeights:
    """Weights of the comfort part of the MPC objective (docs/model.md, Control problem).

    Attributes
    ----------
    comfort_weight_per_c2 : R_w on (T - setpoint)² [1/°C²]
    penalty_per_c : linear penalty on leaving the band, per °C per step
    penalty_per_c2 : quadratic penalty on leaving the band, per °C² per step

    The penalties charge every step above the band and the steps below it while ON
    (:func:`penalised_band_exit_c`); OFF below the band is drift, charged by R_w only.
    """

    comfort_weight_per_c2: float = 1.0
    penalty_per_c: float = 1.0e5
    penalty_per_c2: float = 1.0e5


def predict_temperatures_c(
    model: DiscreteThermalModel, temp_c: FloatArray, drive_c: FloatArray, seqs: np.ndarray
) -> FloatArray:
    """Temperatures at the end of each horizon step, shape (N, S, H) [°C].

    ``drive_c`` is (H, N), ``seqs`` (S, H).
    """
    n_steps = seqs.shape[1]
    a = model.decay[:, None]
    g = model.cooling_drop_c[:, None]
    temps = np.empty((model.fleet.size, seqs.shape[0], n_steps))
    current = np.broadcast_to(temp_c[:, None], (model.fleet.size, seqs.shape[0]))
    for t in range(n_steps):
        current = a * current + drive_c[t][:, None] - g * seqs[None, :, t]
        temps[:, :, t] = current
    return temps


def band_exits_c(model: DiscreteThermalModel, temps_c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(distance above temp_max_c, distance below temp_min_c) [°C], each shaped like
    ``temps_c`` (N, ...)."""
    f = model.fleet
    extra = (1,) * (temps_c.ndim - 1)
    lo = f.temp_min_c.reshape(-1, *extra)
    hi = f.temp_max_c.reshape(-1, *extra)
    return np.maximum(temps_c - hi, 0.0), np.maximum(lo - temps_c, 0.0)


def penalised_band_exit_c(
    model: DiscreteThermalModel, temps_c: FloatArray, seqs: np.ndarray
) -> FloatArray:
    """The band exits the soft-band penalty charges, (N, S, H) [°C]: every step's distance
    above temp_max_c, and its distance below temp_min_c only where the sequence is ON.

    A unit OFF below its band is free-floating drift (cool air outside; a cooling-only unit
    cannot raise a temperature), not a control failure (docs/model.md, Cooling-only drift; it is
    ``below_band_drift_off_degh`` in the run metrics, outside the control-caused total).
    Charging it at 1e5 per °C, as if it were one, made the controller refuse cooling the
    reference asks for now so that a building would drift below its band a step later
    instead of now. Below the band while ON is charged in full: cooling caused it.
    """
    above, below = band_exits_c(model, temps_c)
    return np.asarray(above + below * seqs[None, :, :], dtype=np.float64)


def comfort_cost(
    model: DiscreteThermalModel,
    temps_c: FloatArray,
    weights: ComfortWeights,
    seqs: np.ndarray,
) -> FloatArray:
    """Comfort part of the objective for every building and sequence, shape (N, S):
    R_w Σ_t (T - setpoint)² plus the soft-band penalties on :func:`penalised_band_exit_c`.
    ``temps_c`` is (N, S, H) from :func:`predict_temperatures_c` of the (S, H) ``seqs``."""
    setpoint = model.fleet.temp_setpoint_c[:, None, None]
    viol = penalised_band_exit_c(model, temps_c, seqs)
    cost = weights.comfort_weight_per_c2 * np.sum((temps_c - setpoint) ** 2, axis=2)
    cost += weights.penalty_per_c * np.sum(viol, axis=2)
    cost += weights.penalty_per_c2 * np.sum(viol**2, axis=2)
    return np.asarray(cost, dtype=np.float64)
