"""Fleet CSV: one row per building, columns ``FLEET_COLUMNS`` (docs/formats.md, Fleet CSV).

The reader checks the file row by row and raises the first problem it finds as an
``InvalidFleetError`` naming the file, the 1-based data row (row N is line N + 1) and the
column. Columns may come in any order; whitespace around cells and names is ignored.

Value rules (besides "a finite decimal number"): every numeric column within its
physical range, :data:`dpflex.core.physical_ranges.FLEET_RANGES`:

- ``thermal_resistance_c_per_kw`` in (0, 100] °C/kW, ``thermal_capacitance_kwh_per_c`` in
  (0, 10000] kWh/°C, ``hvac_power_kw`` in (0, 10000] kW, ``cop`` in (0, 15]
- ``solar_aperture_m2`` in [0, 10000] m²
- ``internal_gain_kw`` in [0, 10000] kW (the model has cooling-only units; a negative
  internal gain, i.e. a constant heat sink, is not supported)
- ``temp_min_c``, ``temp_max_c``, ``temp_setpoint_c`` in [0, 50] °C; ``temp_min_c`` <
  ``temp_max_c``; ``temp_min_c`` <= ``temp_setpoint_c`` <= ``temp_max_c``
- ``temp_initial_c`` in [-60, 80] °C (a building may start outside its comfort band)
- optional columns (:data:`dpflex.core.fleet.FLEET_OPTIONAL_COLUMNS`; a missing column or
  an empty cell means "not given"): ``min_on_minutes`` and ``min_off_minutes`` in
  [0, 240] min (not given: the organisation's default); ``hvac_on_initial`` 0 or 1 (the
  state the unit starts the run in; not given: OFF); ``spell_initial_minutes`` in
  [0, 1000000] min (how long the unit has been in that state; not given: long enough that
  nothing is locked), only with ``hvac_on_initial``
- ``building_id``: unique (compared exactly, after stripping whitespace), 1 to
  ``BUILDING_ID_MAX_CHARS`` characters matching ``BUILDING_ID_PATTERN``: letters, digits
  (any script) and ``_``, then also ``.`` and ``-``. So an id can never start a
  spreadsheet formula (``=``, ``+``, ``-``, ``@``) in an exported CSV, nor hold markup
  (``<``, ``>``, ``&``, quotes) or whitespace.
"""

from __future__ import annotations

import re

import numpy as np

from dpflex.core.errors import InvalidFleetError
from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS, Fleet
from dpflex.core.physical_ranges import FLEET_OPTIONAL_RANGES, FLEET_RANGES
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

_DEFAULT_NAME = "uploaded fleet CSV"

BUILDING_ID_MAX_CHARS = 64
BUILDING_ID_PATTERN = r"\w[\w.-]*"
"""What a ``building_id`` may be (Python ``re``, Unicode ``\\w``: letters, digits, ``_``)."""
_BUILDING_ID = re.compile(BUILDING_ID_PATTERN)

_NOTES = {"internal_gain_kw": " (negative internal gains are not supported)"}


def read_fleet_csv(source: CsvSource | CsvTable, *, file_name: str | None = None) -> Fleet:
    """Read and validate a fleet CSV file.

    Parameters
    ----------
    source : path of the file (``str`` or path-like), or its content as bytes (an upload)
    file_name : name used in error messages; default: the basename of the path, or
        ``"uploaded fleet CSV"`` for bytes

    Returns
    -------
    Fleet : the buildings, in file order

    Raises
    ------
    InvalidFleetError
        The first problem found: unreadable, empty, binary or non-UTF-8 file; missing,
        unknown, unnamed or duplicated columns (row 0); a row with the wrong number of
        cells; an empty, non-numeric or non-finite cell; a value out of range (see the
        module docstring); an empty or duplicated ``building_id``; no data rows.
    """
    table = read_table(
        source, file_name=file_name, default_name=_DEFAULT_NAME, error=InvalidFleetError
    )
    name = table.file
    position = check_header(table, required=FLEET_COLUMNS, optional=FLEET_OPTIONAL_COLUMNS,
                            error=InvalidFleetError)
    if not table.rows:
        raise InvalidFleetError(name, "the file has a header but no data rows (no buildings)")

    ids: list[str] = []
    first_row_of: dict[str, int] = {}
    values: dict[str, list[float]] = {
        col: [] for col in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS
    }
    for row, record in iter_records(table, position, InvalidFleetError):
        parsed: dict[str, float] = dict.fromkeys(FLEET_OPTIONAL_COLUMNS, float("nan"))
        for col, cell in record.items():
            if col == "building_id":
                _check_id(cell, name, row, first_row_of)
                continue
            if col in FLEET_OPTIONAL_RANGES and cell == "":
                continue  # not given
            value = parse_float(cell, file=name, row=row, column=col, error=InvalidFleetError)
            allowed = FLEET_RANGES.get(col) or FLEET_OPTIONAL_RANGES[col]
            if not allowed.contains(value):
                raise InvalidFleetError(
                    name,
                    f"{col} = {cell} is out of range: must be {allowed.words()}"
                    f"{_NOTES.get(col, '')}",
                    row=row,
                    column=col,
                )
            parsed[col] = value
        _check_band(parsed, name, row)
        _check_initial_spell(parsed, name, row)
        ids.append(record["building_id"])
        first_row_of[record["building_id"]] = row
        for col in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS:
            values[col].append(parsed[col])

    return Fleet(
        tuple(ids),
        *(np.array(values[col], dtype=np.float64)
          for col in FLEET_NUMERIC_COLUMNS + FLEET_OPTIONAL_COLUMNS),
    )


def _check_initial_spell(parsed: dict[str, float], name: str, row: int) -> None:
    """``hvac_on_initial`` is 0 or 1; ``spell_initial_minutes`` needs it (the spell is in
    that state)."""
    state = parsed["hvac_on_initial"]
    if not np.isnan(state) and state not in (0.0, 1.0):
        raise InvalidFleetError(name, f"hvac_on_initial = {state:g} must be 0 (OFF) or 1 (ON)",
                                row=row, column="hvac_on_initial")
    if np.isnan(state) and not np.isnan(parsed["spell_initial_minutes"]):
        raise InvalidFleetError(
            name, "spell_initial_minutes is given but hvac_on_initial is not: say which "
            "state (0 OFF, 1 ON) the unit has been in for that long",
            row=row, column="spell_initial_minutes")


def _check_id(cell: str, name: str, row: int, first_row_of: dict[str, int]) -> None:
    if cell == "":
        raise InvalidFleetError(name, "building_id is empty", row=row, column="building_id")
    if len(cell) > BUILDING_ID_MAX_CHARS or not _BUILDING_ID.fullmatch(cell):
        shown = cell if len(cell) <= 80 else cell[:77] + "..."
        raise InvalidFleetError(
            name,
            f"building_id {shown!r} is not allowed: use 1 to {BUILDING_ID_MAX_CHARS} letters,"
            " digits, '_', '.' and '-', starting with a letter, digit or '_'",
            row=row,
            column="building_id",
        )
    if cell in first_row_of:
        raise InvalidFleetError(
            name,
            f"building_id '{cell}' is used twice: rows {first_row_of[cell]} and {row}",
            row=row,
            column="building_id",
        )


def _check_band(parsed: dict[str, float], name: str, row: int) -> None:
    t_min, t_max = parsed["temp_min_c"], parsed["temp_max_c"]
    if not t_min < t_max:
        raise InvalidFleetError(
            name,
            f"temp_min_c ({t_min} °C) must be below temp_max_c ({t_max} °C)",
            row=row,
            column="temp_min_c",
        )
    setpoint = parsed["temp_setpoint_c"]
    if not t_min <= setpoint <= t_max:
        raise InvalidFleetError(
            name,
            f"temp_setpoint_c ({setpoint} °C) is outside the comfort band"
            f" [temp_min_c, temp_max_c] = [{t_min}, {t_max}] °C",
            row=row,
            column="temp_setpoint_c",
        )


def fleet_to_csv(fleet: Fleet) -> str:
    """Write a fleet as CSV text that ``read_fleet_csv`` reads back exactly.

    Parameters
    ----------
    fleet : the buildings

    Returns
    -------
    str : CSV text, header ``FLEET_COLUMNS`` then the optional columns some building
        gives (empty cells where others do not), one row per building, ``'\\n'`` line ends;
        numbers in Python's shortest round-trip form (``repr``), so reading the text back
        gives bit-identical values

    Raises
    ------
    ValueError
        A ``building_id`` that would not read back unchanged (empty, surrounded by
        whitespace, or containing a line break).
    """
    for bid in fleet.building_id:
        if bid == "" or bid != bid.strip() or "\n" in bid or "\r" in bid:
            raise ValueError(f"building_id {bid!r} cannot be written to CSV unchanged")
    # an optional column is written only when some building gives it; nan: an empty cell
    optional = tuple(c for c in FLEET_OPTIONAL_COLUMNS if not np.isnan(getattr(fleet, c)).all())
    columns = [getattr(fleet, col) for col in FLEET_NUMERIC_COLUMNS + optional]
    rows = [
        [bid, *("" if np.isnan(col[j]) else format_float(col[j]) for col in columns)]
        for j, bid in enumerate(fleet.building_id)
    ]
    return write_csv((*FLEET_COLUMNS, *optional), rows)
