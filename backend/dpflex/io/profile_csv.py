"""Profile CSV: PV and weather, one row per control step (docs/formats.md).

Columns: ``timestamp``, ``pv_kw``, ``temp_outdoor_c``, ``ghi_w_m2`` (required),
``base_load_kw`` (optional); any other column is an error. Columns may come in any order.

The reader checks the file row by row and raises the first problem it finds as an
``InvalidProfileError`` naming the file, the 1-based data row (row N is line N + 1) and the
column. Rules:

- ``timestamp``: ISO 8601 with a UTC offset (``2016-07-01T00:00:00-05:00``; a trailing
  ``Z`` means UTC). The offset may change between rows (e.g. at a DST change): spacing is
  measured in absolute time. Timestamps must increase with one constant spacing, taken
  from the first two rows; a gap (missing rows) or an unequal spacing is an error at the
  row where the spacing breaks. At least 2 rows are needed (the spacing is the step
  length ``t_step_h``).
- the step length (the spacing) between 1 min and 1 h.
- ``pv_kw``: in [-1e7, 1e7] kW; negative values (inverter night draw) are clipped to 0
  and counted in ``Profile.negative_pv_clipped``, which callers must report.
- ``ghi_w_m2``: in [0, 2000] W/m². Negative values are an error, not clipped: clip
  night-time sensor offsets before writing the file, and say so in the run's manifest.
- ``temp_outdoor_c``: in [-90, 60] °C.
- ``base_load_kw``: in [0, 1e7] kW.

(:data:`dpflex.core.physical_ranges.PROFILE_RANGES`: physical bounds, not typical
values.)
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np

from dpflex.core.errors import InputFileError, InvalidProfileError
from dpflex.core.physical_ranges import (
    PROFILE_RANGES,
    T_STEP_MAX,
    T_STEP_MIN,
    t_step_in_range,
)
from dpflex.core.profile import PROFILE_OPTIONAL_COLUMNS, PROFILE_REQUIRED_COLUMNS, Profile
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

_DEFAULT_NAME = "uploaded profile CSV"
_EXAMPLE = "2016-07-01T00:00:00-05:00"
_VALUE_COLUMNS = ("pv_kw", "temp_outdoor_c", "ghi_w_m2", "base_load_kw")
_NON_NEGATIVE = {
    "ghi_w_m2": "W/m² (clip night-time sensor offsets to 0 before loading)",
    "base_load_kw": "kW",
}


def format_duration(delta: timedelta) -> str:
    """A spacing in words: ``'10 min'``, ``'1 h'``, ``'90 s'``, ``'-5 min'``."""
    seconds = delta.total_seconds()
    if seconds != 0 and seconds % 3600 == 0:
        return f"{seconds / 3600:g} h"
    if seconds % 60 == 0:
        return f"{seconds / 60:g} min"
    return f"{seconds:g} s"


def parse_timestamp(
    cell: str, name: str, row: int, *, column: str = "timestamp",
    error: type[InputFileError] = InvalidProfileError,
) -> datetime:
    """An ISO 8601 cell with a UTC offset (a trailing ``Z`` means UTC), or ``error``
    naming file, row and ``column``."""
    if cell == "":
        raise error(
            name,
            f"the cell is empty; a timestamp such as {_EXAMPLE} is required",
            row=row,
            column=column,
        )
    try:
        ts = datetime.fromisoformat(cell)
    except ValueError as exc:
        raise error(
            name,
            f"'{cell}' is not an ISO 8601 timestamp (expected e.g. {_EXAMPLE})",
            row=row,
            column=column,
        ) from exc
    if ts.tzinfo is None or ts.utcoffset() is None:
        raise error(
            name,
            f"'{cell}' has no UTC offset; write e.g. {_EXAMPLE} (or a trailing 'Z' for UTC)",
            row=row,
            column=column,
        )
    return ts


def _check_spacing(
    ts: datetime, previous: datetime, step: timedelta | None, name: str, row: int
) -> timedelta:
    """Check the spacing of ``ts`` after ``previous``; return the step length."""
    found = ts.astimezone(UTC) - previous.astimezone(UTC)
    if found <= timedelta(0):
        raise InvalidProfileError(
            name,
            f"timestamp {ts.isoformat()} is not after the previous row's"
            f" {previous.isoformat()} (found spacing {format_duration(found)});"
            " timestamps must increase",
            row=row,
            column="timestamp",
        )
    if step is None:
        if not t_step_in_range(found):
            raise InvalidProfileError(
                name,
                f"step length {format_duration(found)} (from {previous.isoformat()} to"
                f" {ts.isoformat()}) is out of range: must be between"
                f" {format_duration(T_STEP_MIN)} and {format_duration(T_STEP_MAX)}",
                row=row,
                column="timestamp",
            )
        return found
    if found != step:
        if found % step == timedelta(0):
            missing = found // step - 1
            what = f"gap of {missing} missing step{'s' if missing > 1 else ''}"
        else:
            what = "unequal spacing"
        raise InvalidProfileError(
            name,
            f"{what} before this row: expected spacing {format_duration(step)},"
            f" found {format_duration(found)} (from {previous.isoformat()}"
            f" to {ts.isoformat()})",
            row=row,
            column="timestamp",
        )
    return step


def read_profile_csv(source: CsvSource | CsvTable, *, file_name: str | None = None) -> Profile:
    """Read and validate a profile CSV file.

    Parameters
    ----------
    source : path of the file (``str`` or path-like), or its content as bytes (an upload)
    file_name : name used in error messages; default: the basename of the path, or
        ``"uploaded profile CSV"`` for bytes

    Returns
    -------
    Profile : timestamps as given (timezone-aware, offsets kept), ``t_step_h`` the spacing
        [h], ``negative_pv_clipped`` the number of negative ``pv_kw`` cells set to 0

    Raises
    ------
    InvalidProfileError
        The first problem found: unreadable, empty, binary or non-UTF-8 file; missing,
        unknown, unnamed or duplicated columns (row 0); a row with the wrong number of
        cells; an empty, non-numeric or non-finite cell; a timestamp that is not ISO 8601
        or has no UTC offset; timestamps not increasing or not equally spaced; a step
        length outside 1 min to 1 h; a value outside its physical range (negative
        ``ghi_w_m2`` or ``base_load_kw`` among them); fewer than 2 data rows.
    """
    table = read_table(
        source, file_name=file_name, default_name=_DEFAULT_NAME, error=InvalidProfileError
    )
    name = table.file
    position = check_header(
        table,
        required=PROFILE_REQUIRED_COLUMNS,
        optional=PROFILE_OPTIONAL_COLUMNS,
        error=InvalidProfileError,
    )
    if not table.rows:
        raise InvalidProfileError(name, "the file has a header but no data rows")

    present = [col for col in _VALUE_COLUMNS if col in position]
    values: dict[str, list[float]] = {col: [] for col in present}
    stamps: list[datetime] = []
    step: timedelta | None = None
    clipped = 0
    for row, record in iter_records(table, position, InvalidProfileError):
        ts: datetime | None = None
        for col, cell in record.items():
            if col == "timestamp":
                ts = parse_timestamp(cell, name, row)
                continue
            value = parse_float(cell, file=name, row=row, column=col, error=InvalidProfileError)
            if col in _NON_NEGATIVE and value < 0:
                raise InvalidProfileError(
                    name,
                    f"{col} = {cell} is negative: must be >= 0 {_NON_NEGATIVE[col]}",
                    row=row,
                    column=col,
                )
            allowed = PROFILE_RANGES[col]
            if not allowed.contains(value):
                raise InvalidProfileError(
                    name,
                    f"{col} = {cell} is out of range: must be {allowed.words()}",
                    row=row,
                    column=col,
                )
            if col == "pv_kw" and value <= 0:
                if value < 0:
                    clipped += 1
                value = 0.0  # also turns -0.0 into 0.0
            values[col].append(value)
        if ts is None:  # pragma: no cover - check_header guarantees the column
            raise AssertionError("timestamp column missing after the header check")
        if stamps:
            step = _check_spacing(ts, stamps[-1], step, name, row)
        stamps.append(ts)

    if step is None:
        raise InvalidProfileError(
            name,
            "the file has a single data row; at least 2 are needed (the spacing of"
            " the timestamps is the step length)",
        )
    return Profile(
        timestamp=tuple(stamps),
        pv_kw=np.array(values["pv_kw"], dtype=np.float64),
        temp_outdoor_c=np.array(values["temp_outdoor_c"], dtype=np.float64),
        ghi_w_m2=np.array(values["ghi_w_m2"], dtype=np.float64),
        t_step_h=step.total_seconds() / 3600.0,
        base_load_kw=(
            np.array(values["base_load_kw"], dtype=np.float64) if "base_load_kw" in values else None
        ),
        negative_pv_clipped=clipped,
    )


def profile_to_csv(profile: Profile) -> str:
    """Write a profile as CSV text that ``read_profile_csv`` reads back exactly.

    Parameters
    ----------
    profile : the profile

    Returns
    -------
    str : CSV text with columns ``timestamp, pv_kw, temp_outdoor_c, ghi_w_m2`` and
        ``base_load_kw`` when the profile has it; timestamps in ISO 8601 with their UTC
        offset (``2016-07-01T00:00:00-05:00``); numbers in Python's shortest round-trip
        form (``repr``); ``'\\n'`` line ends

    Raises
    ------
    ValueError
        A timestamp without a UTC offset (the reader would reject the file).
    """
    for k, ts in enumerate(profile.timestamp):
        if ts.tzinfo is None or ts.utcoffset() is None:
            raise ValueError(f"timestamp {k} ({ts.isoformat()}) has no UTC offset")
    header = list(PROFILE_REQUIRED_COLUMNS)
    columns = [profile.pv_kw, profile.temp_outdoor_c, profile.ghi_w_m2]
    if profile.base_load_kw is not None:
        header.append("base_load_kw")
        columns.append(profile.base_load_kw)
    rows = [
        [ts.isoformat(), *(format_float(col[k]) for col in columns)]
        for k, ts in enumerate(profile.timestamp)
    ]
    return write_csv(header, rows)
