"""Uploaded forecast CSV: read exactly, refused naming file, row and column."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from dpflex.core.errors import InvalidForecastError
from dpflex.core.profile import Profile
from dpflex.io.forecast_csv import forecast_to_csv, read_forecast_csv

HEADER = "issued_at,timestamp,pv_kw,temp_outdoor_c,ghi_w_m2"
GOOD = [
    "2016-07-01T00:00:00-05:00,2016-07-01T00:00:00-05:00,0.0,24.5,0",
    "2016-07-01T00:00:00-05:00,2016-07-01T00:30:00-05:00,1.5,24.0,",
    "2016-07-01T00:30:00-05:00,2016-07-01T01:00:00-05:00,2.5,,12",
]


def _profile(steps: int = 4) -> Profile:
    start = datetime(2016, 7, 1, 5, tzinfo=UTC)  # 00:00 at UTC-05:00
    stamps = tuple(start + timedelta(minutes=30 * k) for k in range(steps))
    z = np.zeros(steps)
    return Profile(stamps, z, z + 25.0, z, 0.5)


def test_it_reads_every_row_with_blank_optional_cells_as_not_forecast(write_csv):
    fc = read_forecast_csv(write_csv("\n".join([HEADER, *GOOD]) + "\n"), profile=_profile())
    t0 = datetime(2016, 7, 1, 5, tzinfo=UTC).timestamp()
    np.testing.assert_array_equal(fc.issued_at_s, [t0, t0, t0 + 1800])
    np.testing.assert_array_equal(fc.target_s, [t0, t0 + 1800, t0 + 3600])
    np.testing.assert_array_equal(fc.pv_kw, [0.0, 1.5, 2.5])
    np.testing.assert_array_equal(fc.temp_outdoor_c, [24.5, 24.0, np.nan])
    np.testing.assert_array_equal(fc.ghi_w_m2, [0.0, np.nan, 12.0])
    again = read_forecast_csv(forecast_to_csv(fc, utc_offset_of=_profile().timestamp[0])
                              .encode(), profile=_profile())
    for name in ("issued_at_s", "target_s", "pv_kw", "temp_outdoor_c", "ghi_w_m2"):
        np.testing.assert_array_equal(getattr(again, name), getattr(fc, name))


def test_only_pv_kw_is_required_besides_the_two_times(write_csv):
    text = "issued_at,timestamp,pv_kw\n2016-07-01T05:00:00Z,2016-07-01T05:30:00Z,3\n"
    fc = read_forecast_csv(write_csv(text), profile=_profile())
    assert fc.rows == 1 and np.isnan(fc.temp_outdoor_c[0]) and np.isnan(fc.ghi_w_m2[0])


def _with(row: int, column: str, value: str) -> str:
    cols = HEADER.split(",")
    lines = [line.split(",") for line in GOOD]
    lines[row - 1][cols.index(column)] = value
    return "\n".join([HEADER, *(",".join(c) for c in lines)]) + "\n"


@pytest.mark.parametrize(
    ("text", "row", "column", "words"),
    [
        (_with(2, "pv_kw", "-1"), 2, "pv_kw", "negative"),
        (_with(3, "pv_kw", ""), 3, "pv_kw", "empty"),
        (_with(1, "ghi_w_m2", "-3"), 1, "ghi_w_m2", "negative"),
        (_with(2, "temp_outdoor_c", "warm"), 2, "temp_outdoor_c", "not a number"),
        (_with(1, "issued_at", "2016-07-01 00:00"), 1, "issued_at", "UTC offset"),
        (_with(3, "timestamp", "2016-07-01T00:00:00-05:00"), 3, "timestamp", "before issued_at"),
        (_with(2, "timestamp", "2016-07-01T00:10:00-05:00"), 2, "timestamp",
         "not a step of the profile"),
        (_with(3, "timestamp", "2016-07-03T00:00:00-05:00"), 3, "timestamp",
         "not a step of the profile"),
        (_with(2, "timestamp", "2016-07-01T00:00:00-05:00"), 2, "timestamp", "given twice"),
        (HEADER.replace("pv_kw", "pv_w") + "\n" + GOOD[0] + "\n", 0, "pv_kw", "missing"),
        (HEADER + ",cloud_cover\n" + GOOD[0] + ",3\n", 0, "cloud_cover", "unknown"),
        (HEADER + "\n", None, None, "no data rows"),
    ],
)
def test_a_bad_file_names_its_row_and_column(write_csv, text, row, column, words):
    with pytest.raises(InvalidForecastError) as exc:
        read_forecast_csv(write_csv(text, name="vendor.csv"), profile=_profile())
    err = exc.value
    assert (err.file, err.row, err.column) == ("vendor.csv", row, column)
    assert words in err.detail


@pytest.mark.parametrize(
    ("data", "words"),
    [
        ("\n".join([HEADER, GOOD[0]]).encode("utf-16"), "UTF-16"),
        (b"", "empty"),
        ("\n".join([HEADER, GOOD[0], "", GOOD[1]]).encode(), "empty row between data rows"),
    ],
)
def test_unreadable_uploads_are_refused_naming_the_file_given_or_a_default(data, words):
    with pytest.raises(InvalidForecastError) as exc:
        read_forecast_csv(data, profile=_profile(), file_name="vendor.csv")
    assert exc.value.file == "vendor.csv" and words in exc.value.detail
    with pytest.raises(InvalidForecastError) as exc:
        read_forecast_csv(data, profile=_profile())
    assert exc.value.file == "uploaded forecast CSV"


def test_without_a_profile_any_step_start_is_accepted(write_csv):
    text = "issued_at,timestamp,pv_kw\n2016-07-01T05:00:00Z,2016-07-01T05:10:00Z,3\n"
    fc = read_forecast_csv(write_csv(text))
    t0 = datetime(2016, 7, 1, 5, tzinfo=UTC).timestamp()
    np.testing.assert_array_equal(fc.target_s, [t0 + 600])


@pytest.mark.parametrize(
    ("text", "row", "column", "words"),
    [
        (_with(2, "timestamp", "yesterday"), 2, "timestamp", "ISO 8601"),
        (_with(2, "pv_kw", "-1"), 2, "pv_kw", "must be >= 0 kW"),
        (_with(1, "ghi_w_m2", "-3"), 1, "ghi_w_m2", "must be >= 0 W/m²"),
        (HEADER + "\n" + GOOD[0] + ",extra\n", 1, None, "cells"),
        ("\n".join([HEADER, GOOD[0], GOOD[1], GOOD[1]]) + "\n", 3, "timestamp", "rows 2 and 3"),
    ],
)
def test_bad_targets_rows_and_duplicates_name_their_rows(write_csv, text, row, column, words):
    with pytest.raises(InvalidForecastError) as exc:
        read_forecast_csv(write_csv(text, name="vendor.csv"), profile=_profile())
    err = exc.value
    assert (err.file, err.row, err.column) == ("vendor.csv", row, column), err.detail
    assert words in err.detail
