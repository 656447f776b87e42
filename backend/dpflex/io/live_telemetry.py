"""A live session's telemetry: what the meter and the buildings report (docs/live.md,
Telemetry in), read from JSON or CSV into :class:`MeterReading` and
:class:`BuildingReading`.

JSON: ``{"meter": [...], "buildings": [...]}`` (either list may be left out), each item an
object with the columns below as keys; a bad item is refused naming its field,
``meter[3].pv_kw`` (the list, the 0-based item, the key), as the service names them.

CSV: a meter file ``valid_at,pv_kw,temp_outdoor_c,ghi_w_m2`` or a building file
``valid_at,building_id,temp_indoor_c[,hvac_on]``, told apart by the header (a
``building_id`` column makes it a building file); columns in any order. A bad cell is
refused naming the file, the 1-based data row and the column (:mod:`dpflex.io._csv`,
including its bound on the header).

Rules, the same for both forms:

- ``valid_at``: ISO 8601 with a UTC offset (a trailing ``Z`` means UTC), returned in UTC;
- ``building_id``: as in the fleet CSV (letters, digits, ``_``, then ``.`` and ``-``, at
  most 64 characters);
- ``pv_kw``, ``temp_outdoor_c``, ``ghi_w_m2`` within the profile's physical ranges,
  ``temp_indoor_c`` within the telemetry's (:mod:`dpflex.core.physical_ranges`);
- ``hvac_on``: 0 or 1, or absent / empty / null (the state was not reported).

What the readings mean for the session (a step boundary, a reading from the future, an
unknown building, a repeat) is the service's to judge; this module checks each value alone.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from dpflex.core.errors import InputFileError, InvalidParameterError, InvalidTelemetryError
from dpflex.core.physical_ranges import PROFILE_RANGES, TELEMETRY_RANGES, PhysicalRange
from dpflex.io._csv import CsvSource, CsvTable, check_header, iter_records, parse_float, read_table
from dpflex.io.fleet_csv import BUILDING_ID_MAX_CHARS, BUILDING_ID_PATTERN
from dpflex.io.profile_csv import parse_timestamp

METER_COLUMNS: tuple[str, ...] = ("valid_at", "pv_kw", "temp_outdoor_c", "ghi_w_m2")
BUILDING_COLUMNS: tuple[str, ...] = ("valid_at", "building_id", "temp_indoor_c")
BUILDING_OPTIONAL_COLUMNS: tuple[str, ...] = ("hvac_on",)
JSON_KEYS: tuple[str, ...] = ("meter", "buildings")
_DEFAULT_NAME = "uploaded live telemetry CSV"
_JSON_NAME = "request body (JSON)"
_BUILDING_ID = re.compile(BUILDING_ID_PATTERN)
_RANGES: dict[str, PhysicalRange] = {
    "pv_kw": PROFILE_RANGES["pv_kw"],
    "temp_outdoor_c": PROFILE_RANGES["temp_outdoor_c"],
    "ghi_w_m2": PROFILE_RANGES["ghi_w_m2"],
    "temp_indoor_c": TELEMETRY_RANGES["temp_indoor_c"],
}


@dataclass(frozen=True)
class MeterReading:
    """The PV meter's row of the step starting at ``valid_at`` (UTC): the means over the
    step of the fleet's PV [kW], the outdoor air [°C] and the global horizontal
    irradiance [W/m²]; known once the step has ended."""

    valid_at: datetime
    pv_kw: float
    temp_outdoor_c: float
    ghi_w_m2: float


@dataclass(frozen=True)
class BuildingReading:
    """One building's indoor temperature [°C] at the instant ``valid_at`` (UTC), and the
    state its unit was in then (1 ON, 0 OFF, None: not reported)."""

    building_id: str
    valid_at: datetime
    temp_indoor_c: float
    hvac_on: int | None


@dataclass(frozen=True)
class LiveTelemetry:
    """What one request carried, in its order."""

    meter: tuple[MeterReading, ...] = ()
    buildings: tuple[BuildingReading, ...] = ()


# -- one row -----------------------------------------------------------------------------


def _number(cells: Mapping[str, str], column: str, file: str, row: int) -> float:
    value = parse_float(cells[column], file=file, row=row, column=column,
                        error=InvalidTelemetryError)
    allowed = _RANGES[column]
    if not allowed.contains(value):
        raise InvalidTelemetryError(
            file, f"{column} = {cells[column]} is out of range: must be {allowed.words()}",
            row=row, column=column)
    return value


def _instant(cells: Mapping[str, str], file: str, row: int) -> datetime:
    ts = parse_timestamp(cells["valid_at"], file, row, column="valid_at",
                         error=InvalidTelemetryError)
    return ts.astimezone(UTC)


def _meter(cells: Mapping[str, str], file: str, row: int) -> MeterReading:
    return MeterReading(valid_at=_instant(cells, file, row),
                        pv_kw=_number(cells, "pv_kw", file, row),
                        temp_outdoor_c=_number(cells, "temp_outdoor_c", file, row),
                        ghi_w_m2=_number(cells, "ghi_w_m2", file, row))


def _building_id(cell: str, file: str, row: int) -> str:
    if cell == "":
        raise InvalidTelemetryError(file, "building_id is empty", row=row, column="building_id")
    if len(cell) > BUILDING_ID_MAX_CHARS or not _BUILDING_ID.fullmatch(cell):
        shown = cell if len(cell) <= 80 else cell[:77] + "..."
        raise InvalidTelemetryError(
            file, f"building_id {shown!r} is not allowed: use 1 to {BUILDING_ID_MAX_CHARS}"
            " letters, digits, '_', '.' and '-', starting with a letter, digit or '_'",
            row=row, column="building_id")
    return cell


def _hvac_on(cell: str | None, file: str, row: int) -> int | None:
    if cell is None or cell == "":
        return None
    if cell not in ("0", "1"):
        raise InvalidTelemetryError(file, f"hvac_on = {cell} is out of range: must be 0 or 1",
                                    row=row, column="hvac_on")
    return int(cell)


def _building(cells: Mapping[str, str], file: str, row: int) -> BuildingReading:
    return BuildingReading(building_id=_building_id(cells["building_id"], file, row),
                           valid_at=_instant(cells, file, row),
                           temp_indoor_c=_number(cells, "temp_indoor_c", file, row),
                           hvac_on=_hvac_on(cells.get("hvac_on"), file, row))


# -- CSV ---------------------------------------------------------------------------------


def read_live_telemetry_csv(source: CsvSource, *, file_name: str | None = None
                            ) -> LiveTelemetry:
    """Read a meter file or a building file (told apart by its header).

    Parameters
    ----------
    source : path of the file, or its content as bytes (an upload)
    file_name : name used in error messages; default: the basename of the path, or
        ``"uploaded live telemetry CSV"`` for bytes

    Returns
    -------
    LiveTelemetry : the meter's rows or the buildings', in file order

    Raises
    ------
    InvalidTelemetryError
        The first problem, naming the file, the 1-based data row and the column.
    """
    table = read_table(source, file_name=file_name, default_name=_DEFAULT_NAME,
                       error=InvalidTelemetryError)
    is_building = "building_id" in table.header
    required = BUILDING_COLUMNS if is_building else METER_COLUMNS
    optional = BUILDING_OPTIONAL_COLUMNS if is_building else ()
    try:
        position = check_header(table, required=required, optional=optional,
                                error=InvalidTelemetryError)
    except InvalidTelemetryError as err:
        if err.row == 0 and err.detail.startswith("missing column"):
            raise InvalidTelemetryError(
                table.file, f"{err.detail}; a meter file has the columns"
                f" {','.join(METER_COLUMNS)}, a building file"
                f" {','.join((*BUILDING_COLUMNS, *BUILDING_OPTIONAL_COLUMNS))}",
                row=0, column=err.column) from None
        raise
    if not table.rows:
        raise InvalidTelemetryError(table.file, "the file has a header but no data rows")
    rows = iter_records(table, position, InvalidTelemetryError)
    if is_building:
        return LiveTelemetry(buildings=tuple(_building(c, table.file, r) for r, c in rows))
    return LiveTelemetry(meter=tuple(_meter(c, table.file, r) for r, c in rows))


# -- JSON --------------------------------------------------------------------------------

_NUMBER_FIELDS = frozenset({"pv_kw", "temp_outdoor_c", "ghi_w_m2", "temp_indoor_c"})
_TEXT_FIELDS = frozenset({"valid_at", "building_id"})


def _json_cell(key: str, index: int, name: str, value: Any) -> str:
    """The text of one JSON value, as a CSV cell would hold it; a value of the wrong JSON
    type is refused naming its field."""
    where = f"{key}[{index}].{name}"
    if name == "hvac_on":
        if value is None:
            return ""
        if isinstance(value, bool) or value not in (0, 1):
            raise InvalidParameterError(where, f"must be 0 or 1 (or null), got {value!r}")
        return str(int(value))
    if value is None:
        raise InvalidParameterError(where, "is required")
    if name in _NUMBER_FIELDS:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidParameterError(where, f"must be a number, got {value!r}")
        return repr(float(value))
    if not isinstance(value, str):
        raise InvalidParameterError(where, f"must be a string, got {value!r}")
    return value.strip()


def _json_rows(doc: Mapping[str, Any], key: str, columns: Sequence[str],
               optional: Sequence[str]) -> CsvTable:
    items = doc.get(key, [])
    if not isinstance(items, list):
        raise InvalidParameterError(key, "must be a list of objects, one per reading")
    known = (*columns, *optional)
    rows: list[tuple[int, tuple[str, ...]]] = []
    for index, item in enumerate(items):
        if not isinstance(item, dict):
            raise InvalidParameterError(f"{key}[{index}]", "must be an object")
        for name in item:
            if name not in known:
                raise InvalidParameterError(
                    f"{key}[{index}].{name}",
                    f"unknown field; a {key} item has {', '.join(known)}")
        for name in columns:
            if name not in item:
                raise InvalidParameterError(f"{key}[{index}].{name}", "is required")
        rows.append((index + 1, tuple(_json_cell(key, index, n, item.get(n)) for n in known)))
    return CsvTable(f"{_JSON_NAME} '{key}'", tuple(known), tuple(rows))


def read_live_telemetry_json(doc: Any) -> LiveTelemetry:
    """Read a parsed JSON body ``{"meter": [...], "buildings": [...]}``.

    Raises
    ------
    InvalidParameterError
        The first problem, naming its field (``buildings[2].hvac_on``).
    """
    if not isinstance(doc, dict):
        raise InvalidParameterError(
            "body", "must be an object {\"meter\": [...], \"buildings\": [...]}")
    for name in doc:
        if name not in JSON_KEYS:
            raise InvalidParameterError(str(name), "unknown field; the body has 'meter' and"
                                        " 'buildings'")
    meter = _json_rows(doc, "meter", METER_COLUMNS, ())
    buildings = _json_rows(doc, "buildings", BUILDING_COLUMNS, BUILDING_OPTIONAL_COLUMNS)
    try:
        return LiveTelemetry(
            meter=tuple(_meter(dict(zip(meter.header, c, strict=True)), meter.file, r)
                        for r, c in meter.rows),
            buildings=tuple(_building(dict(zip(buildings.header, c, strict=True)),
                                      buildings.file, r) for r, c in buildings.rows))
    except InputFileError as err:
        key = "meter" if err.file == meter.file else "buildings"
        raise InvalidParameterError(f"{key}[{(err.row or 1) - 1}].{err.column}",
                                    err.detail) from None
