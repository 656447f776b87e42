"""The weather of a site (temp_outdoor_c, ghi_w_m2) as source series, with the record of
the file it came from."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from .provenance import file_record
from .readers import (
    SERF_LATITUDE,
    SERF_LONGITUDE,
    SERF_WEATHER_FILE,
    SITES,
    TMY_PAD_ROWS,
    naive,
    serf_raw,
    tmy_cyclic,
    tmy_table,
    tz_offset_h,
)
from .resampling import Series


@dataclass(frozen=True)
class Weather:
    """A site's weather as source series, with the manifest's records of it.

    utc_offset_h : the site's standard-time offset [h]; longitude, latitude [°]
    source : the weather file's record; transformations : its gap fill
    source_years : real year of each (padded) TMY row; None for the measured PSM3 file
    """

    site: str
    utc_offset_h: float
    longitude: float
    latitude: float
    temp: Series
    ghi: Series
    source: dict[str, object]
    transformations: list[dict[str, object]]
    source_years: npt.NDArray[np.int64] | None


def load_weather(site: str, year: int) -> Weather:
    """The weather of ``site`` (TMY rows of the nominal ``year``), with its source record."""
    spec = SITES[site]
    source: dict[str, object] = {
        "role": "weather (temp_outdoor_c, ghi_w_m2)",
        "site": site,
        "site_label": spec.label,
        **file_record(spec.package, spec.file),
    }
    if spec.fmt == "psm3":
        return _psm3_weather(site, source)
    return _tmy_weather(site, year, source)


def _psm3_weather(site: str, source: dict[str, object]) -> Weather:
    """The SERF PSM3 file's 15-min weather; ``source`` gains what the file holds and how
    its values were checked to lie on lines between the hh:30 values."""
    frame, gap_record = serf_raw(SERF_WEATHER_FILE, ("temp_air", "ghi"))
    offset = tz_offset_h(pd.DatetimeIndex(frame.index))
    clock = naive(pd.DatetimeIndex(frame.index))
    # Verify (and record) that the 15-min values lie on lines between the hh:30 values
    deviation: dict[str, float] = {}
    anchors = np.asarray(clock.minute == 30)
    first, last = np.flatnonzero(anchors)[[0, -1]]
    t = clock.asi8.astype(float)
    for col in ("temp_air", "ghi"):
        x = frame[col].to_numpy(dtype=float)
        lin = np.interp(t[first : last + 1], t[anchors], x[anchors])
        deviation[col] = float(np.max(np.abs(lin - x[first : last + 1])))
    source.update(
        format="CSV (pvanalytics example data, NSRDB PSM3)",
        columns_used={
            "measured_on": "timestamp, ISO 8601 with -07:00 (local standard time)",
            "temp_air": "air temperature [°C], treated as instantaneous",
            "ghi": "GHI [W/m²], treated as instantaneous",
        },
        rows=int(len(frame)),
        resolution_min=15,
        utc_offset_h=offset,
        latitude=SERF_LATITUDE,
        longitude=SERF_LONGITUDE,
        coordinates_note="approximate SERF coordinates, not stored in the file",
        file_observation=(
            "the 15-min temp_air and ghi lie on straight lines between the hh:30 "
            "values, i.e. hourly PSM3 data linearly interpolated before packaging; max "
            f"deviation found: temp_air {deviation['temp_air']:.3g} °C, "
            f"ghi {deviation['ghi']:.3g} W/m²"
        ),
    )

    def series(name: str, col: str) -> Series:
        return Series(
            name,
            clock,
            frame[col].to_numpy(dtype=float),
            "instantaneous",
            15,
            "instant",
            frame[f"{col}_filled"].to_numpy(dtype=bool),
        )

    return Weather(
        site,
        offset,
        SERF_LONGITUDE,
        SERF_LATITUDE,
        series("temp_outdoor_c", "temp_air"),
        series("ghi_w_m2", "ghi"),
        source,
        [dict(gap_record)],
        None,
    )


def _tmy_weather(site: str, year: int, source: dict[str, object]) -> Weather:
    """A TMY site's hourly weather as a cyclic typical year; ``source`` gains the reader's
    record (station, columns, conversions)."""
    table, meta, info = tmy_table(site, year)
    info = copy.deepcopy(info)
    tmy_gap = info.pop("gap_fill")
    assert isinstance(tmy_gap, dict)
    source.update(info)
    years = np.concatenate(
        [
            table["source_year"].to_numpy()[-TMY_PAD_ROWS:],
            table["source_year"].to_numpy(),
            table["source_year"].to_numpy()[:TMY_PAD_ROWS],
        ]
    ).astype(np.int64)
    return Weather(
        site,
        meta.utc_offset_h,
        meta.longitude,
        meta.latitude,
        tmy_cyclic("temp_outdoor_c", table, "temp_air", kind="instantaneous"),
        tmy_cyclic("ghi_w_m2", table, "ghi", kind="interval"),
        source,
        [tmy_gap],
        years,
    )
