"""Forecasters of PV and weather from the past only (docs/forecasts.md).

Plain functions over arrays (:mod:`.baselines`, :mod:`.clearsky`, :mod:`.ml`,
:mod:`.uploaded`) and small classes that apply them step by step in the closed loop.
"""

from .base import ForecastBlock, Forecaster, PastData, PerfectForecaster, StepCalendar
from .clearsky import SiteLocation
from .skill import forecast_error_by_lead
from .spec import (
    DEFAULT_FORECAST,
    FORECASTERS,
    REALISTIC_FORECASTERS,
    build_forecaster,
    check_forecast_name,
)
from .uploaded import UploadedForecast

__all__ = [
    "DEFAULT_FORECAST", "FORECASTERS", "REALISTIC_FORECASTERS", "ForecastBlock", "Forecaster",
    "PastData", "PerfectForecaster", "SiteLocation", "StepCalendar", "UploadedForecast",
    "build_forecaster", "check_forecast_name", "forecast_error_by_lead",
]
