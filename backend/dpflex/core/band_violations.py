"""Which buildings left their comfort band during a run, when and by how much.

Measured on the indoor temperature recorded at the start of each step (what a run
stores and ``buildings.csv`` holds), one sample per step, each standing for one step:
a building is outside at step k when T_k > temp_max_c (too hot, by T_k - temp_max_c) or
T_k < temp_min_c (too cold, by temp_min_c - T_k). Its degree-hours are the sum of these
excesses times the step length. This counts every excursion whatever its cause; the run's
comfort metrics (``dpflex.core.metrics``) split the end-of-step excursions by cause.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .errors import InvalidParameterError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class BandViolations:
    """Per building (N,) of a (K, N) temperature record.

    Attributes
    ----------
    steps_outside : steps with the temperature outside the band [steps]
    steps_above, steps_below : of these, too hot and too cold [steps]
    first_step, last_step : first and last step outside (-1: never) [step index]
    max_above_c : largest excess above temp_max_c (0: never above) [°C]
    max_below_c : largest shortfall below temp_min_c (0: never below) [°C]
    violation_degh : Σ_k excess_k × t_step_h [°C·h]
    """

    steps_outside: IntArray
    steps_above: IntArray
    steps_below: IntArray
    first_step: IntArray
    last_step: IntArray
    max_above_c: FloatArray
    max_below_c: FloatArray
    violation_degh: FloatArray


def excess_c(
    temp_indoor_c: npt.ArrayLike, temp_min_c: npt.ArrayLike, temp_max_c: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """(above, below): by how much each sample is above temp_max_c and below temp_min_c
    [°C], 0 inside the band."""
    temps = np.asarray(temp_indoor_c, dtype=np.float64)
    above = np.maximum(temps - np.asarray(temp_max_c, dtype=np.float64), 0.0)
    below = np.maximum(np.asarray(temp_min_c, dtype=np.float64) - temps, 0.0)
    return above, below


def band_violations(
    temp_indoor_c: npt.ArrayLike,
    temp_min_c: npt.ArrayLike,
    temp_max_c: npt.ArrayLike,
    t_step_h: float,
) -> BandViolations:
    """Band excursions of each building of ``temp_indoor_c`` (K, N) [°C] against its
    band ``temp_min_c``, ``temp_max_c`` (N,) [°C], with steps of ``t_step_h`` [h]."""
    temps = np.asarray(temp_indoor_c, dtype=np.float64)
    if temps.ndim != 2:
        raise InvalidParameterError("temp_indoor_c", f"must be (K, N), got {temps.shape}")
    if not t_step_h > 0:
        raise InvalidParameterError("t_step_h", f"must be > 0, got {t_step_h}")
    above, below = excess_c(temps, temp_min_c, temp_max_c)
    is_above, is_below = above > 0, below > 0
    outside = is_above | is_below
    k = temps.shape[0]
    any_out = outside.any(axis=0)
    first = np.where(any_out, outside.argmax(axis=0), -1)
    last = np.where(any_out, k - 1 - outside[::-1].argmax(axis=0), -1)
    return BandViolations(
        steps_outside=outside.sum(axis=0).astype(np.int64),
        steps_above=is_above.sum(axis=0).astype(np.int64),
        steps_below=is_below.sum(axis=0).astype(np.int64),
        first_step=first.astype(np.int64),
        last_step=last.astype(np.int64),
        max_above_c=above.max(axis=0, initial=0.0),
        max_below_c=below.max(axis=0, initial=0.0),
        violation_degh=(above + below).sum(axis=0) * t_step_h,
    )
