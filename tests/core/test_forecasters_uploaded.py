"""The uploaded forecaster (docs/forecasts.md): the latest issue at or before now, the rows
it uses and ignores, its fallback to persistence."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import PastData, UploadedForecast
from dpflex.core.forecast.uploaded import UploadedForecaster, latest_issued
from forecast_support import calendar


def test_uploaded_forecasts_take_the_latest_issue_at_or_before_now():
    # rows sorted by issue time: (issued, target step, value)
    issued = np.array([0.0, 0.0, 10.0, 20.0])
    target = np.array([1, 2, 2, 2])
    values = np.array([5.0, 6.0, 7.0, 8.0])
    # at t = 10: target 1 issued at 0, target 2 issued at 10; target 3 has none
    assert_allclose(latest_issued(issued, target, values, 10.0, 1, 3), [5.0, 7.0, np.nan])
    assert_allclose(latest_issued(issued, target, values, 25.0, 2, 1), [8.0])


def test_the_uploaded_forecaster_falls_back_to_persistence_where_nothing_was_issued():
    cal = calendar(4)
    t = cal.t_s
    fc = UploadedForecast(np.array([t[0], t[2]]), np.array([t[1], t[3]]),
                          np.array([4.0, 9.0]), np.array([30.0, np.nan]),
                          np.array([np.nan, np.nan]))
    f = UploadedForecaster(fc)
    f.start(cal)
    past = PastData(np.array([1.0]), np.array([20.0]), np.array([100.0]), 23.0)
    block = f.forecast(past, 3)  # at t_1: targets 1, 2, 3; the row for 3 is issued at t_2
    assert_allclose(block.pv_kw, [4.0, 1.0, 1.0])
    assert_allclose(block.temp_outdoor_c, [30.0, 20.0, 20.0])
    assert_allclose(block.ghi_w_m2, [100.0, 100.0, 100.0])


def test_uploaded_rows_outside_the_horizon_or_between_steps_are_not_used():
    # a row for target 4 is outside targets 1..3; it is never read
    assert_allclose(latest_issued(np.array([0.0, 0.0]), np.array([1, 4]), np.array([5.0, 6.0]),
                                  0.0, 1, 3), [5.0, np.nan, np.nan])
    cal = calendar(4)
    t = cal.t_s
    # issued at t_0: one row for a time between t_1 and t_2 (not a step), one for t_2
    fc = UploadedForecast(np.array([t[0], t[0]]), np.array([t[1] + 60.0, t[2]]),
                          np.array([7.0, 0.0]), np.array([np.nan, np.nan]),
                          np.array([np.nan, 0.0]))
    f = UploadedForecaster(fc)
    f.start(cal)
    # at t_1 (night): measured pv 0.25 kW, ghi 0.5 W/m² before
    block = f.forecast(PastData(np.array([0.25]), np.array([15.0]), np.array([0.5]), 23.0), 2)
    assert_allclose(block.pv_kw, [0.25, 0.0])  # target 1: no step row -> persistence
    assert_allclose(block.ghi_w_m2, [0.5, 0.0])
    assert_allclose(block.temp_outdoor_c, [15.0, 15.0])
    # fallbacks counted per value: pv 1, temperature 2, ghi 1
    assert f.describe()["fallback_values"] == 4


def test_the_uploaded_forecaster_before_any_measurement_falls_back_to_zero_pv():
    cal = calendar(3)
    fc = UploadedForecast(np.array([cal.t_s[0]]), np.array([cal.t_s[1]]), np.array([0.5]),
                          np.array([20.0]), np.array([0.75]))
    f = UploadedForecaster(fc)
    f.start(cal)
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 23.0), 2)  # at t_0: nothing measured
    assert_allclose(block.pv_kw, [0.0, 0.5])
    assert_allclose(block.ghi_w_m2, [0.0, 0.75])
    assert_allclose(block.temp_outdoor_c, [23.0, 20.0])


def test_the_uploaded_forecaster_describes_itself_as_no_oracle_with_its_source():
    cal = calendar(2)
    fc = UploadedForecast(np.array([cal.t_s[0]] * 3), np.array([cal.t_s[1]] * 3),
                          np.array([1.0, 2.0, 3.0]), np.full(3, np.nan), np.full(3, np.nan))
    f = UploadedForecaster(fc, source={"file": "vendor.csv"})
    assert f.describe()["fallback_values"] == 0  # before start: nothing forecast yet
    f.start(cal)
    description = f.describe()
    method = description.pop("method")
    assert description == {"name": "uploaded", "oracle": False, "rows": 3,
                           "source": {"file": "vendor.csv"}, "fallback_values": 0}
    assert "latest issued_at <= t_k" in method and "persistence" in method
    assert f.name == "uploaded" and f.oracle is False


@pytest.mark.parametrize("steps", [1, 3])
def test_uploaded_rows_for_the_first_and_last_steps_are_used_and_later_ones_ignored(steps):
    cal = calendar(steps)
    t = cal.t_s
    after_end = t[-1] + 6 * 3600.0
    fc = UploadedForecast(np.full(3, t[0]), np.array([t[0], t[-1], after_end]),
                          np.array([1.0, 3.0, 9.0]), np.full(3, np.nan), np.full(3, np.nan))
    f = UploadedForecaster(fc)
    f.start(cal)
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 23.0), steps)
    expected = [1.0, 0.0, 3.0] if steps == 3 else [3.0]  # one step: t_0 is also the last
    assert_allclose(block.pv_kw, expected)
