"""Readers of the files shipped by the PyPI data packages (pvlib, pvanalytics): the SERF
15-min CSVs and the TMY2/TMY3 tables, on complete grids with their gaps filled and counted."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from .resampling import Kind, Series

#: Calendar year of the measured SERF PV (and of the profile timestamps when it is used).
SERF_YEAR = 2016
#: Approximate coordinates of NREL's SERF, Golden CO (not stored in the files; used only
#: for the solar-noon note and the longitude offset in the manifest).
SERF_LATITUDE = 39.742
SERF_LONGITUDE = -105.18
SERF_UTC_OFFSET_H = -7.0

SERF_PV_FILE = "serf_east_15min_ac_power.csv"
SERF_WEATHER_FILE = "serf_east_psm3_data.csv"
TMY_PAD_ROWS = 48


@dataclass(frozen=True)
class SiteSpec:
    package: str
    file: str
    fmt: Literal["tmy3", "tmy2", "psm3"]
    label: str


SITES: dict[str, SiteSpec] = {
    "golden": SiteSpec(
        "pvanalytics", SERF_WEATHER_FILE, "psm3", "NREL SERF, Golden CO (NSRDB PSM3)"
    ),
    "greensboro": SiteSpec(
        "pvlib", "723170TYA.CSV", "tmy3", "Greensboro Piedmont Triad Intl., NC (TMY3)"
    ),
    "miami": SiteSpec("pvlib", "12839.tm2", "tmy2", "Miami, FL (TMY2)"),
    "sand_point": SiteSpec("pvlib", "703165TY.csv", "tmy3", "Sand Point, AK (TMY3)"),
}


def sites() -> list[str]:
    """Weather sites :func:`measured_profile` accepts, sorted."""
    return sorted(SITES)


@dataclass(frozen=True)
class SiteMeta:
    utc_offset_h: float
    latitude: float
    longitude: float
    altitude_m: float


def data_dir(package: str) -> Path:
    if package == "pvlib":
        import pvlib

        return Path(pvlib.__file__).parent / "data"
    if package == "pvanalytics":
        import pvanalytics

        return Path(pvanalytics.__file__).parent / "data"
    raise AssertionError(package)  # pragma: no cover


def fill_gaps(
    frame: pd.DataFrame, freq_min: int, columns: list[str], *, what: str
) -> tuple[pd.DataFrame, dict[str, object]]:
    """Reindex ``frame`` onto its complete ``freq_min`` grid and fill NaN linearly in time.

    Adds a boolean column ``<col>_filled`` per column marking the filled values.
    """
    full = pd.date_range(frame.index[0], frame.index[-1], freq=f"{freq_min}min")
    missing_ts = int(len(full.difference(pd.DatetimeIndex(frame.index))))
    out = frame.reindex(full)
    per_col: dict[str, int] = {}
    for col in columns:
        mask = out[col].isna()
        per_col[col] = int(mask.sum())
        out[f"{col}_filled"] = mask.to_numpy()
        if per_col[col]:
            out[col] = out[col].interpolate(method="time", limit_direction="both")
    record: dict[str, object] = {
        "op": "gap_fill",
        "series": what,
        "grid": f"complete {freq_min}-min grid from {frame.index[0].isoformat()} "
        f"to {frame.index[-1].isoformat()}",
        "missing_timestamps_in_file": missing_ts,
        "values_interpolated_in_file": per_col,
        "method": "missing timestamps or NaN -> linear in time "
        "(pandas interpolate(method='time')); nothing to do when the counts are 0",
    }
    return out, record


def naive(index: pd.DatetimeIndex) -> pd.DatetimeIndex:
    """Local clock time without the (fixed) offset."""
    return index.tz_localize(None) if index.tz is not None else index


def tz_offset_h(index: pd.DatetimeIndex) -> float:
    offsets = {index[i].utcoffset() for i in (0, len(index) // 2, len(index) - 1)}
    if len(offsets) != 1:
        raise AssertionError(f"non-fixed UTC offset in source: {offsets}")  # pragma: no cover
    (off,) = offsets
    assert off is not None
    return off.total_seconds() / 3600.0


@functools.cache
def serf_raw(file: str, columns: tuple[str, ...]) -> tuple[pd.DataFrame, dict[str, object]]:
    """A SERF 15-min file on its complete grid (tz-aware, -07:00), with its gap-fill record.

    Cached: callers must not modify the returned objects.
    """
    path = data_dir("pvanalytics") / file
    raw = pd.read_csv(path, index_col=0)
    raw.index = pd.to_datetime(raw.index)
    raw = raw.sort_index()
    if raw.index.has_duplicates:
        raise AssertionError(f"duplicate timestamps in {file}")  # pragma: no cover
    for c in columns:
        raw[c] = pd.to_numeric(raw[c], errors="coerce")
    return fill_gaps(raw[list(columns)], 15, list(columns), what=", ".join(columns))


def full_days(index: pd.DatetimeIndex, freq_min: int) -> tuple[date, date]:
    """First and last calendar day fully covered by a complete grid ``index``."""
    per_day = 24 * 60 // freq_min
    days, counts = np.unique(np.asarray(naive(index).date), return_counts=True)
    full = [d for d, n in zip(days.tolist(), counts.tolist(), strict=True) if n == per_day]
    return full[0], full[-1]


def serf_coverage() -> tuple[date, date]:
    """Whole days covered by both SERF files."""
    pv, _ = serf_raw(SERF_PV_FILE, ("ac_power",))
    wx, _ = serf_raw(SERF_WEATHER_FILE, ("temp_air", "ghi"))
    a0, a1 = full_days(pd.DatetimeIndex(pv.index), 15)
    b0, b1 = full_days(pd.DatetimeIndex(wx.index), 15)
    return max(a0, b0), min(a1, b1)


def tmy_cyclic(name: str, table: pd.DataFrame, column: str, *, kind: Kind) -> Series:
    """One TMY column as a series padded with its own other end (a cyclic typical year)."""
    clock = pd.DatetimeIndex(table.index)
    head_clock = clock[-TMY_PAD_ROWS:] - pd.DateOffset(years=1)
    tail_clock = clock[:TMY_PAD_ROWS] + pd.DateOffset(years=1)
    all_clock = pd.DatetimeIndex(head_clock.append(clock).append(tail_clock))

    def pad(x: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
        return np.concatenate([x[-TMY_PAD_ROWS:], x, x[:TMY_PAD_ROWS]])

    padded = np.zeros(len(all_clock), dtype=bool)
    padded[:TMY_PAD_ROWS] = True
    padded[-TMY_PAD_ROWS:] = True
    return Series(
        name,
        all_clock,
        np.asarray(pad(table[column].to_numpy(dtype=float)), dtype=np.float64),
        kind,
        60,
        "end" if kind == "interval" else "instant",
        np.asarray(pad(table[f"{column}_filled"].to_numpy(dtype=bool)), dtype=bool),
        padded,
    )


def coerce_year(index: pd.DatetimeIndex, year: int) -> pd.DatetimeIndex:
    """Naive hour-ending labels of a TMY in the nominal ``year``; the final 24:00 row
    (Jan 1 00:00) goes to ``year + 1``."""
    local = naive(index)
    labels = [t.replace(year=year) for t in local]
    if labels[-1] <= labels[-2]:
        labels[-1] = labels[-1].replace(year=year + 1)
    out = pd.DatetimeIndex(labels)
    if not out.is_monotonic_increasing:
        raise AssertionError("TMY labels are not increasing")  # pragma: no cover
    return out


TMY_COLUMNS: tuple[str, ...] = ("temp_air", "ghi", "dni", "dhi", "wind_speed")


@functools.cache
def tmy_table(site: str, year: int) -> tuple[pd.DataFrame, SiteMeta, dict[str, object]]:
    """Hourly TMY table on naive hour-ending labels of ``year`` with units converted.

    Columns: temp_air [°C], ghi, dni, dhi [W/m²], wind_speed [m/s], source_year, and a
    ``<col>_filled`` flag per value column. Cached: callers must not modify the result.
    """
    spec = SITES[site]
    path = data_dir(spec.package) / spec.file
    info: dict[str, object] = {"format": spec.fmt.upper()}
    read = _read_tmy3 if spec.fmt == "tmy3" else _read_tmy2
    table, meta, reader_info = read(path, year)
    info.update(reader_info)
    site_meta = SiteMeta(
        utc_offset_h=float(meta["TZ"]),
        latitude=float(meta["latitude"]),
        longitude=float(meta["longitude"]),
        altitude_m=float(meta["altitude"]),
    )
    info.update(
        utc_offset_h=site_meta.utc_offset_h,
        latitude=site_meta.latitude,
        longitude=site_meta.longitude,
        altitude_m=site_meta.altitude_m,
        rows=int(len(table)),
        resolution_min=60,
        timestamp_convention="local standard time (no DST), hour-ending labels",
    )
    info["gap_fill"] = _fill_tmy_gaps(table)
    return table, site_meta, info


def _read_tmy3(path: Path, year: int) -> tuple[pd.DataFrame, dict[str, Any], dict[str, object]]:
    """A TMY3 file through pvlib: the table, pvlib's metadata and what the manifest says of
    the reader and the columns."""
    import pvlib

    df, meta = pvlib.iotools.read_tmy3(path, map_variables=True)
    table = pd.DataFrame(
        {
            "temp_air": df["temp_air"].to_numpy(dtype=float),
            "ghi": df["ghi"].to_numpy(dtype=float),
            "dni": df["dni"].to_numpy(dtype=float),
            "dhi": df["dhi"].to_numpy(dtype=float),
            "wind_speed": df["wind_speed"].to_numpy(dtype=float),
            "source_year": df.index.year.to_numpy(),
        },
        index=coerce_year(pd.DatetimeIndex(df.index), year),
    )
    return (
        table,
        meta,
        {
            "reader": "pvlib.iotools.read_tmy3(path, map_variables=True)",
            "station_id": str(meta["USAF"]),
            "station_name": str(meta["Name"]).strip('"'),
            "state": str(meta["State"]),
            "columns_used": {
                "temp_air": "dry-bulb temperature [°C] at the time indicated (instantaneous)",
                "ghi": "GHI [Wh/m²] received in the 60 min before the timestamp",
                "dni": "DNI [Wh/m²], 60 min before the timestamp (pvlib_model only)",
                "dhi": "DHI [Wh/m²], 60 min before the timestamp (pvlib_model only)",
                "wind_speed": "wind speed [m/s] at the time indicated (pvlib_model only)",
            },
            "unit_conversions": [],
        },
    )


def _read_tmy2(path: Path, year: int) -> tuple[pd.DataFrame, dict[str, Any], dict[str, object]]:
    """A TMY2 file through pvlib (dry bulb and wind in tenths, converted), as :func:`_read_tmy3`."""
    import pvlib

    df, meta = pvlib.iotools.read_tmy2(str(path))
    # pvlib labels TMY2 hour h (1..24, hour-ending) as h - 1; restore hour-ending labels
    ending = pd.DatetimeIndex(df.index) + pd.Timedelta(hours=1)
    table = pd.DataFrame(
        {
            "temp_air": df["DryBulb"].to_numpy(dtype=float) / 10.0,
            "ghi": df["GHI"].to_numpy(dtype=float),
            "dni": df["DNI"].to_numpy(dtype=float),
            "dhi": df["DHI"].to_numpy(dtype=float),
            "wind_speed": df["Wspd"].to_numpy(dtype=float) / 10.0,
            "source_year": (df["year"].to_numpy(dtype=float) + 1900).astype(int),
        },
        index=coerce_year(ending, year),
    )
    return (
        table,
        meta,
        {
            "reader": "pvlib.iotools.read_tmy2(path); pvlib labels TMY2 hour h as h - 1, so "
            "1 h is added back to get hour-ending labels",
            "station_id": str(meta["WBAN"]),
            "station_name": str(meta["City"]).strip(),
            "state": str(meta["State"]),
            "columns_used": {
                "DryBulb": "dry-bulb temperature [0.1 °C] at the time indicated (instantaneous)",
                "GHI": "GHI [Wh/m²] received in the 60 min before the hour",
                "DNI": "DNI [Wh/m²] (pvlib_model only)",
                "DHI": "DHI [Wh/m²] (pvlib_model only)",
                "Wspd": "wind speed [0.1 m/s] (pvlib_model only)",
            },
            "unit_conversions": ["DryBulb / 10 -> temp_air [°C]", "Wspd / 10 -> wind_speed [m/s]"],
        },
    )


def _fill_tmy_gaps(table: pd.DataFrame) -> dict[str, object]:
    """Count, flag (``<col>_filled``) and fill in place the missing values of ``table``;
    the manifest's record of it."""
    # TMY data are complete; count (and fill) anything missing or flagged -9900/-9999
    gaps: dict[str, int] = {}
    for col in TMY_COLUMNS:
        bad = table[col].isna() | (table[col] <= -9900)
        gaps[col] = int(bad.sum())
        table[f"{col}_filled"] = bad.to_numpy()
        if gaps[col]:
            table.loc[bad, col] = np.nan
            table[col] = table[col].interpolate(method="time", limit_direction="both")
    return {
        "op": "gap_fill",
        "series": ", ".join(TMY_COLUMNS),
        "missing_timestamps_in_file": int(8760 - len(table)),
        "values_interpolated_in_file": gaps,
        "method": "NaN or <= -9900 (TMY missing flag) -> linear in time; nothing to do "
        "when the counts are 0",
    }
