"""The flexibility envelope and the applied-step rule (docs/model.md), by hand.

Five identical buildings (R = 2 °C/kW, C = 10 kWh/°C, cop P = 14 kW) over a 10-minute step
at 30 °C and 800 W/m²: a = exp(-1/120) = 0.9917012, the free drive (1 - a)(30 + 2 (2.4 + 1))
= 0.305398 °C and one ON step cools by (1 - a) 2 · 14 = 0.232366 °C. From 23.45, 22.6, 23.0,
24.0 and 22.0 °C the step ends (OFF / ON) at 23.5608 / 23.3284, 22.7178 / 22.4854,
23.1145 / 22.8821, 24.1062 / 23.8738 and 22.1714 / 21.9390 °C; the band is 22.5-23.5 °C.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dpflex.core.envelope import (
    avoidable_choices,
    flexibility_envelope_kw,
    one_step_violation_c,
    unit_freedom,
)
from dpflex.core.fleet import Fleet
from dpflex.core.thermal import DiscreteThermalModel

T_STEP_H = 1 / 6
TEMPS_C = np.array([23.45, 22.6, 23.0, 24.0, 22.0])
A = math.exp(-T_STEP_H / 20.0)
DRIVE_C = (1 - A) * (30.0 + 2.0 * (2.4 + 1.0))
DROP_C = (1 - A) * 2.0 * 14.0


def identical_fleet(n: int) -> Fleet:
    def same(value: float) -> np.ndarray:
        return np.full(n, value)

    return Fleet(tuple(f"b{i}" for i in range(n)), thermal_resistance_c_per_kw=same(2.0),
                 thermal_capacitance_kwh_per_c=same(10.0), hvac_power_kw=same(5.6),
                 cop=same(2.5), solar_aperture_m2=same(3.0), internal_gain_kw=same(1.0),
                 temp_min_c=same(22.5), temp_max_c=same(23.5), temp_setpoint_c=same(23.0),
                 temp_initial_c=same(23.0))


@pytest.fixture
def model() -> DiscreteThermalModel:
    return DiscreteThermalModel.for_fleet(identical_fleet(len(TEMPS_C)), T_STEP_H)


def drive(model: DiscreteThermalModel) -> np.ndarray:
    return model.drive_c(30.0, 800.0)


def test_the_hand_computed_step_is_the_models(model):
    np.testing.assert_allclose(drive(model), DRIVE_C, rtol=1e-12)
    np.testing.assert_allclose(model.cooling_drop_c, DROP_C, rtol=1e-12)


def test_one_step_violation_is_the_distance_outside_the_band_after_off_and_on(model):
    viol_off, viol_on = one_step_violation_c(model, TEMPS_C, drive(model))
    off = A * TEMPS_C + DRIVE_C
    on = off - DROP_C
    np.testing.assert_allclose(viol_off, [off[0] - 23.5, 0, 0, off[3] - 23.5, 22.5 - off[4]],
                               atol=1e-12)
    np.testing.assert_allclose(viol_on, [0, 22.5 - on[1], 0, on[3] - 23.5, 22.5 - on[4]],
                               atol=1e-12)


def test_avoidable_choices_ban_only_the_choice_that_leaves_the_band_when_the_other_stays(model):
    on_avoidable, off_avoidable = avoidable_choices(model, TEMPS_C, drive(model))
    # 23.45 °C: OFF ends 0.06 °C too hot, ON inside -> OFF is avoidable
    # 22.6 °C: ON ends 0.015 °C too cold, OFF inside -> ON is avoidable
    # 23.0 °C: both inside; 24.0 °C: both too hot; 22.0 °C: both too cold -> neither
    assert on_avoidable.tolist() == [False, True, False, False, False]
    assert off_avoidable.tolist() == [True, False, False, False, False]


def test_unit_freedom_and_envelope_follow_what_one_step_does(model):
    freedom = unit_freedom(model, TEMPS_C, drive(model))
    # must ON: OFF ends above the band (23.45, 24.0 °C); must OFF: ON ends below it and OFF
    # does not overheat (22.6, 22.0 °C)
    assert freedom.must_on.tolist() == [True, False, False, True, False]
    assert freedom.must_off.tolist() == [False, True, False, False, True]
    assert freedom.free.tolist() == [False, False, True, False, False]
    low_kw, high_kw = flexibility_envelope_kw(model, TEMPS_C, drive(model))
    assert low_kw == pytest.approx(2 * 5.6) and high_kw == pytest.approx(3 * 5.6)


def _start_ending_exactly_at(model: DiscreteThermalModel, end_c: float, hvac_on: float) -> float:
    """A start temperature from which the step ends at exactly ``end_c`` (to the bit)."""
    d = float(drive(model)[0])

    def end(start: float) -> float:
        off = float(model.step_c(np.array([start]), 0.0, np.array([d]))[0])
        return off - float(model.cooling_drop_c[0]) * hvac_on

    start = (end_c - d + float(model.cooling_drop_c[0]) * hvac_on) / float(model.decay[0])
    for _ in range(200):
        if end(start) == end_c:
            return start
        start = float(np.nextafter(start, math.inf if end(start) < end_c else -math.inf))
    raise AssertionError(f"no start temperature ends exactly at {end_c}")


def test_the_band_edges_are_inside_the_band():
    model = DiscreteThermalModel.for_fleet(identical_fleet(2), T_STEP_H)
    # unit 0: OFF ends exactly at temp_max_c; unit 1: ON ends exactly at temp_min_c
    temps = np.array([_start_ending_exactly_at(model, 23.5, 0.0),
                      _start_ending_exactly_at(model, 22.5, 1.0)])
    d = model.drive_c(30.0, 800.0)
    freedom = unit_freedom(model, temps, d)
    assert freedom.must_on.tolist() == [False, False]
    assert freedom.must_off.tolist() == [False, False]
    viol_off, viol_on = one_step_violation_c(model, temps, d)
    assert viol_off[0] == 0.0 and viol_on[1] == 0.0
    on_avoidable, off_avoidable = avoidable_choices(model, temps, d)
    assert not on_avoidable.any() and not off_avoidable.any()
