"""The entry point :func:`measured_profile`: checks the parameters, then builds the profile
in named steps (SERF coverage, weather, PV, resampling onto the grid, manifest)."""

from __future__ import annotations

import copy
import functools
import math
import re
from dataclasses import dataclass
from datetime import date, datetime, timedelta, timezone

import numpy as np
import numpy.typing as npt
import pandas as pd

from dpflex.core.errors import InvalidParameterError
from dpflex.core.profile import Profile

from .provenance import measured_manifest
from .pv import measured_serf_pv, modelled_tmy_pv
from .readers import SERF_PV_FILE, SERF_WEATHER_FILE, SERF_YEAR, SITES, serf_coverage, sites
from .resampling import Series, resample
from .weather import Weather, load_weather

FloatArray = npt.NDArray[np.float64]

#: Step lengths the resampler supports [min].
ALLOWED_T_STEP_MIN: tuple[int, ...] = (5, 10, 15, 30, 60)
#: PV sources.
PV_SOURCES: tuple[str, ...] = ("serf_east", "pvlib_model")
#: Nominal (non-leap) year of the timestamps of TMY-only profiles (pv_source="pvlib_model").
TMY_NOMINAL_YEAR = 2015


class MeasuredDataError(InvalidParameterError, ValueError):
    """A parameter of :func:`measured_profile` is invalid or outside the shipped data.

    It is both a :class:`dpflex.core.errors.InvalidParameterError` (so the API maps it like
    any other parameter error) and a :class:`ValueError`.
    """


@dataclass(frozen=True)
class MeasuredProfile:
    """A profile built from shipped measured data, with its provenance.

    Attributes
    ----------
    profile : the profile; ``pv_kw`` is the fleet's aggregate PV [kW], >= 0
    manifest : JSON-serialisable record of sources, days used and transformations
    pv_peak_per_building_kw : peak of one building's array [kW]; no building's PV exceeds it
    """

    profile: Profile
    manifest: dict[str, object]
    pv_peak_per_building_kw: float


def _parse_start(start: str, year: int, *, tmy_only: bool) -> date:
    if not isinstance(start, str) or not re.fullmatch(r"\d{2}-\d{2}", start):
        raise MeasuredDataError("start", f"must be 'MM-DD' (e.g. '07-01'), got {start!r}")
    month, day = int(start[:2]), int(start[3:])
    try:
        return date(year, month, day)
    except ValueError:
        what = "the non-leap typical year of a TMY" if tmy_only else f"{year}"
        raise MeasuredDataError("start", f"{start!r} is not a calendar day of {what}") from None


def _check_int(name: str, value: object, *, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise MeasuredDataError(name, f"must be an integer, got {value!r}")
    v = int(value)
    if v < low or (high is not None and v > high):
        rng = f">= {low}" if high is None else f"in {low}..{high}"
        raise MeasuredDataError(name, f"must be {rng}, got {v}")
    return v


def measured_profile(
    *,
    weather_site: str = "greensboro",
    pv_source: str = "serf_east",
    start: str = "07-01",
    days: int = 3,
    t_step_min: int = 10,
    n_buildings: int = 100,
    pv_peak_per_building_kw: float = 3.0,
) -> MeasuredProfile:
    """Profile of ``days`` calendar days from shipped measured data (see the module doc).

    Parameters
    ----------
    weather_site : one of :func:`sites`
    pv_source : ``"serf_east"`` (measured, July–October 2016) or ``"pvlib_model"``
        (PVWatts from the weather site's TMY irradiance; any day; not for ``golden``)
    start : first calendar day, ``"MM-DD"``
    days : number of days [d], >= 1
    t_step_min : step length [min], one of 5, 10, 15, 30, 60
    n_buildings : buildings in the fleet, each with one array
    pv_peak_per_building_kw : peak output of one building's array [kW]

    Raises
    ------
    MeasuredDataError (a ValueError) : invalid parameter, or days outside the data
    """
    if weather_site not in SITES:
        raise MeasuredDataError(
            "weather_site", f"unknown site {weather_site!r}; choose one of {sites()}"
        )
    if pv_source not in PV_SOURCES:
        raise MeasuredDataError(
            "pv_source", f"unknown PV source {pv_source!r}; choose one of {list(PV_SOURCES)}"
        )
    if pv_source == "pvlib_model" and SITES[weather_site].fmt == "psm3":
        raise MeasuredDataError(
            "pv_source",
            "pvlib_model needs measured dni and dhi, which serf_east_psm3_data.csv lacks; "
            "use pv_source='serf_east' (measured PV at that very site) for 'golden'",
        )
    if isinstance(t_step_min, bool) or t_step_min not in ALLOWED_T_STEP_MIN:
        raise MeasuredDataError(
            "t_step_min", f"must be one of {list(ALLOWED_T_STEP_MIN)} [min], got {t_step_min!r}"
        )
    days_i = _check_int("days", days, low=1, high=365)
    n_b = _check_int("n_buildings", n_buildings, low=1)
    peak = float(pv_peak_per_building_kw)
    if isinstance(pv_peak_per_building_kw, bool) or not (math.isfinite(peak) and peak > 0):
        raise MeasuredDataError(
            "pv_peak_per_building_kw",
            f"must be a finite number > 0 [kW], got {pv_peak_per_building_kw!r}",
        )
    uses_serf = pv_source == "serf_east" or weather_site == "golden"
    year = SERF_YEAR if uses_serf else TMY_NOMINAL_YEAR
    start_day = _parse_start(start, year, tmy_only=not uses_serf)
    result = _build(weather_site, pv_source, start_day, days_i, int(t_step_min), n_b, peak)
    return MeasuredProfile(result.profile, copy.deepcopy(result.manifest), peak)


@functools.lru_cache(maxsize=64)
def _build(
    weather_site: str,
    pv_source: str,
    start_day: date,
    days: int,
    t_step_min: int,
    n_buildings: int,
    peak_kw: float,
) -> MeasuredProfile:
    """The profile and its manifest. Cached: :func:`measured_profile` copies the manifest."""
    dates = [(start_day + timedelta(days=i)).isoformat() for i in range(days)]
    if pv_source == "serf_east" or weather_site == "golden":
        _check_serf_coverage(start_day, days)
    weather = load_weather(weather_site, start_day.year)
    steps = days * 24 * 60 // t_step_min
    grid_start = datetime(start_day.year, start_day.month, start_day.day)
    t0, t1 = pd.Timestamp(grid_start), pd.Timestamp(grid_start + timedelta(days=days))
    if pv_source == "serf_east":
        pv = measured_serf_pv(weather, dates, t0, t1, n_buildings=n_buildings, peak_kw=peak_kw)
    else:
        pv = modelled_tmy_pv(
            weather, start_day.year, t0, t1, n_buildings=n_buildings, peak_kw=peak_kw
        )
    pv_kw, temp_c, ghi_w_m2, grid_records, weather_years = _resample_onto_grid(
        weather, pv.series, grid_start, steps, t_step_min
    )
    tzinfo = timezone(timedelta(hours=weather.utc_offset_h))
    stamps = tuple(
        (grid_start + timedelta(minutes=t_step_min * k)).replace(tzinfo=tzinfo)
        for k in range(steps)
    )
    profile = Profile(
        timestamp=stamps,
        pv_kw=pv_kw,
        temp_outdoor_c=temp_c,
        ghi_w_m2=ghi_w_m2,
        t_step_h=t_step_min / 60.0,
        base_load_kw=None,
        negative_pv_clipped=pv.negative_clipped,
    )
    manifest = measured_manifest(
        profile,
        parameters={
            "weather_site": weather_site,
            "pv_source": pv_source,
            "start": f"{start_day:%m-%d}",
            "days": days,
            "t_step_min": t_step_min,
            "n_buildings": n_buildings,
            "pv_peak_per_building_kw": peak_kw,
        },
        start_day=start_day,
        dates=dates,
        stamps=stamps,
        utc_offset_h=weather.utc_offset_h,
        weather_file=weather.source["path_in_package"],
        weather_years=weather_years,
        sources=[weather.source, pv.source],
        transformations=[*weather.transformations, *pv.transformations, *grid_records],
    )
    return MeasuredProfile(profile, manifest, peak_kw)


def _check_serf_coverage(start_day: date, days: int) -> None:
    """Raise unless the measured SERF files cover every day of the profile."""
    last_day = start_day + timedelta(days=days - 1)
    first_ok, last_ok = serf_coverage()
    if start_day < first_ok or last_day > last_ok:
        raise MeasuredDataError(
            "start",
            f"the measured SERF data ({SERF_PV_FILE}, {SERF_WEATHER_FILE}) cover whole "
            f"days {first_ok.isoformat()} to {last_ok.isoformat()} only, so start must "
            f"be >= '{first_ok:%m-%d}' and the last day (start + days - 1) <= "
            f"'{last_ok:%m-%d}'; start='{start_day:%m-%d}' with days={days} needs "
            f"{start_day.isoformat()} to {last_day.isoformat()}. "
            "Use pv_source='pvlib_model' with a TMY site "
            f"({', '.join(s for s in sites() if s != 'golden')}) for other dates.",
        )


def _resample_onto_grid(
    weather: Weather, pv_series: Series, grid_start: datetime, steps: int, t_step_min: int
) -> tuple[FloatArray, FloatArray, FloatArray, list[dict[str, object]], list[int]]:
    """Step means of PV [kW], outdoor temperature [°C] and GHI [W/m²] on the profile grid
    (PV and GHI clipped at 0), their records, and the real years of the weather rows used."""
    t0 = pd.Timestamp(grid_start)
    t1 = pd.Timestamp(grid_start + timedelta(minutes=steps * t_step_min))
    temp, rec_t = resample(weather.temp, grid_start, steps, t_step_min)
    ghi, rec_g = resample(weather.ghi, grid_start, steps, t_step_min)
    pv, rec_p = resample(pv_series, grid_start, steps, t_step_min)
    if weather.source_years is not None:
        note = (
            "TMY hour-ending labels: temp_air is the reading at its label; ghi is the mean "
            "over the hour ending at its label, so a step [t, t + Δt) uses the irradiance of "
            "that interval (e.g. the 60-min step starting 13:00 gets the row labelled 14:00)"
        )
        rec_t["alignment"] = note
        rec_g["alignment"] = note
        in_days = np.asarray((weather.temp.clock >= t0) & (weather.temp.clock <= t1))
        weather_years = sorted({int(y) for y in weather.source_years[in_days]})
    else:
        weather_years = [SERF_YEAR]
    n_neg = int(np.sum(pv < 0) + np.sum(ghi < 0))
    clip: dict[str, object] = {
        "op": "clip_resampled",
        "series": "pv_kw, ghi_w_m2",
        "rule": "max(value, 0) after resampling; means of non-negative values are >= 0, "
        "so this only guards against rounding",
        "values_changed": n_neg,
    }
    records = [rec_t, rec_g, rec_p, clip]
    return np.maximum(pv, 0.0), temp, np.maximum(ghi, 0.0), records, weather_years
