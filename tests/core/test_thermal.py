import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from dpflex.core.thermal import DiscreteThermalModel, simulate_temperature_c, step_temperature_c
from factories import make_fleet


def test_one_step_matches_hand_computed_value(one_building):
    # R=2, C=10, dt=1/6 h: a = exp(-1/120); T_out=30, GHI=800 -> q_solar = 2.4 kW, q_int = 1
    # ON: cop*P = 14 kW. T1 = a*23 + (1-a)*(30 + 2*(2.4 + 1 - 14))
    a = math.exp(-(1 / 6) / 20.0)
    expected_on = a * 23.0 + (1 - a) * (30.0 + 2.0 * (2.4 + 1.0 - 14.0))
    expected_off = a * 23.0 + (1 - a) * (30.0 + 2.0 * (2.4 + 1.0))
    got_on = step_temperature_c(one_building, [23.0], [1], 30.0, 800.0, 1 / 6)
    got_off = step_temperature_c(one_building, [23.0], [0], 30.0, 800.0, 1 / 6)
    assert_allclose(got_on, [expected_on], rtol=0, atol=1e-12)
    assert_allclose(got_off, [expected_off], rtol=0, atol=1e-12)
    # by hand: a = 0.9917012, 1 - a = 0.0082988; ON 22.80913 + 0.07303, OFF 22.80913 + 0.30540
    assert_allclose(got_on, [22.882158], atol=1e-6)
    assert_allclose(got_off, [23.114522], atol=1e-6)


def _ode_reference(fleet, u, t_out, ghi, t_step_h):
    """Integrate C dT/dt = (T_out - T)/R + q_solar + q_int - u cop P step by step."""
    temps = [fleet.temp_initial_c.copy()]
    for k in range(len(u)):
        def rhs(_t, x, k=k):
            q = fleet.solar_aperture_m2 * ghi[k] / 1000 + fleet.internal_gain_kw
            heat = (t_out[k] - x) / fleet.thermal_resistance_c_per_kw + q
            heat -= u[k] * fleet.cop * fleet.hvac_power_kw
            return heat / fleet.thermal_capacitance_kwh_per_c
        sol = solve_ivp(rhs, (0, t_step_h), temps[-1], rtol=1e-11, atol=1e-12, method="DOP853")
        temps.append(sol.y[:, -1])
    return np.array(temps)


def test_discretisation_matches_ode_integration_at_several_step_lengths():
    fleet = make_fleet(7, seed=3)
    rng = np.random.default_rng(4)
    for t_step_h in (1 / 60, 1 / 6, 0.25, 1.0, 3.0):
        k = 12
        u = rng.integers(0, 2, size=(k, fleet.size))
        t_out = rng.uniform(18, 36, k)
        ghi = rng.uniform(0, 1000, k)
        got = simulate_temperature_c(fleet, u, t_out, ghi, t_step_h)
        want = _ode_reference(fleet, u, t_out, ghi, t_step_h)
        assert_allclose(got, want, rtol=0, atol=1e-8)


def test_model_is_vectorised_over_fleet_and_time():
    fleet = make_fleet(5, seed=1)
    model = DiscreteThermalModel.for_fleet(fleet, 0.25)
    drive = model.drive_c(np.array([25.0, 30.0, 20.0]), np.array([0.0, 500.0, 900.0]))
    assert drive.shape == (3, 5)
    for i in range(fleet.size):
        one = fleet.subset([i])
        single = DiscreteThermalModel.for_fleet(one, 0.25).drive_c([25.0, 30.0, 20.0],
                                                                   [0.0, 500.0, 900.0])
        assert_allclose(single[:, 0], drive[:, i], rtol=1e-15)


def test_off_unit_relaxes_to_outdoor_plus_gains():
    fleet = make_fleet(3, seed=2)
    steps = 2000
    temps = simulate_temperature_c(
        fleet, np.zeros((steps, 3)), np.full(steps, 25.0), np.full(steps, 400.0), 1.0
    )
    equilibrium = 25.0 + fleet.thermal_resistance_c_per_kw * (
        fleet.solar_aperture_m2 * 0.4 + fleet.internal_gain_kw
    )
    assert_allclose(temps[-1], equilibrium, atol=1e-6)


def test_model_rejects_a_step_that_is_not_positive_and_keeps_its_length():
    fleet = make_fleet(2, seed=0)
    for bad in (0.0, -0.25):
        with pytest.raises(ValueError, match=r"^t_step_h must be > 0$"):
            DiscreteThermalModel.for_fleet(fleet, bad)
    assert DiscreteThermalModel.for_fleet(fleet, 0.25).t_step_h == 0.25


def test_simulation_starts_from_the_given_temperatures_when_given():
    fleet = make_fleet(3, seed=6)
    start = np.array([22.6, 23.1, 23.4])
    assert not np.allclose(start, fleet.temp_initial_c)
    u = np.array([[1, 0, 1], [0, 0, 1]])
    temps = simulate_temperature_c(fleet, u, [30.0, 31.0], [500.0, 600.0], 0.25,
                                   temp_initial_c=start)
    np.testing.assert_array_equal(temps[0], start)
    first = step_temperature_c(fleet, start, u[0], 30.0, 500.0, 0.25)
    assert_allclose(temps[1], first, rtol=0, atol=1e-12)
