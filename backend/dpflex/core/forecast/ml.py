"""Machine-learned PV forecast: gradient-boosted trees (scikit-learn) on the clear-sky
residual, trained on the past only.

Training (rolling origin): the first time the past holds at least ``min_train_days``
full days, and again at every local midnight after that, a
``HistGradientBoostingRegressor`` is fitted on every (origin n, lead h) pair of the past
whose target n + h is itself in the past. With a history before the run this first
fit uses only data before the run's first step. Each fit is validated first: the model
is fitted without the last day, scored on it against clear-sky persistence and
persistence (MAE), and then refitted on everything. Until a model exists the forecast is
clear-sky persistence. Fits and predictions run on one thread (threadpoolctl), so a run
is bit-reproducible.

Features of (origin n, lead h), all from steps before n: lead h; the clear-sky value of
the target step; the clear-sky index over the last hour (as clear-sky persistence); the
last two measured values; the value one day before the target; time of day of the
target (sine, cosine); the clear-sky persistence forecast of the target. Target: the
measured value minus the clear-sky persistence forecast (a residual), in units of the
past peak. Outdoor temperature and GHI use the clear-sky-persistence forecaster's methods.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from .base import ForecastBlock, PastData, StepCalendar
from .clearsky import (
    MAX_INDEX,
    MIN_SUN_FRACTION,
    ClearSkyCurves,
    ClearSkyPersistenceForecaster,
    SiteLocation,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

FEATURES = ("lead_steps", "clearsky_target", "clearsky_index_last_hour", "value_last",
            "value_second_last", "value_day_before_target", "slot_sin", "slot_cos",
            "clearsky_persistence_target", "last_step_clearsky_persistence_target")

_MODEL_SETTINGS: dict[str, Any] = {
    "loss": "absolute_error", "max_iter": 200, "learning_rate": 0.1, "max_depth": 3,
    "min_samples_leaf": 100, "l2_regularization": 1.0, "early_stopping": False,
    "random_state": 0,
}


def feature_matrix(
    values: FloatArray, clearsky: FloatArray, slot: IntArray, steps_per_day: int,
    window_steps: int, origins: IntArray, leads: IntArray, scale: float,
) -> tuple[FloatArray, FloatArray]:
    """Features (rows, len(FEATURES)) of each (origin, lead) pair and the clear-sky
    persistence forecast of its target [units of ``values``].

    Uses values[: origin] only (``values`` may be longer); ``clearsky`` must cover every
    target. Origins must be >= steps_per_day + 2; leads < steps_per_day.
    """
    n = origins
    target = n + leads
    csum_v = np.concatenate([[0.0], np.cumsum(values)])
    csum_c = np.concatenate([[0.0], np.cumsum(clearsky[: values.shape[0]])])
    w = window_steps
    sum_v = csum_v[n] - csum_v[n - w]
    sum_c = csum_c[n] - csum_c[n - w]
    day_v = csum_v[n] - csum_v[n - steps_per_day]
    day_c = csum_c[n] - csum_c[n - steps_per_day]
    prior = np.where(day_c > 0, np.clip(day_v / np.where(day_c > 0, day_c, 1.0), 0, MAX_INDEX),
                     1.0)
    peak = max(float(np.max(clearsky[: values.shape[0]], initial=0.0)), 1e-12)
    sunny = sum_c > MIN_SUN_FRACTION * peak * w
    k = np.where(sunny, np.clip(sum_v / np.where(sunny, sum_c, 1.0), 0, MAX_INDEX), prior)
    cs_t = clearsky[target]
    base = k * cs_t
    # the last step's own clear-sky index (the best short-lead information), same rule
    cs_last = clearsky[n - 1]
    lit = cs_last > MIN_SUN_FRACTION * peak
    k_last = np.where(lit, np.clip(values[n - 1] / np.where(lit, cs_last, 1.0), 0, MAX_INDEX),
                      k)
    angle = 2 * np.pi * slot[target] / steps_per_day
    x = np.column_stack([
        leads.astype(np.float64), cs_t / scale, k, values[n - 1] / scale, values[n - 2] / scale,
        values[target - steps_per_day] / scale, np.sin(angle), np.cos(angle), base / scale,
        k_last * cs_t / scale,
    ])
    # the residual is taken against the last step's clear-sky persistence
    return np.asarray(x, dtype=np.float64), np.asarray(k_last * cs_t, dtype=np.float64)


class MlForecaster:
    """PV from gradient-boosted trees on the clear-sky residual; weather as
    clear-sky persistence."""

    name = "ml"
    oracle = False

    def __init__(self, *, horizon_steps: int = 6, min_train_days: int = 2,
                 window_h: float = 1.0, envelope_days: int = 14,
                 location: SiteLocation | None = None) -> None:
        self.horizon_steps = horizon_steps
        self.min_train_days = min_train_days
        self.window_h = window_h
        self.envelope_days = envelope_days
        self.location = location
        self._weather = ClearSkyPersistenceForecaster(
            window_h=window_h, envelope_days=envelope_days, location=location)
        self.trainings: list[dict[str, Any]] = []

    def start(self, calendar: StepCalendar) -> None:
        self._calendar = calendar
        self._window = max(1, round(self.window_h / calendar.t_step_h))
        self._curves = ClearSkyCurves(calendar, self.envelope_days, self.location)
        self._weather.start(calendar)
        self._model: Any = None
        self._scale = 1.0
        self._trained_at = -1
        self.trainings = []

    # -- training ------------------------------------------------------------------------
    def _pairs(self, first_origin: int, end: int) -> tuple[IntArray, IntArray]:
        """(origin, lead) pairs with origin >= first_origin and target < end."""
        spd = self._calendar.steps_per_day
        lo = max(first_origin, spd + 2, self._window)
        leads = np.arange(min(self.horizon_steps, spd - 1))
        origins = np.arange(lo, end)
        o = np.repeat(origins, leads.size)
        h = np.tile(leads, origins.size)
        keep = o + h < end
        return o[keep], h[keep]

    def _fit(self, x: FloatArray, y: FloatArray) -> Any:
        from sklearn.ensemble import HistGradientBoostingRegressor
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return HistGradientBoostingRegressor(**_MODEL_SETTINGS).fit(x, y)

    def _train(self, past: FloatArray) -> None:
        cal, n = self._calendar, past.shape[0]
        cs = self._curves.at(past, np.arange(n))
        if cs is None:
            return
        scale = max(float(np.max(past, initial=0.0)), 1e-9)
        spd = cal.steps_per_day
        origins, leads = self._pairs(0, n)
        if origins.size < 100:
            return
        x, base = feature_matrix(past, cs, cal.slot, spd, self._window, origins, leads, scale)
        y = (past[origins + leads] - base) / scale
        record: dict[str, Any] = {
            "at_global_step": n, "at_run_step": n - cal.n_history,
            "training_steps": [0, n], "rows": int(origins.size),
        }
        held = origins + leads >= n - spd
        if held.any() and (~held).sum() >= 100:
            model = self._fit(x[~held], y[~held])
            with_ml = np.maximum(base[held] + scale * self._predict(model, x[held]), 0.0)
            truth = past[origins[held] + leads[held]]
            mae = {
                "ml_kw": float(np.mean(np.abs(with_ml - truth))),
                "clearsky_persistence_kw": float(np.mean(np.abs(base[held] - truth))),
                "persistence_kw": float(np.mean(np.abs(past[origins[held] - 1] - truth))),
            }
            record["validation"] = {"held_out": "the last day of the training data",
                                    "rows": int(held.sum()), "mae": mae}
        self._model = self._fit(x, y)
        self._scale = scale
        self._trained_at = n
        self.trainings.append(record)

    @staticmethod
    def _predict(model: Any, x: FloatArray) -> FloatArray:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return np.asarray(model.predict(x), dtype=np.float64)

    # -- forecasting ---------------------------------------------------------------------
    def _due(self, n: int) -> bool:
        """Fit when enough days are known and no model exists yet, or at local midnight."""
        cal = self._calendar
        if n < self.min_train_days * cal.steps_per_day:
            return False
        return self._model is None or (n > self._trained_at and cal.slot[n] == 0)

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        weather = self._weather.forecast(past, horizon_steps)
        n = past.n
        if n < self._calendar.steps and self._due(n):
            self._train(past.pv_kw)
        if self._model is None:
            return weather
        cal = self._calendar
        end = min(n + horizon_steps, cal.steps)
        leads = np.arange(end - n)
        cs = self._curves.at(past.pv_kw, np.arange(end))
        if cs is None or leads.size == 0 or leads.size >= cal.steps_per_day:
            return weather
        x, base = feature_matrix(past.pv_kw, cs, cal.slot, cal.steps_per_day, self._window,
                                 np.full(leads.size, n), leads, self._scale)
        pred = base + self._scale * self._predict(self._model, x)
        pv = np.clip(pred, 0.0, MAX_INDEX * float(np.max(cs, initial=0.0)))
        pv[cs[n:end] <= 0] = 0.0
        return ForecastBlock(np.asarray(pv, dtype=np.float64), weather.temp_outdoor_c,
                             weather.ghi_w_m2)

    def describe(self) -> dict[str, Any]:
        from importlib import metadata

        return {
            "name": self.name, "oracle": False,
            "library": f"scikit-learn {metadata.version('scikit-learn')} "
            "HistGradientBoostingRegressor",
            "model_settings": dict(_MODEL_SETTINGS),
            "features": list(FEATURES),
            "target": "measured pv_kw minus the clear-sky-persistence forecast, / past peak",
            "training": "rolling origin on the past only: first fit when "
            f"{self.min_train_days} full days are known (with a history, before the run's "
            "first step), refitted at every local midnight; until then clear-sky persistence",
            "clear_sky_curve": self._weather.describe()["clear_sky_curve"],
            "weather": "as clearsky-persistence",
            "trainings": list(self.trainings),
        }
