"""Each unit's state at t_k (docs/live.md, Deciding step k, 2): fresh, stale or offline by
the age of its last reading, its temperature that reading propagated by its own model."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest

from dpflex.core.errors import InvalidParameterError
from dpflex.core.live.estimate import (
    UnitStatus,
    classify,
    estimate_temperatures_c,
    steps_drive_c,
)
from dpflex.core.thermal import DiscreteThermalModel, simulate_temperature_c
from factories import make_fleet

T_STEP_H = 1 / 6
STEP_S = 600.0
T_K = datetime(2024, 7, 1, 12, tzinfo=UTC).timestamp()


def test_classification_by_the_age_of_the_last_reading():
    ages = np.array([0.0, STEP_S, 2 * STEP_S, 2 * STEP_S + 1, 6 * STEP_S, 6 * STEP_S + 1])
    last = np.concatenate([T_K - ages, [np.nan]])
    got = classify(last, T_K, T_STEP_H, 2, 6)
    want = ["fresh", "fresh", "fresh", "stale", "stale", "offline", "offline"]
    assert list(got) == want
    assert all(isinstance(s, UnitStatus) for s in got)
    assert list(classify(last, T_K, T_STEP_H, 1, 1)) == \
        ["fresh", "fresh", "offline", "offline", "offline", "offline", "offline"]


def test_classification_refuses_readings_from_the_future_and_bad_thresholds():
    with pytest.raises(InvalidParameterError, match="later than t_k"):
        classify(np.array([T_K + 1]), T_K, T_STEP_H, 2, 6)
    with pytest.raises(InvalidParameterError, match="stale_after_steps"):
        classify(np.array([T_K]), T_K, T_STEP_H, 3, 2)
    with pytest.raises(InvalidParameterError, match="stale_after_steps"):
        classify(np.array([T_K]), T_K, T_STEP_H, 0, 2)


def _setup(m: int):
    fleet = make_fleet(5, seed=4)
    model = DiscreteThermalModel.for_fleet(fleet, T_STEP_H)
    rng = np.random.default_rng(1)
    t_out = rng.uniform(25, 35, m)
    ghi = rng.uniform(0, 900, m)
    hvac_on = rng.integers(0, 2, (m, fleet.size))
    return fleet, model, t_out, ghi, hvac_on


def test_a_reading_at_t_k_is_taken_as_it_is_and_one_on_a_boundary_gives_the_plants_value():
    m = 3
    fleet, model, t_out, ghi, hvac_on = _setup(m)
    plant = simulate_temperature_c(fleet, hvac_on, t_out, ghi, T_STEP_H)  # (m + 1, N)
    drive = model.drive_c(t_out, ghi)
    now = np.full(fleet.size, T_K)
    got = estimate_temperatures_c(model, plant[m], now, T_K, hvac_on, drive)
    assert np.array_equal(got, plant[m])
    # readings at t_{k-3}, t_{k-2}, t_{k-1}: bit-identical to the plant at t_k
    for back in (1, 2, 3):
        last = np.full(fleet.size, T_K - back * STEP_S)
        got = estimate_temperatures_c(model, plant[m - back], last, T_K, hvac_on, drive)
        assert np.array_equal(got, plant[m]), back


def test_a_reading_inside_a_step_matches_a_fine_step_simulation():
    m = 3
    fleet, model, t_out, ghi, hvac_on = _setup(m)
    t0_c = np.array([22.7, 23.1, 23.4, 22.9, 23.0])
    # a reading 4 minutes into step 0: 6 minutes of step 0, then steps 1 and 2
    fine_h = 6 / 3600  # 6 s
    per_step = round(T_STEP_H / fine_h)
    start = round(4 * 60 / 6)
    u_fine = np.repeat(hvac_on, per_step, axis=0)[start:]
    fine = simulate_temperature_c(fleet, u_fine, np.repeat(t_out, per_step)[start:],
                                  np.repeat(ghi, per_step)[start:], fine_h, t0_c)
    last = np.full(fleet.size, T_K - m * STEP_S + 240.0)
    got = estimate_temperatures_c(model, t0_c, last, T_K, hvac_on, model.drive_c(t_out, ghi))
    np.testing.assert_allclose(got, fine[-1], rtol=0, atol=1e-9)
    assert np.abs(got - fine[-1]).max() < np.abs(got - t0_c).max() / 1e6  # not a no-op


def test_units_with_different_readings_and_none():
    m = 2
    fleet, model, t_out, ghi, hvac_on = _setup(m)
    plant = simulate_temperature_c(fleet, hvac_on, t_out, ghi, T_STEP_H)
    last = np.array([T_K, T_K - STEP_S, T_K - 2 * STEP_S, np.nan, T_K - STEP_S])
    temps = np.array([plant[2, 0], plant[1, 1], plant[0, 2], np.nan, plant[1, 4]])
    got = estimate_temperatures_c(model, temps, last, T_K, hvac_on, model.drive_c(t_out, ghi))
    assert np.array_equal(got[[0, 1, 2, 4]], plant[2, [0, 1, 2, 4]])
    assert np.isnan(got[3])
    with pytest.raises(InvalidParameterError, match="steps before t_k"):
        estimate_temperatures_c(model, temps, last - STEP_S, T_K, hvac_on,
                                model.drive_c(t_out, ghi))


def test_a_silent_meters_steps_take_the_forecast_weather():
    m = 3
    fleet, model, t_out, ghi, _ = _setup(m)
    measured_t = np.array([t_out[0], np.nan, t_out[2]])
    measured_g = np.array([ghi[0], np.nan, ghi[2]])
    forecast_t, forecast_g = np.full(m, 99.0), np.full(m, 10.0)
    got = steps_drive_c(model, measured_t, measured_g, forecast_t, forecast_g)
    assert np.array_equal(got[[0, 2]], model.drive_c(t_out[[0, 2]], ghi[[0, 2]]))
    assert np.array_equal(got[1], model.drive_c(99.0, 10.0))
