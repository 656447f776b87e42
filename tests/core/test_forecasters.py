"""The persistence forecasters (docs/forecasts.md) against values computed by hand on tiny
series: persistence, day persistence, diurnal persistence, their fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.core.forecast import PastData
from dpflex.core.forecast.baselines import day_persistence, diurnal_persistence, persistence
from forecast_support import calendar


def test_persistence_holds_the_last_measured_step():
    assert_allclose(persistence([1.0, 2.0, 3.0], 3, fallback=9.0), [3.0, 3.0, 3.0])
    assert_allclose(persistence([], 2, fallback=9.0), [9.0, 9.0])


def test_day_persistence_takes_the_same_slot_one_day_earlier():
    # 4 steps per day; past = steps 0..5; targets 6, 7, 8 -> steps 2, 3, 4
    assert_allclose(day_persistence([0, 1, 2, 3, 4, 5], 4, 3, fallback=-1), [2, 3, 4])
    # less than a day known: targets 3, 4, 5 -> no step -1 (persistence 12), steps 0, 1
    assert_allclose(day_persistence([10, 11, 12], 4, 3, fallback=-1), [12, 10, 11])


def test_diurnal_persistence_adds_yesterdays_change_to_the_last_value():
    # last 15 (step 5); a day before step 5 is step 1 (11); targets 6, 7 -> steps 2, 3
    assert_allclose(diurnal_persistence([10, 11, 12, 13, 14, 15], 4, 2, fallback=0),
                    [15 + 12 - 11, 15 + 13 - 11])
    assert_allclose(diurnal_persistence([10, 11], 4, 2, fallback=0), [11, 11])


def test_day_persistence_uses_only_day_old_steps_that_are_in_the_past():
    # 4 steps known, 2 per day: targets 4..7 read steps 2, 3; 6 and 7 lie after the past
    assert_allclose(day_persistence([1.0, 2.0, 3.0, 4.0], 2, 4, 0.0), [3.0, 4.0, 4.0, 4.0])
    # one step known: target 1 reads step -1 (none), target 2 step 0, target 3 step 1 (none)
    assert_allclose(day_persistence([5.0], 2, 3, 0.0), [5.0, 5.0, 5.0])
    assert_allclose(day_persistence([5.0, 6.0], 3, 3, 0.0), [6.0, 5.0, 6.0])


@pytest.mark.parametrize("name", ["persistence", "day-persistence"])
def test_the_persistence_forecasters_fall_back_hold_small_values_and_are_no_oracle(name):
    from dpflex.core.forecast.baselines import DayPersistenceForecaster, PersistenceForecaster

    f = PersistenceForecaster() if name == "persistence" else DayPersistenceForecaster()
    f.start(calendar(8))
    empty = np.array([], dtype=np.float64)
    block = f.forecast(PastData(empty, empty, empty, 21.5), 2)  # nothing measured yet
    assert_allclose(block.pv_kw, [0.0, 0.0])
    assert_allclose(block.temp_outdoor_c, [21.5, 21.5])
    assert_allclose(block.ghi_w_m2, [0.0, 0.0])
    block = f.forecast(PastData(np.array([0.25]), np.array([-3.0]), np.array([0.5]), 21.5), 2)
    assert_allclose(block.pv_kw, [0.25, 0.25])  # dusk values are not lifted
    assert_allclose(block.temp_outdoor_c, [-3.0, -3.0])
    assert_allclose(block.ghi_w_m2, [0.5, 0.5])
    description = f.describe()
    assert description["name"] == name and description["oracle"] is False
    assert f.oracle is False


def test_diurnal_persistence_needs_a_full_day_and_one_step_and_stops_after_a_day():
    assert_allclose(diurnal_persistence([], 2, 2, 9.0), [9.0, 9.0])  # nothing known
    assert_allclose(diurnal_persistence([1.0, 2.0], 2, 2, 9.0), [2.0, 2.0])  # one day: hold
    # a day and a step: 4 + yesterday's change from step 0 (1) to steps 1, 2; target 5
    # lies more than a day ahead of step 2: plain persistence
    assert_allclose(diurnal_persistence([1.0, 2.0, 4.0], 2, 3, 9.0), [5.0, 7.0, 4.0])
