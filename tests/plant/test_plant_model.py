"""The plant's physics is the simulation's (docs/model.md, Thermal model): driven
by a closed loop's decisions under the same measured weather, the plant's temperatures at
every step start are the loop's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.greedy import GreedyController
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.thermal import simulate_temperature_c
from dpflex.plant.model import PlantModel
from dpflex.scenarios.measured import measured_profile
from factories import perfect


@pytest.fixture(scope="module")
def loop():
    profile = measured_profile(days=1, t_step_min=15, n_buildings=8, start="07-11").profile
    fleet = generate_fleet(8, seed=5)
    release = release_reference_kw(PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=9),
                                   profile.pv_kw)
    result = simulate_closed_loop(fleet, profile, release.reference_kw, GreedyController(),
                                  forecaster=perfect(profile))
    return fleet, profile, result


def test_the_plant_under_a_loops_decisions_has_the_loops_temperatures_bit_for_bit(loop):
    fleet, profile, result = loop
    plant = PlantModel(fleet, profile)
    temps = [plant.temp_c.copy()]
    for k in range(profile.steps):
        assert plant.k == k
        temps.append(plant.advance(result.hvac_on[k]).copy())
    assert np.array_equal(np.array(temps), result.temp_indoor_c)
    assert result.hvac_on.any() and not result.hvac_on.all()  # the decisions switch
    assert np.array_equal(plant.hvac_on, result.hvac_on[-1])


def test_the_plant_matches_the_open_loop_simulation_of_any_schedule(loop):
    fleet, profile, _ = loop
    rng = np.random.default_rng(1)
    schedule = rng.integers(0, 2, size=(profile.steps, fleet.size)).astype(np.int8)
    plant = PlantModel(fleet, profile)
    temps = [plant.temp_c.copy()] + [plant.advance(u).copy() for u in schedule]
    want = simulate_temperature_c(fleet, schedule, profile.temp_outdoor_c, profile.ghi_w_m2,
                                  profile.t_step_h)
    assert np.array_equal(np.array(temps), want)


def test_the_meter_row_is_the_profiles_row(loop):
    fleet, profile, _ = loop
    plant = PlantModel(fleet, profile)
    assert plant.meter_row(3) == (profile.pv_kw[3], profile.temp_outdoor_c[3],
                                  profile.ghi_w_m2[3])


def test_the_plant_starts_at_the_fleets_initial_state_and_stops_at_the_profiles_end(loop):
    fleet, profile, _ = loop
    short = profile.head(2)
    plant = PlantModel(fleet, short)
    assert np.array_equal(plant.temp_c, fleet.temp_initial_c)
    assert not plant.hvac_on.any()  # no hvac_on_initial: OFF
    plant.advance(np.ones(fleet.size))
    plant.advance(np.zeros(fleet.size))
    with pytest.raises(IndexError, match="no weather for step 2"):
        plant.advance(np.zeros(fleet.size))
    with pytest.raises(ValueError, match="shape"):
        PlantModel(fleet, short).advance(np.zeros(fleet.size + 1))
