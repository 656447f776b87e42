"""The PV model chain: measured SERF power or pvlib's PVWatts model of a TMY site, clipped at
0, normalised by the source maximum and scaled to the fleet (see the package doc)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from datetime import timedelta, timezone
from importlib import metadata

import numpy as np
import numpy.typing as npt
import pandas as pd

from .provenance import file_record, offset_text, solar_noon_offset_min
from .readers import SERF_PV_FILE, naive, serf_raw, tmy_cyclic, tmy_table, tz_offset_h
from .resampling import Series
from .weather import Weather

FloatArray = npt.NDArray[np.float64]


def pv_chain(  # noqa: PLR0913  the measured series and the parameters of its pvlib chain
    name: str,
    clock: pd.DatetimeIndex,
    watts_or_pu: FloatArray,
    *,
    used_mask: npt.NDArray[np.bool_],
    scale_kw: float,
    unit: str,
    n_buildings: int,
    pv_peak_per_building_kw: float,
    max_over: str,
) -> tuple[FloatArray, int, list[dict[str, object]]]:
    """clip negatives -> divide by the source maximum -> scale to the fleet [kW]."""
    neg = watts_or_pu < 0
    clipped = np.where(neg, 0.0, watts_or_pu)
    n_days = int(np.sum(neg & used_mask))
    imax = int(np.argmax(clipped))
    peak = float(clipped[imax])
    if not peak > 0:
        raise AssertionError("PV source has no positive value")  # pragma: no cover
    kw = clipped / peak * scale_kw
    records: list[dict[str, object]] = [
        {
            "op": "clip_negative",
            "series": name,
            "rule": "values < 0 set to 0 (night-time standby draw / offset, not generation)",
            "clipped_in_days_used": n_days,
            "clipped_in_whole_source": int(np.sum(neg)),
            "most_negative_in_days_used": float(np.min(watts_or_pu[used_mask]))
            if np.any(used_mask)
            else 0.0,
            "unit": unit,
        },
        {
            "op": "normalise",
            "series": name,
            "divisor": peak,
            "divisor_unit": unit,
            "divisor_is": f"maximum of the clipped series over {max_over}",
            "divisor_at": clock[imax].isoformat(),
            "result": "per-unit shape, 1.0 at the source maximum, >= 0",
        },
        {
            "op": "scale",
            "series": name,
            "factor_kw": scale_kw,
            "why": f"pv_peak_per_building_kw ({pv_peak_per_building_kw:g}) x n_buildings "
            f"({n_buildings}): each building is assumed to own one array of this shape whose "
            "maximum output is pv_peak_per_building_kw; pv_kw is the fleet aggregate",
        },
    ]
    return kw, n_days, records


@functools.cache
def pvlib_model_pu(site: str, year: int) -> tuple[pd.DatetimeIndex, FloatArray]:
    """Hourly PVWatts DC power per unit of pdc0 over the site's typical year, on the TMY's
    naive hour-ending labels (the value is the mean of the hour before the label)."""
    import pvlib

    table, meta, _ = tmy_table(site, year)
    ending = pd.DatetimeIndex(table.index)
    mid = (ending - pd.Timedelta(minutes=30)).tz_localize(
        timezone(timedelta(hours=meta.utc_offset_h))
    )
    temp_end = table["temp_air"].to_numpy(dtype=float)
    temp_hour = (np.roll(temp_end, 1) + temp_end) / 2.0  # cyclic: hour before the first row
    solpos = pvlib.solarposition.get_solarposition(
        mid, meta.latitude, meta.longitude, altitude=meta.altitude_m
    )

    def col(name: str) -> pd.Series:
        return pd.Series(table[name].to_numpy(dtype=float), index=mid)

    poa = pvlib.irradiance.get_total_irradiance(
        surface_tilt=meta.latitude,
        surface_azimuth=180.0,
        solar_zenith=solpos["apparent_zenith"],
        solar_azimuth=solpos["azimuth"],
        dni=col("dni"),
        ghi=col("ghi"),
        dhi=col("dhi"),
        albedo=0.25,
        model="isotropic",
    )
    poa_global = poa["poa_global"].fillna(0.0).to_numpy(dtype=float)
    params = pvlib.temperature.TEMPERATURE_MODEL_PARAMETERS["sapm"]["open_rack_glass_polymer"]
    temp_cell = pvlib.temperature.sapm_cell(
        poa_global, temp_hour, table["wind_speed"].to_numpy(dtype=float), **params
    )
    pdc = pvlib.pvsystem.pvwatts_dc(poa_global, temp_cell, pdc0=1.0, gamma_pdc=-0.004)
    return ending, np.asarray(pdc, dtype=np.float64)


def pv_model_record(latitude: float) -> dict[str, object]:
    """The manifest's record of the pvlib model chain of :func:`pvlib_model_pu`."""
    return {
        "op": "pv_model",
        "series": "pv_kw",
        "solar_position": "pvlib.solarposition.get_solarposition (nrel_numpy) at "
        "the middle of each TMY hour (label - 30 min), since TMY irradiance is the "
        "mean of the hour before its label",
        "transposition": "pvlib.irradiance.get_total_irradiance(model='isotropic'), "
        f"surface_tilt = latitude = {latitude:g}°, surface_azimuth = 180°, "
        "albedo = 0.25; no AOI, soiling or shading losses",
        "cell_temperature": "pvlib.temperature.sapm_cell (open_rack_glass_polymer); "
        "air temperature = mean of the two instantaneous readings bracketing the "
        "hour; TMY wind speed",
        "dc_power": "pvlib.pvsystem.pvwatts_dc(poa_global, temp_cell, pdc0=1, "
        "gamma_pdc=-0.004); no inverter model",
        "resolution": "hourly means, hour-ending labels like the TMY",
    }


def serf_time_alignment(weather: Weather, dates: list[str]) -> dict[str, object]:
    """The manifest's record of how the SERF PV is placed in the weather site's time."""
    weather_site = weather.site
    if weather_site == "golden":
        detail = (
            "PV and weather come from the same site (SERF, Golden CO) with identical "
            "timestamps (-07:00): fully consistent, no alignment needed"
        )
        noon = 0.0
    else:
        noon = solar_noon_offset_min(weather.utc_offset_h, weather.longitude)
        detail = (
            "PV measured in Golden CO (UTC-07:00) is used at the same local standard "
            f"clock time of day at {weather_site} (UTC{offset_text(weather.utc_offset_h)}): "
            f"e.g. {dates[0]} 12:00 -07:00 in Golden -> {dates[0]} 12:00 at "
            f"{weather_site}. The skies differ (clouds do not match the weather file); "
            f"local solar noon at {weather_site} is about {noon:.0f} min later than "
            "in Golden (longitude offset from each time zone's meridian)"
        )
    return {
        "op": "time_alignment",
        "series": "pv_kw",
        "method": "local standard clock time of day",
        "detail": detail,
        "solar_noon_offset_min": round(noon, 1),
        "pv_dates_used": dates,
    }


@dataclass(frozen=True)
class PvInput:
    """The fleet's PV [kW] on its source's own time grid, with its provenance.

    series : the scaled PV as a source series (resampled later)
    negative_clipped : negative source values set to 0 in the days used
    source : the manifest's record of where the PV shape comes from
    transformations : what was done to it, in order
    """

    series: Series
    negative_clipped: int
    source: dict[str, object]
    transformations: list[dict[str, object]]


def measured_serf_pv(
    weather: Weather,
    dates: list[str],
    t0: pd.Timestamp,
    t1: pd.Timestamp,
    *,
    n_buildings: int,
    peak_kw: float,
) -> PvInput:
    """The SERF east array's measured AC power, aligned to the weather site by local
    standard clock time of day, as the fleet's PV over ``[t0, t1)``."""
    pv_frame, pv_gap = serf_raw(SERF_PV_FILE, ("ac_power",))
    pv_index = pd.DatetimeIndex(pv_frame.index)
    pv_clock = naive(pv_index)
    used = np.asarray((pv_clock >= t0) & (pv_clock < t1))
    raw_w = pv_frame["ac_power"].to_numpy(dtype=float)
    pv_kw_src, n_clipped, pv_records = pv_chain(
        "pv_kw",
        pv_index,
        raw_w,
        used_mask=used,
        scale_kw=peak_kw * n_buildings,
        unit="W",
        n_buildings=n_buildings,
        pv_peak_per_building_kw=peak_kw,
        max_over=f"the whole file ({pv_index[0].isoformat()} to {pv_index[-1].isoformat()})",
    )
    source: dict[str, object] = {
        "role": "PV shape (pv_kw), measured",
        "site": "NREL SERF east array, Golden CO",
        "site_label": "~5 kW array, measured AC power",
        **file_record("pvanalytics", SERF_PV_FILE),
        "format": "CSV (pvanalytics example data)",
        "columns_used": {
            "measured_on": "timestamp, ISO 8601 with -07:00 (local standard time)",
            "ac_power": "AC power [W], slightly negative at night",
        },
        "rows": int(len(pv_frame)),
        "resolution_min": 15,
        "utc_offset_h": tz_offset_h(pv_index),
        "timestamp_convention": "none documented; taken as period-beginning "
        "(value of [label, label + 15 min))",
        "measured_max_w": float(np.max(raw_w)),
        "measured_min_w": float(np.min(raw_w)),
    }
    gap = dict(pv_gap)
    gap["values_interpolated_in_days_used"] = int(
        np.sum(pv_frame["ac_power_filled"].to_numpy(dtype=bool) & used)
    )
    transformations: list[dict[str, object]] = [gap, *pv_records]
    transformations.append(serf_time_alignment(weather, dates))
    series = Series(
        "pv_kw",
        pv_clock,
        pv_kw_src,
        "interval",
        15,
        "start",
        pv_frame["ac_power_filled"].to_numpy(dtype=bool),
    )
    return PvInput(series, n_clipped, source, transformations)


def modelled_tmy_pv(
    weather: Weather,
    year: int,
    t0: pd.Timestamp,
    t1: pd.Timestamp,
    *,
    n_buildings: int,
    peak_kw: float,
) -> PvInput:
    """pvlib's PVWatts model of the weather site's own TMY irradiance as the fleet's PV,
    on the TMY's hour-ending labels (cyclic typical year)."""
    weather_site = weather.site
    ending, pdc = pvlib_model_pu(weather_site, year)
    # rows of the typical year inside the window, also across the cyclic year end
    used = np.zeros(len(ending), dtype=bool)
    for shift in (pd.DateOffset(years=0), pd.DateOffset(years=1), pd.DateOffset(years=-1)):
        shifted = pd.DatetimeIndex(ending + shift)
        used |= np.asarray((shifted > t0) & (shifted <= t1))
    source: dict[str, object] = {
        "role": "PV shape (pv_kw), MODELLED with pvlib from the weather site's "
        "measured TMY irradiance (not a PV measurement)",
        "site": weather_site,
        "inputs": f"{weather.source['path_in_package']}: ghi, dni, dhi, temp_air, wind_speed",
        "package": "pvlib",
        "package_version": metadata.version("pvlib"),
    }
    transformations: list[dict[str, object]] = [pv_model_record(weather.latitude)]
    pv_kw_src, n_clipped, pv_records = pv_chain(
        "pv_kw",
        ending,
        pdc,
        used_mask=used,
        scale_kw=peak_kw * n_buildings,
        unit="per unit of pdc0 (DC)",
        n_buildings=n_buildings,
        pv_peak_per_building_kw=peak_kw,
        max_over="the whole modelled typical year (8760 h)",
    )
    transformations.extend(pv_records)
    transformations.append(
        {
            "op": "time_alignment",
            "series": "pv_kw",
            "method": "none needed",
            "detail": "PV modelled from the weather site's own TMY rows, same labels",
        }
    )
    pv_table = pd.DataFrame(
        {"pv_kw": pv_kw_src, "pv_kw_filled": np.zeros(len(ending), dtype=bool)},
        index=ending,
    )
    series = tmy_cyclic("pv_kw", pv_table, "pv_kw", kind="interval")
    return PvInput(series, n_clipped, source, transformations)
