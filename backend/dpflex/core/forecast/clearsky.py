"""Clear-sky-index persistence, the solar-forecasting baseline (docs/forecasts.md).

The clear-sky index over the last hour, k = Σ P / Σ P_clearsky, is held and multiplied by
the clear-sky curve ahead. The curve is pvlib's clear-sky GHI (Haurwitz model, at the step
mid-points; PV taken proportional to it) when the profile's location is known, and
otherwise a clear-sky envelope estimated from the past days of the same profile: for
each slot of the day, the largest value seen in that slot over the last
``envelope_days`` days (a clear moment at that time of day on any of them suffices).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .base import ForecastBlock, PastData, StepCalendar
from .baselines import diurnal_persistence, persistence

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Below this share of the clear-sky peak (mean over the window) the sun is too low for
#: the window's index to mean anything; the index of the last day is held instead.
MIN_SUN_FRACTION = 0.1
#: Largest clear-sky index kept (cloud enhancement exists, but bounded) [-].
MAX_INDEX = 1.2
#: The envelope is smoothed by a circular moving average over this many slots.
SMOOTH_SLOTS = 5


@dataclass(frozen=True)
class SiteLocation:
    """Where the PV is: latitude and longitude [degrees] (north and east positive)."""

    latitude_deg: float
    longitude_deg: float


def clearsky_envelope(
    past: npt.ArrayLike, slot_past: npt.ArrayLike, steps_per_day: int, days: int,
    smooth_slots: int = SMOOTH_SLOTS,
) -> FloatArray:
    """Largest value per slot of the day over the last ``days`` days of ``past``, smoothed
    by a circular moving average over ``smooth_slots`` slots, shape (steps_per_day,); nan
    for slots not seen yet."""
    values = np.asarray(past, dtype=np.float64)
    slots = np.asarray(slot_past, dtype=np.int64)
    lo = max(0, values.shape[0] - days * steps_per_day)
    env = np.full(steps_per_day, np.nan)
    np.fmax.at(env, slots[lo:], values[lo:])
    return smooth_daily(env, smooth_slots)


def smooth_daily(curve: FloatArray, width: int) -> FloatArray:
    """Circular moving average over ``width`` slots (odd) of a daily curve; nan slots stay
    nan and are left out of their neighbours' means."""
    if width <= 1:
        return curve
    ok = np.isfinite(curve)
    vals = np.where(ok, curve, 0.0)
    half = width // 2
    num = sum(np.roll(vals, s) for s in range(-half, half + 1))
    den = sum(np.roll(ok.astype(np.float64), s) for s in range(-half, half + 1))
    out = np.where(ok & (den > 0), num / np.where(den > 0, den, 1.0), np.nan)
    return np.asarray(out, dtype=np.float64)


def pvlib_clearsky_ghi(
    t_s: npt.ArrayLike, t_step_h: float, location: SiteLocation
) -> FloatArray:
    """pvlib clear-sky GHI (Haurwitz) at the mid-point of each step starting at ``t_s``
    (seconds since the epoch) [W/m²]."""
    import pandas as pd
    from pvlib.location import Location

    mid = np.asarray(t_s, dtype=np.float64) + t_step_h * 1800.0
    times = pd.DatetimeIndex(pd.to_datetime(mid, unit="s", utc=True))
    site = Location(location.latitude_deg, location.longitude_deg, tz="UTC")
    ghi = site.get_clearsky(times, model="haurwitz")["ghi"].to_numpy(dtype=np.float64)
    return np.asarray(np.maximum(ghi, 0.0), dtype=np.float64)


def clearsky_index(
    past: npt.ArrayLike, clearsky_past: npt.ArrayLike, window_steps: int, clearsky_peak: float,
    prior: float,
) -> float:
    """Σ past / Σ clearsky over the last ``window_steps`` steps, in [0, MAX_INDEX]; ``prior``
    when the sun is too low over the window (mean clear-sky < MIN_SUN_FRACTION · peak)."""
    p = np.asarray(past, dtype=np.float64)[-window_steps:]
    c = np.asarray(clearsky_past, dtype=np.float64)[-window_steps:]
    total = float(c.sum())
    if p.size == 0 or not total > MIN_SUN_FRACTION * clearsky_peak * p.size:
        return prior
    return float(np.clip(p.sum() / total, 0.0, MAX_INDEX))


def clearsky_persistence(
    past: npt.ArrayLike, clearsky_past: npt.ArrayLike, clearsky_ahead: npt.ArrayLike,
    window_steps: int, prior: float,
) -> FloatArray:
    """Clear-sky index over the last ``window_steps`` steps times the clear-sky curve ahead."""
    cs_past = np.asarray(clearsky_past, dtype=np.float64)
    ahead = np.asarray(clearsky_ahead, dtype=np.float64)
    peak = float(max(np.nanmax(cs_past, initial=0.0), np.nanmax(ahead, initial=0.0)))
    k = clearsky_index(past, cs_past, window_steps, peak, prior)
    return np.asarray(k * ahead, dtype=np.float64)


class ClearSkyCurves:
    """The clear-sky curve of one variable at the steps a forecaster needs."""

    def __init__(self, calendar: StepCalendar, envelope_days: int,
                 location: SiteLocation | None) -> None:
        self.calendar = calendar
        self.envelope_days = envelope_days
        self.curve = (None if location is None
                      else pvlib_clearsky_ghi(calendar.t_s, calendar.t_step_h, location))

    def at(self, past: FloatArray, index: npt.ArrayLike) -> FloatArray | None:
        """Clear-sky values at the global step ``index`` (past or ahead), from the past
        only; None while no curve can be had (envelope: less than a day of past; pvlib:
        nothing measured above 0 yet)."""
        cal, n = self.calendar, past.shape[0]
        idx = np.asarray(index, dtype=np.int64)
        lo = max(0, n - self.envelope_days * cal.steps_per_day)
        if self.curve is not None:
            # the curve's shape, scaled so that its peak over the recent days is the
            # largest value measured in them (PV in kW against GHI in W/m²)
            top = float(np.max(past[lo:], initial=0.0))
            curve_top = float(np.max(self.curve[lo:n], initial=0.0))
            if not (top > 0 and curve_top > 0):
                return None
            return np.asarray(self.curve[idx] * (top / curve_top), dtype=np.float64)
        if n < cal.steps_per_day:
            return None
        env = clearsky_envelope(past, cal.slot[:n], cal.steps_per_day, self.envelope_days)
        return np.asarray(np.nan_to_num(env, nan=0.0)[cal.slot[idx]], dtype=np.float64)

    def past_and_ahead(
        self, past: FloatArray, horizon_steps: int
    ) -> tuple[FloatArray, FloatArray] | None:
        """(clear-sky of the past steps, of the next ``horizon_steps``), or None."""
        n = past.shape[0]
        end = min(n + horizon_steps, self.calendar.steps)
        cs = self.at(past, np.arange(end))
        if cs is None:
            return None
        return cs[:n], cs[n:]


def day_index(past: FloatArray, cs_past: FloatArray, steps_per_day: int) -> float:
    """Σ past / Σ clear-sky over the last day (1.0 without a day of past or any sun)."""
    if past.shape[0] < steps_per_day:
        return 1.0
    total = float(cs_past[-steps_per_day:].sum())
    if not total > 0:
        return 1.0
    return float(np.clip(past[-steps_per_day:].sum() / total, 0.0, MAX_INDEX))


def clearsky_forecast(
    curves: ClearSkyCurves, past: FloatArray, horizon_steps: int, window_steps: int
) -> FloatArray:
    """Clear-sky-index persistence of one non-negative variable; persistence while no
    clear-sky curve is available."""
    got = curves.past_and_ahead(past, horizon_steps)
    if got is None:
        return np.maximum(persistence(past, horizon_steps, 0.0), 0.0)
    cs_past, ahead = got
    prior = day_index(past, cs_past, curves.calendar.steps_per_day)
    return np.maximum(clearsky_persistence(past, cs_past, ahead, window_steps, prior), 0.0)


class ClearSkyPersistenceForecaster:
    """PV and GHI: clear-sky-index persistence; outdoor temperature: diurnal persistence."""

    name = "clearsky-persistence"
    oracle = False

    def __init__(self, *, window_h: float = 1.0, envelope_days: int = 14,
                 location: SiteLocation | None = None) -> None:
        self.window_h = window_h
        self.envelope_days = envelope_days
        self.location = location

    def start(self, calendar: StepCalendar) -> None:
        self._calendar = calendar
        self._window = max(1, round(self.window_h / calendar.t_step_h))
        self._pv = ClearSkyCurves(calendar, self.envelope_days, self.location)
        self._ghi = ClearSkyCurves(calendar, self.envelope_days, self.location)

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        spd = self._calendar.steps_per_day
        return ForecastBlock(
            clearsky_forecast(self._pv, past.pv_kw, horizon_steps, self._window),
            diurnal_persistence(past.temp_outdoor_c, spd, horizon_steps,
                                past.fallback_temp_outdoor_c),
            clearsky_forecast(self._ghi, past.ghi_w_m2, horizon_steps, self._window),
        )

    def describe(self) -> dict[str, Any]:
        curve = ("pvlib clear-sky GHI (Haurwitz) at "
                 f"{self.location.latitude_deg:.3f}, {self.location.longitude_deg:.3f}"
                 if self.location else
                 f"envelope of the past {self.envelope_days} days of the same profile (largest "
                 "value per slot of the day)")
        return {
            "name": self.name, "oracle": False, "window_h": self.window_h,
            "envelope_days": self.envelope_days, "clear_sky_curve": curve,
            "method": "pv_kw and ghi_w_m2: clear-sky index k = sum(measured)/sum(clear-sky) "
            f"over the last {self.window_h:g} h (the last day's index while the sun is below "
            f"{MIN_SUN_FRACTION:g} of the clear-sky peak; clipped to [0, {MAX_INDEX:g}]) "
            "times the clear-sky curve ahead; persistence until a day of past is known. "
            "temp_outdoor_c: last measured value plus yesterday's change to the target slot.",
        }
