"""Uploaded forecast CSV (docs/forecasts.md): what a vendor forecast said, and when.

Columns: ``issued_at`` (ISO 8601 with a UTC offset: when the forecast was issued),
``timestamp`` (the start of the step it forecasts, a timestamp of the profile, at or after
``issued_at``), ``pv_kw`` (required), ``temp_outdoor_c``, ``ghi_w_m2`` (optional; an empty
cell means "not forecast", and the controller falls back to persistence there). Any other
column is an error (units are in the names: ``pv_w`` is not ``pv_kw``).

The reader raises the first problem it finds as an ``InvalidForecastError`` naming the
file, the 1-based data row and the column: unreadable or non-UTF-8 file; missing or
unknown columns; a bad timestamp; ``timestamp`` before ``issued_at``; with a profile, a
``timestamp`` that is not one of its step starts; a negative or non-finite ``pv_kw`` or
``ghi_w_m2``; the same (issued_at, timestamp) twice.
"""

from __future__ import annotations

from datetime import datetime

import numpy as np

from dpflex.core.errors import InvalidForecastError
from dpflex.core.forecast import UploadedForecast
from dpflex.core.profile import Profile
from dpflex.io._csv import (
    CsvSource,
    CsvTable,
    check_header,
    format_float,
    iter_records,
    parse_float,
    read_table,
    write_csv,
)
from dpflex.io.profile_csv import parse_timestamp

FORECAST_REQUIRED_COLUMNS = ("issued_at", "timestamp", "pv_kw")
FORECAST_OPTIONAL_COLUMNS = ("temp_outdoor_c", "ghi_w_m2")
_DEFAULT_NAME = "uploaded forecast CSV"


def read_forecast_csv(
    source: CsvSource | CsvTable, *, profile: Profile | None = None, file_name: str | None = None
) -> UploadedForecast:
    """Read and validate a forecast CSV; with ``profile``, check its targets are steps of it.

    Returns
    -------
    UploadedForecast : one entry per row, in file order (times as seconds since the epoch)
    """
    table = read_table(
        source, file_name=file_name, default_name=_DEFAULT_NAME, error=InvalidForecastError
    )
    name = table.file
    position = check_header(table, required=FORECAST_REQUIRED_COLUMNS,
                            optional=FORECAST_OPTIONAL_COLUMNS, error=InvalidForecastError)
    if not table.rows:
        raise InvalidForecastError(name, "the file has a header but no data rows")
    steps = {} if profile is None else {t.timestamp(): k for k, t in enumerate(profile.timestamp)}
    issued: list[float] = []
    target: list[float] = []
    values: dict[str, list[float]] = {c: [] for c in ("pv_kw", *FORECAST_OPTIONAL_COLUMNS)}
    seen: dict[tuple[float, float], int] = {}
    for row, record in iter_records(table, position, InvalidForecastError):
        issued_at = parse_timestamp(record["issued_at"], name, row, column="issued_at",
                                    error=InvalidForecastError)
        ts = parse_timestamp(record["timestamp"], name, row, column="timestamp",
                             error=InvalidForecastError)
        if ts < issued_at:
            raise InvalidForecastError(
                name, f"timestamp {ts.isoformat()} is before issued_at {issued_at.isoformat()}:"
                " a forecast is of a step that starts at or after its issue",
                row=row, column="timestamp")
        if profile is not None:
            if ts.timestamp() not in steps:
                raise InvalidForecastError(
                    name, f"timestamp {ts.isoformat()} is not a step of the profile (its steps "
                    f"start at {profile.timestamp[0].isoformat()} and every "
                    f"{profile.t_step_min:g} min to {profile.timestamp[-1].isoformat()})",
                    row=row, column="timestamp")
        key = (issued_at.timestamp(), ts.timestamp())
        if key in seen:
            raise InvalidForecastError(
                name, f"the forecast issued at {issued_at.isoformat()} for {ts.isoformat()} "
                f"is given twice (rows {seen[key]} and {row})", row=row, column="timestamp")
        seen[key] = row
        for col in values:
            cell = record.get(col, "")
            if col != "pv_kw" and cell == "":
                values[col].append(float("nan"))
                continue
            value = parse_float(cell, file=name, row=row, column=col, error=InvalidForecastError)
            if col in ("pv_kw", "ghi_w_m2") and value < 0:
                unit = "kW" if col == "pv_kw" else "W/m²"
                raise InvalidForecastError(name, f"{col} = {cell} is negative: must be >= 0 "
                                           f"{unit}", row=row, column=col)
            values[col].append(value)
        issued.append(key[0])
        target.append(key[1])
    return UploadedForecast(
        np.array(issued), np.array(target), np.array(values["pv_kw"]),
        np.array(values["temp_outdoor_c"]), np.array(values["ghi_w_m2"]))


def forecast_to_csv(forecast: UploadedForecast, *, utc_offset_of: datetime) -> str:
    """Write ``forecast`` as CSV text ``read_forecast_csv`` reads back exactly; times in
    the UTC offset of ``utc_offset_of``."""
    tz = utc_offset_of.tzinfo
    header = list(FORECAST_REQUIRED_COLUMNS + FORECAST_OPTIONAL_COLUMNS)
    rows = []
    for i in range(forecast.rows):
        cells = [datetime.fromtimestamp(forecast.issued_at_s[i], tz).isoformat(),
                 datetime.fromtimestamp(forecast.target_s[i], tz).isoformat(),
                 format_float(forecast.pv_kw[i])]
        for arr in (forecast.temp_outdoor_c, forecast.ghi_w_m2):
            cells.append("" if np.isnan(arr[i]) else format_float(arr[i]))
        rows.append(cells)
    return write_csv(header, rows)
