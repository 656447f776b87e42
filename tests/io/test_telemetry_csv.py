"""The telemetry CSV reader: what it accepts, and every refusal named by file, row and
column (or building)."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.core.errors import InvalidTelemetryError
from dpflex.core.fit.telemetry import BuildingTelemetry
from dpflex.io.telemetry_csv import MAX_COLUMNS, read_telemetry_csv, telemetry_to_csv

HEADER = "timestamp,building_id,temp_indoor_c,hvac_on"


def _rows(bid: str = "b1", hours: float = 25, step_min: int = 5, start_h: int = 0,
          temp: str = "23.0", extra: str = "") -> list[str]:
    out = []
    for k in range(int(hours * 60 / step_min) + 1):
        minutes = start_h * 60 + k * step_min
        day, rest = divmod(minutes, 1440)
        stamp = f"2016-07-{1 + day:02d}T{rest // 60:02d}:{rest % 60:02d}:00-05:00"
        out.append(f"{stamp},{bid},{temp},{k % 2}{extra}")
    return out


def _csv(header: str, rows: list[str]) -> bytes:
    return ("\n".join([header, *rows]) + "\n").encode()


def _error(data: bytes) -> InvalidTelemetryError:
    with pytest.raises(InvalidTelemetryError) as exc:
        read_telemetry_csv(data, file_name="t.csv")
    assert exc.value.file == "t.csv"
    return exc.value


def test_interleaved_buildings_are_read_in_order_of_first_appearance():
    a, b = _rows("a"), _rows("b")
    rows = [r for pair in zip(b, a, strict=True) for r in pair]
    tel = read_telemetry_csv(_csv(HEADER, rows))
    assert [t.building_id for t in tel] == ["b", "a"]
    assert tel[0].samples == len(b)
    assert tel[0].nominal_step_h == pytest.approx(5 / 60)
    assert tel[0].time_s[0] == pytest.approx(1467349200.0)  # 2016-07-01T05:00Z
    assert list(tel[1].hvac_fraction[:3]) == [0, 1, 0]
    assert tel[0].hvac_power_kw is None and tel[0].temp_setpoint_c is None


def test_the_writer_round_trips_with_the_optional_columns():
    t = np.arange(0, 90000, 300.0) + 1.4e9
    b = BuildingTelemetry("x-1", t, 23 + np.sin(t / 5000), np.linspace(0, 1, len(t)),
                          hvac_power_kw=5.6, cop=2.5, temp_setpoint_c=np.full(len(t), 23.0))
    (back,) = read_telemetry_csv(telemetry_to_csv([b]).encode())
    assert back.building_id == "x-1" and back.hvac_power_kw == 5.6 and back.cop == 2.5
    np.testing.assert_array_equal(back.time_s, b.time_s)
    np.testing.assert_array_equal(back.temp_indoor_c, b.temp_indoor_c)
    np.testing.assert_array_equal(back.hvac_fraction, b.hvac_fraction)


def test_an_unknown_column_is_named_with_a_suggestion():
    err = _error(_csv(HEADER + ",temp_setpiont_c", _rows(extra=",23")))
    assert err.row == 0 and err.column == "temp_setpiont_c"
    assert "did you mean 'temp_setpoint_c'" in err.detail


def test_a_huge_header_is_refused_before_any_name_matching():
    header = HEADER + "".join(f",x{i}" for i in range(MAX_COLUMNS))
    err = _error(_csv(header, []))
    assert err.row == 0 and f"limit {MAX_COLUMNS}" in err.detail
    assert "did you mean" not in err.detail


def test_both_or_neither_hvac_column():
    err = _error(_csv(HEADER + ",hvac_runtime_fraction", _rows(extra=",0.5")))
    assert "either hvac_on or hvac_runtime_fraction" in err.detail
    err = _error(_csv("timestamp,building_id,temp_indoor_c", ["2016-07-01T00:00:00Z,b,23"]))
    assert err.column == "hvac_on" and "'hvac_runtime_fraction'" in err.detail


def test_timestamps_going_back_within_a_building_name_the_building_and_both_rows():
    rows = _rows("a")
    rows[10], rows[11] = rows[11], rows[10]
    err = _error(_csv(HEADER, rows))
    assert (err.row, err.column) == (12, "timestamp")
    assert "building 'a'" in err.detail and "(row 11)" in err.detail


def test_a_temperature_outside_the_physical_range_is_named():
    rows = _rows("a")
    rows[4] = rows[4].replace(",23.0,", ",296.15,")  # kelvin
    err = _error(_csv(HEADER, rows))
    assert (err.row, err.column) == (5, "temp_indoor_c")
    assert "out of range" in err.detail and "<= 80" in err.detail


def test_hvac_on_must_be_zero_or_one():
    rows = _rows("a")
    rows[2] = rows[2][:-1] + "0.5"
    err = _error(_csv(HEADER, rows))
    assert (err.row, err.column) == (3, "hvac_on") and "0 or 1" in err.detail


def test_a_runtime_fraction_above_one_is_refused():
    rows = [r[:-1] + "1.2" for r in _rows("a")]
    header = HEADER.replace("hvac_on", "hvac_runtime_fraction")
    err = _error(_csv(header, rows))
    assert (err.row, err.column) == (1, "hvac_runtime_fraction")


def test_a_building_with_under_a_day_is_named():
    rows = _rows("long") + _rows("short", hours=20)
    err = _error(_csv(HEADER, rows))
    assert err.column == "building_id" and err.row == len(_rows("long")) + 1
    assert "building 'short'" in err.detail and "at least 24 h" in err.detail


def test_a_nameplate_value_that_changes_within_a_building_is_refused():
    rows = _rows("a", extra=",5.6")
    rows[7] = rows[7][:-3] + "6.0"
    err = _error(_csv(HEADER + ",hvac_power_kw", rows))
    assert (err.row, err.column) == (8, "hvac_power_kw") and "(row 1)" in err.detail


def test_hourly_spacing_is_fine_and_two_hourly_is_not():
    assert read_telemetry_csv(_csv(HEADER, _rows("a", hours=30, step_min=60)))
    err = _error(_csv(HEADER, _rows("a", hours=30, step_min=120)))
    assert err.column == "timestamp" and "2 h" in err.detail


def test_gaps_are_allowed():
    rows = _rows("a", hours=30)
    del rows[20:40]
    (t,) = read_telemetry_csv(_csv(HEADER, rows))
    assert t.samples == len(rows)


def test_a_bad_building_id_and_a_timestamp_without_offset():
    rows = _rows("a")
    rows[0] = rows[0].replace(",a,", ",=cmd,")
    err = _error(_csv(HEADER, rows))
    assert (err.row, err.column) == (1, "building_id")
    rows = _rows("a")
    rows[0] = rows[0].replace("-05:00", "")
    err = _error(_csv(HEADER, rows))
    assert (err.row, err.column) == (1, "timestamp") and "UTC offset" in err.detail
