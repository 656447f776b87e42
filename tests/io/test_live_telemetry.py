"""A live session's telemetry read from JSON and CSV (docs/live.md, Telemetry in): what is
accepted, and every refusal named by its field (JSON) or its file, row and column (CSV)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import pytest

from dpflex.core.errors import InvalidParameterError, InvalidTelemetryError
from dpflex.io._csv import MAX_HEADER_COLUMNS
from dpflex.io.live_telemetry import (
    BuildingReading,
    MeterReading,
    read_live_telemetry_csv,
    read_live_telemetry_json,
)

NOON = datetime(2024, 7, 1, 12, 0, tzinfo=UTC)
METER = {"valid_at": "2024-07-01T12:00:00Z", "pv_kw": 812.4, "temp_outdoor_c": 31.2,
         "ghi_w_m2": 880}
BUILDING = {"building_id": "b001", "valid_at": "2024-07-01T14:10:00+02:00",
            "temp_indoor_c": 23.1, "hvac_on": 1}


def _csv_error(text: str) -> InvalidTelemetryError:
    with pytest.raises(InvalidTelemetryError) as exc:
        read_live_telemetry_csv(text.encode(), file_name="t.csv")
    assert exc.value.file == "t.csv"
    return exc.value


def _json_error(doc: Any) -> InvalidParameterError:
    with pytest.raises(InvalidParameterError) as exc:
        read_live_telemetry_json(doc)
    return exc.value


def test_json_reads_both_lists_in_utc():
    got = read_live_telemetry_json({"meter": [METER], "buildings": [BUILDING]})
    assert got.meter == (MeterReading(NOON, 812.4, 31.2, 880.0),)
    assert got.buildings == (BuildingReading("b001", datetime(2024, 7, 1, 12, 10, tzinfo=UTC),
                                             23.1, 1),)
    assert got.buildings[0].valid_at.utcoffset().total_seconds() == 0


def test_json_lists_are_optional_and_hvac_on_may_be_left_out_or_null():
    assert read_live_telemetry_json({}).meter == ()
    no_state = {k: v for k, v in BUILDING.items() if k != "hvac_on"}
    got = read_live_telemetry_json({"buildings": [no_state, {**BUILDING, "hvac_on": None}]})
    assert [b.hvac_on for b in got.buildings] == [None, None]
    assert read_live_telemetry_json({"buildings": [{**BUILDING, "hvac_on": 0}]}
                                    ).buildings[0].hvac_on == 0


@pytest.mark.parametrize(("doc", "field", "words"), [
    ({"meter": [METER, {**METER, "pv_kw": "812"}]}, "meter[1].pv_kw", "must be a number"),
    ({"meter": [{**METER, "ghi_w_m2": 2500}]}, "meter[0].ghi_w_m2", "out of range"),
    ({"meter": [{**METER, "valid_at": "2024-07-01T12:00:00"}]}, "meter[0].valid_at",
     "no UTC offset"),
    ({"meter": [{k: v for k, v in METER.items() if k != "temp_outdoor_c"}]},
     "meter[0].temp_outdoor_c", "is required"),
    ({"buildings": [{**BUILDING, "hvac_on": 2}]}, "buildings[0].hvac_on", "0 or 1"),
    ({"buildings": [{**BUILDING, "hvac_on": True}]}, "buildings[0].hvac_on", "0 or 1"),
    ({"buildings": [BUILDING, {**BUILDING, "temp_indoor_c": 95}]},
     "buildings[1].temp_indoor_c", "out of range"),
    ({"buildings": [{**BUILDING, "building_id": "b 1"}]}, "buildings[0].building_id",
     "not allowed"),
    ({"buildings": [{**BUILDING, "valid_at": "yesterday"}]}, "buildings[0].valid_at",
     "not an ISO 8601"),
    ({"buildings": [{**BUILDING, "hvac": 1}]}, "buildings[0].hvac", "unknown field"),
    ({"buildings": [3]}, "buildings[0]", "must be an object"),
    ({"buildings": {"b001": BUILDING}}, "buildings", "must be a list"),
    ({"readings": []}, "readings", "unknown field"),
    ([METER], "body", "must be an object"),
])
def test_json_refusals_name_the_field(doc, field, words):
    err = _json_error(doc)
    assert err.parameter == field
    assert words in err.detail


def test_a_meter_csv():
    got = read_live_telemetry_csv(
        b"pv_kw,valid_at,temp_outdoor_c,ghi_w_m2\n812.4,2024-07-01T07:00:00-05:00,31.2,880\n")
    assert got.buildings == ()
    assert got.meter == (MeterReading(NOON, 812.4, 31.2, 880.0),)


def test_a_building_csv_with_and_without_the_state():
    text = ("valid_at,building_id,temp_indoor_c,hvac_on\n"
            "2024-07-01T12:00:00Z,b1,23.0,1\n2024-07-01T12:00:00Z,b2,24.5,\n")
    got = read_live_telemetry_csv(text.encode())
    assert got.meter == ()
    assert got.buildings == (BuildingReading("b1", NOON, 23.0, 1),
                             BuildingReading("b2", NOON, 24.5, None))
    plain = read_live_telemetry_csv(b"valid_at,building_id,temp_indoor_c\n"
                                    b"2024-07-01T12:00:00Z,b1,23.0\n")
    assert plain.buildings[0].hvac_on is None


@pytest.mark.parametrize(("text", "row", "column", "words"), [
    ("valid_at,pv_kw,temp_outdoor_c,ghi_w_m2\n2024-07-01T12:00:00Z,1,20,100\n"
     "2024-07-01T12:10:00Z,1,20,-5\n", 2, "ghi_w_m2", "out of range"),
    ("valid_at,pv_kw,temp_outdoor_c,ghi_w_m2\n2024-07-01T12:00:00,1,20,100\n", 1, "valid_at",
     "no UTC offset"),
    ("valid_at,pv_kw,temp_outdoor_c,ghi_w_m2\n2024-07-01T12:00:00Z,1;5,20,100\n", 1, "pv_kw",
     "not a number"),
    ("valid_at,building_id,temp_indoor_c,hvac_on\n2024-07-01T12:00:00Z,b1,23,0.5\n", 1,
     "hvac_on", "0 or 1"),
    ("valid_at,building_id,temp_indoor_c\n2024-07-01T12:00:00Z,b1,23\n"
     "2024-07-01T12:00:00Z,,23\n", 2, "building_id", "empty"),
    ("valid_at,building_id,temp_indoor_c\n2024-07-01T12:00:00Z,b1,-300\n", 1,
     "temp_indoor_c", "out of range"),
    ("valid_at,building_id,temp_indoor_c,hvac_on,cop\n", 0, "cop", "unknown column"),
    ("valid_at,pv_kw,temp_outdoor_c\n", 0, "ghi_w_m2", "a meter file has the columns"),
])
def test_csv_refusals_name_row_and_column(text, row, column, words):
    err = _csv_error(text)
    assert (err.row, err.column) == (row, column)
    assert words in err.detail


def test_a_csv_without_rows_and_a_header_beyond_the_bound_are_refused():
    assert "no data rows" in _csv_error("valid_at,building_id,temp_indoor_c\n").detail
    wide = ",".join(["valid_at", "building_id", "temp_indoor_c"]
                    + [f"x{i}" for i in range(MAX_HEADER_COLUMNS)])
    err = _csv_error(wide + "\n")
    assert err.row == 0 and f"more than the {MAX_HEADER_COLUMNS} read" in err.detail
