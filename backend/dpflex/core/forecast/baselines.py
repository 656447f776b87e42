"""Persistence forecasts: plain functions over past arrays, and the forecasters built on them.

``persistence``: the last measured step held over the horizon. ``day-persistence``: the
same slot one day earlier. Temperature in the realistic forecasters other than those two
uses :func:`diurnal_persistence`: the last measured value plus yesterday's change from
that slot to the target slot.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from .base import ForecastBlock, PastData, StepCalendar

FloatArray = npt.NDArray[np.float64]


def persistence(past: npt.ArrayLike, horizon_steps: int, fallback: float) -> FloatArray:
    """The last value of ``past`` held for ``horizon_steps`` steps (``fallback`` if empty)."""
    values = np.asarray(past, dtype=np.float64)
    last = float(values[-1]) if values.size else float(fallback)
    return np.full(horizon_steps, last)


def day_persistence(
    past: npt.ArrayLike, steps_per_day: int, horizon_steps: int, fallback: float
) -> FloatArray:
    """Value of target step n + h is past[n + h - steps_per_day]; targets whose day-old
    step is not in the past (short history, or a horizon above a day) get persistence."""
    values = np.asarray(past, dtype=np.float64)
    n = values.shape[0]
    out = persistence(values, horizon_steps, fallback)
    src = n + np.arange(horizon_steps) - steps_per_day
    ok = (src >= 0) & (src < n)
    out[ok] = values[src[ok]]
    return out


def diurnal_persistence(
    past: npt.ArrayLike, steps_per_day: int, horizon_steps: int, fallback: float
) -> FloatArray:
    """past[n-1] + (past[n+h-spd] - past[n-1-spd]): persistence corrected by yesterday's
    change over the same hours; plain persistence without a full day of past."""
    values = np.asarray(past, dtype=np.float64)
    n = values.shape[0]
    out = persistence(values, horizon_steps, fallback)
    if n - 1 - steps_per_day < 0:
        return out
    src = n + np.arange(horizon_steps) - steps_per_day
    ok = src < n
    out[ok] += values[src[ok]] - values[n - 1 - steps_per_day]
    return out


class PersistenceForecaster:
    """Every variable: the last measured step held."""

    name = "persistence"
    oracle = False

    def start(self, calendar: StepCalendar) -> None:
        self._calendar = calendar

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        return ForecastBlock(
            np.maximum(persistence(past.pv_kw, horizon_steps, 0.0), 0.0),
            persistence(past.temp_outdoor_c, horizon_steps, past.fallback_temp_outdoor_c),
            np.maximum(persistence(past.ghi_w_m2, horizon_steps, 0.0), 0.0),
        )

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "oracle": False,
                "method": "each variable: the last measured step (step k-1) held over the "
                "horizon; before any measurement: 0 kW, 0 W/m2, outdoor = mean indoor"}


class DayPersistenceForecaster:
    """Every variable: the same slot one day earlier (persistence without a day of past)."""

    name = "day-persistence"
    oracle = False

    def start(self, calendar: StepCalendar) -> None:
        self._spd = calendar.steps_per_day

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        spd = self._spd
        return ForecastBlock(
            np.maximum(day_persistence(past.pv_kw, spd, horizon_steps, 0.0), 0.0),
            day_persistence(past.temp_outdoor_c, spd, horizon_steps,
                            past.fallback_temp_outdoor_c),
            np.maximum(day_persistence(past.ghi_w_m2, spd, horizon_steps, 0.0), 0.0),
        )

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "oracle": False,
                "method": "each variable: the value of the same slot one day earlier; "
                "persistence while less than a day of past is known"}
