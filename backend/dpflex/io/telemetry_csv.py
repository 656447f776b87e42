"""Thermostat telemetry CSV: one row per building and sample (``docs/formats.md``).

Columns: ``timestamp``, ``building_id``, ``temp_indoor_c`` and exactly one of ``hvac_on``
(0/1) or ``hvac_runtime_fraction`` (0-1), all required; ``hvac_power_kw`` (rated electric
power when ON [kW]), ``cop`` (nameplate) and ``temp_setpoint_c`` optional; any other
column is an error. Columns may come in any order; buildings' rows may interleave.

A row's ``hvac_on`` / ``hvac_runtime_fraction`` is the state (share of time ON) from its
timestamp to the building's next sample: the zero-order hold of the thermal model.

The reader checks the file row by row and raises the first problem as an
``InvalidTelemetryError`` naming the file, the 1-based data row (row N is line N + 1) and
the column (or the building). Rules:

- the header has at most :data:`MAX_COLUMNS` columns (checked before unknown names are
  matched against the known ones);
- ``timestamp``: ISO 8601 with a UTC offset (a trailing ``Z`` means UTC); within a
  building the timestamps increase strictly (rows of different buildings may interleave);
  the median spacing of a building's samples is between 1 min and 1 h; gaps are allowed;
- ``building_id``: as in the fleet CSV (letters, digits, ``_``, then ``.`` and ``-``, at
  most 64 characters);
- ``temp_indoor_c`` in [-60, 80] °C, ``temp_setpoint_c`` in [0, 50] °C, ``hvac_on`` 0 or 1,
  ``hvac_runtime_fraction`` in [0, 1], ``hvac_power_kw`` in (0, 10000] kW, ``cop`` in
  (0, 15] (:data:`dpflex.core.physical_ranges.TELEMETRY_RANGES`); ``hvac_power_kw`` and
  ``cop`` are the same on every row of a building;
- every building has at least :data:`MIN_SPAN_H` hours of data.
"""

from __future__ import annotations

import re
from datetime import UTC

import numpy as np

from dpflex.core.errors import InvalidTelemetryError
from dpflex.core.fit.telemetry import SECONDS_PER_HOUR, BuildingTelemetry
from dpflex.core.physical_ranges import T_STEP_MAX, T_STEP_MIN, TELEMETRY_RANGES
from dpflex.io._csv import CsvSource, CsvTable, check_header, iter_records, parse_float, read_table
from dpflex.io.fleet_csv import BUILDING_ID_MAX_CHARS, BUILDING_ID_PATTERN
from dpflex.io.profile_csv import format_duration, parse_timestamp

_DEFAULT_NAME = "uploaded telemetry CSV"
REQUIRED_COLUMNS: tuple[str, ...] = ("timestamp", "building_id", "temp_indoor_c")
HVAC_COLUMNS: tuple[str, ...] = ("hvac_on", "hvac_runtime_fraction")
OPTIONAL_COLUMNS: tuple[str, ...] = ("hvac_power_kw", "cop", "temp_setpoint_c")
#: Most columns a header may have (the known ones are 8).
MAX_COLUMNS = 64
#: A building needs at least this much data [h].
MIN_SPAN_H = 24.0
_BUILDING_ID = re.compile(BUILDING_ID_PATTERN)
_CONSTANT = ("hvac_power_kw", "cop")


class _Building:
    def __init__(self, row: int) -> None:
        self.first_row = row
        self.last_row = row
        self.time_s: list[float] = []
        self.stamp: list[str] = []
        self.values: dict[str, list[float]] = {}
        self.constant: dict[str, tuple[float, int]] = {}


def read_telemetry_csv(  # noqa: C901  one check per column rule, each naming its row
    source: CsvSource | CsvTable, *, file_name: str | None = None
) -> list[BuildingTelemetry]:
    """Read and validate a thermostat telemetry CSV file.

    Parameters
    ----------
    source : path of the file, or its content as bytes (an upload)
    file_name : name used in error messages; default: the basename of the path, or
        ``"uploaded telemetry CSV"`` for bytes

    Returns
    -------
    list of BuildingTelemetry : one per building, in order of first appearance

    Raises
    ------
    InvalidTelemetryError
        The first problem found (see the module docstring).
    """
    table = read_table(
        source, file_name=file_name, default_name=_DEFAULT_NAME, error=InvalidTelemetryError
    )
    name = table.file
    if len(table.header) > MAX_COLUMNS:
        raise InvalidTelemetryError(
            name, f"the header has {len(table.header)} columns; a telemetry file has at most"
            f" {len(REQUIRED_COLUMNS) + 1 + len(OPTIONAL_COLUMNS)} known columns (limit"
            f" {MAX_COLUMNS})", row=0)
    hvac = [c for c in HVAC_COLUMNS if c in table.header]
    if len(hvac) == 2:
        raise InvalidTelemetryError(
            name, "give either hvac_on or hvac_runtime_fraction, not both", row=0,
            column="hvac_runtime_fraction")
    required = (*REQUIRED_COLUMNS, hvac[0] if hvac else "hvac_on")
    optional = (*OPTIONAL_COLUMNS, *(() if hvac else ("hvac_runtime_fraction",)))
    try:
        position = check_header(table, required=required, optional=optional,
                                error=InvalidTelemetryError)
    except InvalidTelemetryError as err:
        if not hvac and err.column == "hvac_on":
            raise InvalidTelemetryError(
                name, err.detail.replace("missing column: 'hvac_on'",
                                         "missing column: 'hvac_on' or 'hvac_runtime_fraction'"),
                row=0, column="hvac_on") from None
        raise
    if not table.rows:
        raise InvalidTelemetryError(name, "the file has a header but no data rows")

    buildings: dict[str, _Building] = {}
    for row, record in iter_records(table, position, InvalidTelemetryError):
        bid = record["building_id"]
        _check_id(bid, name, row)
        ts = parse_timestamp(record["timestamp"], name, row, error=InvalidTelemetryError)
        t_s = ts.astimezone(UTC).timestamp()
        b = buildings.get(bid)
        if b is None:
            b = buildings[bid] = _Building(row)
        elif t_s <= b.time_s[-1]:
            raise InvalidTelemetryError(
                name,
                f"timestamp {ts.isoformat()} of building '{bid}' is not after its previous"
                f" sample {b.stamp[-1]} (row {b.last_row}); a building's timestamps must"
                " increase",
                row=row, column="timestamp")
        for col, cell in record.items():
            if col in ("timestamp", "building_id"):
                continue
            value = parse_float(cell, file=name, row=row, column=col,
                                error=InvalidTelemetryError)
            allowed = TELEMETRY_RANGES[col]
            if not allowed.contains(value) or (col == "hvac_on" and value not in (0.0, 1.0)):
                rule = "0 or 1" if col == "hvac_on" else allowed.words()
                raise InvalidTelemetryError(
                    name, f"{col} = {cell} is out of range: must be {rule}",
                    row=row, column=col)
            if col in _CONSTANT:
                first = b.constant.setdefault(col, (value, row))
                if value != first[0]:
                    raise InvalidTelemetryError(
                        name, f"{col} of building '{bid}' changes from {first[0]:g} (row"
                        f" {first[1]}) to {value:g}: it is the unit's nameplate value, one"
                        " per building", row=row, column=col)
                continue
            b.values.setdefault(col, []).append(value)
        b.time_s.append(t_s)
        b.stamp.append(ts.isoformat())
        b.last_row = row
    return [_building(bid, b, name) for bid, b in buildings.items()]


def _check_id(cell: str, name: str, row: int) -> None:
    if cell == "":
        raise InvalidTelemetryError(name, "building_id is empty", row=row, column="building_id")
    if len(cell) > BUILDING_ID_MAX_CHARS or not _BUILDING_ID.fullmatch(cell):
        shown = cell if len(cell) <= 80 else cell[:77] + "..."
        raise InvalidTelemetryError(
            name, f"building_id {shown!r} is not allowed: use 1 to {BUILDING_ID_MAX_CHARS}"
            " letters, digits, '_', '.' and '-', starting with a letter, digit or '_'",
            row=row, column="building_id")


def _building(bid: str, b: _Building, name: str) -> BuildingTelemetry:
    times = np.array(b.time_s)
    span_h = (times[-1] - times[0]) / SECONDS_PER_HOUR
    where = f"building '{bid}' (rows {b.first_row} to {b.last_row})"
    if span_h < MIN_SPAN_H:
        raise InvalidTelemetryError(
            name, f"{where} has {span_h:.3g} h of data, from {b.stamp[0]} to {b.stamp[-1]}:"
            f" at least {MIN_SPAN_H:g} h are needed to fit it", row=b.first_row,
            column="building_id")
    spacing_s = float(np.median(np.diff(times)))
    if not T_STEP_MIN.total_seconds() <= spacing_s <= T_STEP_MAX.total_seconds():
        from datetime import timedelta

        raise InvalidTelemetryError(
            name, f"{where} is sampled every {format_duration(timedelta(seconds=spacing_s))}"
            f" (median spacing): the interval must be between {format_duration(T_STEP_MIN)}"
            f" and {format_duration(T_STEP_MAX)}", row=b.first_row, column="timestamp")
    u = b.values.get("hvac_on", b.values.get("hvac_runtime_fraction"))
    setpoint = b.values.get("temp_setpoint_c")
    return BuildingTelemetry(
        building_id=bid,
        time_s=times,
        temp_indoor_c=np.array(b.values["temp_indoor_c"]),
        hvac_fraction=np.array(u),
        hvac_power_kw=b.constant["hvac_power_kw"][0] if "hvac_power_kw" in b.constant else None,
        cop=b.constant["cop"][0] if "cop" in b.constant else None,
        temp_setpoint_c=None if setpoint is None else np.array(setpoint),
        first_row=b.first_row,
    )


def telemetry_to_csv(buildings: list[BuildingTelemetry], *, runtime_fraction: bool = True) -> str:
    """Write telemetry as CSV text that :func:`read_telemetry_csv` reads back.

    Timestamps are written in UTC to the millisecond; numbers in Python's shortest
    round-trip form. ``hvac_power_kw``, ``cop`` and ``temp_setpoint_c`` are written when
    every building has them.
    """
    from datetime import datetime

    from dpflex.io._csv import format_float, write_csv

    power = all(b.hvac_power_kw is not None for b in buildings)
    cop = all(b.cop is not None for b in buildings)
    setpoint = all(b.temp_setpoint_c is not None for b in buildings)
    header = ["timestamp", "building_id", "temp_indoor_c",
              "hvac_runtime_fraction" if runtime_fraction else "hvac_on"]
    header += [c for c, ok in (("hvac_power_kw", power), ("cop", cop),
                               ("temp_setpoint_c", setpoint)) if ok]
    rows: list[list[str]] = []
    for b in buildings:
        for k in range(b.samples):
            stamp = datetime.fromtimestamp(float(b.time_s[k]), UTC).isoformat(
                timespec="milliseconds")
            u = float(b.hvac_fraction[k])
            cells = [stamp, b.building_id, format_float(b.temp_indoor_c[k]),
                     format_float(u) if runtime_fraction else str(int(u >= 0.5))]
            if power:
                cells.append(format_float(b.hvac_power_kw))  # type: ignore[arg-type]
            if cop:
                cells.append(format_float(b.cop))  # type: ignore[arg-type]
            if setpoint:
                cells.append(format_float(b.temp_setpoint_c[k]))  # type: ignore[index]
            rows.append(cells)
    return write_csv(header, rows)
