"""What the manifest records (docs/data.md): the source files with their SHA-256, the
notes on time alignment, the software versions and the summary of the profile."""

from __future__ import annotations

import hashlib
from datetime import date, datetime
from importlib import metadata

import numpy as np
import pandas as pd

from dpflex.core.profile import Profile

from .readers import SERF_LONGITUDE, SERF_PV_FILE, SERF_UTC_OFFSET_H, SERF_YEAR, data_dir


def file_record(package: str, file: str) -> dict[str, object]:
    path = data_dir(package) / file
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return {
        "package": package,
        "package_version": metadata.version(package),
        "path_in_package": f"{package}/data/{file}",
        "sha256": digest,
        "bytes": path.stat().st_size,
    }


def offset_text(hours: float) -> str:
    """UTC offset as ``-05:00``."""
    total = round(hours * 60)
    sign = "-" if total < 0 else "+"
    return f"{sign}{abs(total) // 60:02d}:{abs(total) % 60:02d}"


def solar_noon_offset_min(utc_offset_h: float, longitude: float) -> float:
    """How many minutes later local solar noon is at a weather site (UTC offset [h],
    longitude [°]) than at SERF (longitude offset from each time zone's meridian; the
    equation of time cancels)."""
    return 4.0 * ((utc_offset_h * 15.0 - longitude) - (SERF_UTC_OFFSET_H * 15.0 - SERF_LONGITUDE))


def profile_summary(profile: Profile) -> dict[str, object]:
    return {
        "steps": profile.steps,
        "pv_kw_min": float(np.min(profile.pv_kw)),
        "pv_kw_max": float(np.max(profile.pv_kw)),
        "pv_kw_mean": float(np.mean(profile.pv_kw)),
        "pv_energy_kwh": float(np.sum(profile.pv_kw) * profile.t_step_h),
        "temp_outdoor_c_min": float(np.min(profile.temp_outdoor_c)),
        "temp_outdoor_c_max": float(np.max(profile.temp_outdoor_c)),
        "ghi_w_m2_max": float(np.max(profile.ghi_w_m2)),
        "negative_pv_clipped": profile.negative_pv_clipped,
    }


def software_versions() -> dict[str, object]:
    """Versions of the libraries and data packages the profile was built with."""
    return {
        "numpy": np.__version__,
        "pandas": pd.__version__,
        "pvlib": metadata.version("pvlib"),
        "pvanalytics": metadata.version("pvanalytics"),
    }


def measured_manifest(  # noqa: PLR0913  one keyword per field of the provenance record
    profile: Profile,
    *,
    parameters: dict[str, object],
    start_day: date,
    dates: list[str],
    stamps: tuple[datetime, ...],
    utc_offset_h: float,
    weather_file: object,
    weather_years: list[int],
    sources: list[dict[str, object]],
    transformations: list[dict[str, object]],
) -> dict[str, object]:
    """The manifest of a measured profile (docs/data.md): design, parameters, time grid,
    days used, sources, assumptions and the numbered transformations."""
    pv_source = parameters["pv_source"]
    peak_kw = parameters["pv_peak_per_building_kw"]
    return {
        "kind": "dpflex.measured_profile",
        "version": 1,
        "design": (
            f"Weather (temp_outdoor_c, ghi_w_m2) from {weather_file} "
            "for the chosen calendar days; PV shape "
            + (
                "measured (SERF east array, Golden CO, 15-min AC power) on the same calendar "
                "days of 2016, aligned by local standard clock time of day"
                if pv_source == "serf_east"
                else "MODELLED with pvlib (PVWatts DC) from the same site's measured TMY irradiance"
            )
            + "; PV clipped at 0, divided by its source maximum and multiplied by "
            "pv_peak_per_building_kw x n_buildings (one array per building); every series "
            "resampled to means over each step. No data downloaded, nothing synthesised."
        ),
        "parameters": parameters,
        "profile_grid": {
            "steps": profile.steps,
            "t_step_h": profile.t_step_h,
            "first_timestamp": stamps[0].isoformat(),
            "last_timestamp": stamps[-1].isoformat(),
            "utc_offset_h": utc_offset_h,
            "timestamp_meaning": "start of the step (local midnight first); values are "
            "means over [timestamp, timestamp + t_step)",
            "calendar_year": start_day.year,
            "calendar_year_meaning": (
                "year the SERF PV and PSM3 weather were measured"
                if start_day.year == SERF_YEAR
                else "nominal non-leap year standing for the typical (TMY) year"
            ),
        },
        "days_used": {
            "profile_dates": dates,
            "weather": {
                "file": weather_file,
                "month_days": [d[5:] for d in dates],
                "real_years_of_rows_used": weather_years,
            },
            "pv": {
                "source": pv_source,
                "file": (
                    f"pvanalytics/data/{SERF_PV_FILE}"
                    if pv_source == "serf_east"
                    else f"modelled from {weather_file}"
                ),
                "dates": dates,
            },
        },
        "sources": sources,
        "assumptions": [
            "each building owns one PV array with the same per-unit shape, so no building "
            f"ever produces more than pv_peak_per_building_kw = {peak_kw:g} kW",
            "profile values are means over [timestamp, timestamp + t_step)",
            "timestamps are local standard time (no daylight saving), fixed UTC offset",
        ],
        "transformations": [{"order": i + 1, **t} for i, t in enumerate(transformations)],
        "negative_pv_clipped": profile.negative_pv_clipped,
        "software": software_versions(),
        "summary": profile_summary(profile),
    }
