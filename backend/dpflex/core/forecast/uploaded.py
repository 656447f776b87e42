"""Forecasts the operator uploads (docs/forecasts.md).

At the start of step k the controller uses, for each target step, the row with the latest
``issued_at`` at or before t_k; a target (or a variable) with no such row falls back to
persistence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .base import ForecastBlock, PastData, StepCalendar
from .baselines import persistence

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class UploadedForecast:
    """Rows of an uploaded forecast file, validated (io/forecast_csv.py reads them).

    Attributes
    ----------
    issued_at_s : (R,) issue time, seconds since the epoch [s]
    target_s : (R,) start of the step forecast, seconds since the epoch [s]; >= issued_at_s
    pv_kw : (R,) [kW]; temp_outdoor_c, ghi_w_m2 : (R,) [°C], [W/m²], nan where not given
    """

    issued_at_s: FloatArray
    target_s: FloatArray
    pv_kw: FloatArray
    temp_outdoor_c: FloatArray
    ghi_w_m2: FloatArray

    @property
    def rows(self) -> int:
        return int(self.issued_at_s.shape[0])


def latest_issued(
    issued_at_s: FloatArray, target_index: IntArray, values: FloatArray, now_s: float,
    first_target: int, horizon_steps: int,
) -> FloatArray:
    """For targets first_target .. + horizon_steps - 1: the value of the row with the
    latest issue time <= ``now_s`` (nan where none, or where that row's value is nan).
    Rows must be sorted by issue time (ties: the later row wins)."""
    out = np.full(horizon_steps, np.nan)
    rel = target_index - first_target
    ok = (issued_at_s <= now_s) & (rel >= 0) & (rel < horizon_steps)
    idx = np.flatnonzero(ok)
    # rows are sorted by issue time: the last write per target is the latest issue
    out[rel[idx]] = values[idx]
    return out


class UploadedForecaster:
    """The operator's forecasts; persistence where no row issued by t_k covers a target."""

    name = "uploaded"
    oracle = False

    def __init__(self, forecast: UploadedForecast, *, source: dict[str, Any] | None = None):
        order = np.argsort(forecast.issued_at_s, kind="stable")
        self._issued = forecast.issued_at_s[order]
        self._target_s = forecast.target_s[order]
        self._pv = forecast.pv_kw[order]
        self._temp = forecast.temp_outdoor_c[order]
        self._ghi = forecast.ghi_w_m2[order]
        self.source = dict(source or {})
        self.rows = forecast.rows

    def start(self, calendar: StepCalendar) -> None:
        self._calendar = calendar
        pos = np.searchsorted(calendar.t_s, self._target_s)
        pos = np.clip(pos, 0, max(calendar.steps - 1, 0))
        known = calendar.t_s[pos] == self._target_s
        self._target = np.where(known, pos, -(10**9)).astype(np.int64)
        self.fallbacks = 0

    def forecast(self, past: PastData, horizon_steps: int) -> ForecastBlock:
        n = past.n
        now = float(self._calendar.t_s[n])

        def pick(values: FloatArray, past_values: FloatArray, fallback: float) -> FloatArray:
            got = latest_issued(self._issued, self._target, values, now, n, horizon_steps)
            held = persistence(past_values, horizon_steps, fallback)
            missing = np.isnan(got)
            self.fallbacks += int(missing.sum())
            return np.where(missing, held, got)

        return ForecastBlock(
            np.maximum(pick(self._pv, past.pv_kw, 0.0), 0.0),
            pick(self._temp, past.temp_outdoor_c, past.fallback_temp_outdoor_c),
            np.maximum(pick(self._ghi, past.ghi_w_m2, 0.0), 0.0),
        )

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name, "oracle": False, "rows": self.rows, "source": self.source,
            "method": "for each target step the uploaded row with the latest issued_at <= "
            "t_k; targets or variables without such a row: persistence (last measured step)",
            "fallback_values": getattr(self, "fallbacks", 0),
        }
