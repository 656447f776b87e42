"""Which forecaster a run uses, by name, and how it is built."""

from __future__ import annotations

import numpy.typing as npt

from ..errors import InvalidParameterError
from .base import Forecaster, PerfectForecaster
from .baselines import DayPersistenceForecaster, PersistenceForecaster
from .clearsky import ClearSkyPersistenceForecaster, SiteLocation
from .ml import MlForecaster
from .selection import AutoForecaster
from .uploaded import UploadedForecast, UploadedForecaster

FORECASTERS = ("perfect", "auto", "persistence", "day-persistence", "clearsky-persistence",
               "ml", "uploaded")
REALISTIC_FORECASTERS = FORECASTERS[1:]
#: The default of new runs: per lead the candidate that beat persistence on the run's own
#: past (``auto``, :mod:`.selection`), persistence otherwise; never ``perfect``.
DEFAULT_FORECAST = "auto"


def check_forecast_name(name: object, field: str = "forecast") -> str:
    if not isinstance(name, str) or name not in FORECASTERS:
        raise InvalidParameterError(
            field, f"must be one of {', '.join(FORECASTERS)}, got {name!r}")
    return name


def build_forecaster(
    name: str,
    *,
    actual_pv_kw: npt.ArrayLike,
    actual_temp_outdoor_c: npt.ArrayLike,
    actual_ghi_w_m2: npt.ArrayLike,
    horizon_steps: int,
    uploaded: UploadedForecast | None = None,
    uploaded_source: dict[str, object] | None = None,
    location: SiteLocation | None = None,
) -> Forecaster:
    """The forecaster ``name``. Only ``perfect`` is given the actuals (history and run);
    ``uploaded`` needs ``uploaded``; ``auto`` chooses among persistence, day-persistence,
    clearsky-persistence, ml and (when ``uploaded`` is given) the uploaded forecasts."""
    check_forecast_name(name)
    if name == "perfect":
        return PerfectForecaster(actual_pv_kw, actual_temp_outdoor_c, actual_ghi_w_m2)
    if name == "auto":
        candidates: list[Forecaster] = [
            PersistenceForecaster(), DayPersistenceForecaster(),
            ClearSkyPersistenceForecaster(location=location),
            MlForecaster(horizon_steps=horizon_steps, location=location)]
        if uploaded is not None:
            candidates.append(UploadedForecaster(uploaded, source=uploaded_source))
        return AutoForecaster(candidates, horizon_steps=horizon_steps, location=location)
    if name == "persistence":
        return PersistenceForecaster()
    if name == "day-persistence":
        return DayPersistenceForecaster()
    if name == "clearsky-persistence":
        return ClearSkyPersistenceForecaster(location=location)
    if name == "ml":
        return MlForecaster(horizon_steps=horizon_steps, location=location)
    if uploaded is None:
        raise InvalidParameterError(
            "forecast", "'uploaded' needs a forecast file (--forecast-file, or an upload "
            "stored with the profile)")
    return UploadedForecaster(uploaded, source=uploaded_source)
