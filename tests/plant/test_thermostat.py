"""The deadband thermostat of a unit without a valid command (docs/live.md, Deciding step k):
ON above the band, OFF below it, the state it held inside it."""

from __future__ import annotations

import numpy as np

from dpflex.plant.thermostat import thermostat_on


def test_on_above_the_band_off_below_it_held_inside_it():
    temp_min = np.full(6, 22.0)
    temp_max = np.full(6, 24.0)
    temp = np.array([24.5, 24.5, 21.5, 21.5, 23.0, 23.0])
    held = np.array([0, 1, 0, 1, 0, 1])
    got = thermostat_on(temp, held, temp_min, temp_max)
    assert got.tolist() == [1, 1, 0, 0, 0, 1]
    assert got.dtype == np.int8


def test_the_band_edges_are_inside_the_deadband():
    got = thermostat_on([24.0, 22.0, 24.0, 22.0], [0, 1, 1, 0], [22.0] * 4, [24.0] * 4)
    assert got.tolist() == [0, 1, 1, 0]


def test_each_unit_has_its_own_band():
    got = thermostat_on([23.0, 23.0], [0, 1], [20.0, 23.5], [22.5, 25.0])
    assert got.tolist() == [1, 0]


def test_a_thermostat_keeps_a_free_building_inside_its_band():
    """Closed under the plant's physics: a unit that cools 0.4 °C a step and warms 0.2 °C
    with its unit OFF cycles inside a 2 °C band and never leaves it."""
    temp, on = 23.0, 0
    seen = []
    for _ in range(200):
        on = int(thermostat_on([temp], [on], [22.0], [24.0])[0])
        temp += -0.4 if on else 0.2
        seen.append(temp)
    assert 21.6 - 1e-9 <= min(seen) and max(seen) <= 24.2 + 1e-9
    assert 22.0 > min(seen) and max(seen) > 24.0 - 0.4  # it does cycle across the band
