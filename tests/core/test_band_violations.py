"""Band excursions per building, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from dpflex.core.band_violations import band_violations
from dpflex.core.errors import InvalidParameterError


def test_excursions_above_and_below_by_hand():
    # 3 steps x 3 buildings, band [20, 24] °C, 0.5 h steps
    temps = [[21.0, 25.0, 22.0], [19.0, 26.5, 22.0], [20.0, 24.0, 22.0]]
    v = band_violations(temps, [20.0, 20.0, 20.0], [24.0, 24.0, 24.0], 0.5)
    # building 0: 1 °C too cold at step 1 only -> 0.5 °C·h
    # building 1: 1 then 2.5 °C too hot at steps 0, 1; exactly at the edge at step 2
    # building 2: always inside
    assert_array_equal(v.steps_outside, [1, 2, 0])
    assert_array_equal(v.steps_above, [0, 2, 0])
    assert_array_equal(v.steps_below, [1, 0, 0])
    assert_array_equal(v.first_step, [1, 0, -1])
    assert_array_equal(v.last_step, [1, 1, -1])
    assert_allclose(v.max_above_c, [0.0, 2.5, 0.0])
    assert_allclose(v.max_below_c, [1.0, 0.0, 0.0])
    assert_allclose(v.violation_degh, [0.5, 1.75, 0.0])


def test_each_building_is_judged_on_its_own_band():
    v = band_violations([[21.0, 21.0]], [20.0, 21.5], [22.0, 23.0], 1.0)
    assert_array_equal(v.steps_outside, [0, 1])
    assert_allclose(v.max_below_c, [0.0, 0.5])
    assert_allclose(v.violation_degh, [0.0, 0.5])


def test_it_refuses_a_flat_record_and_a_zero_step():
    with pytest.raises(InvalidParameterError):
        band_violations(np.zeros(3), [0.0], [1.0], 1.0)
    with pytest.raises(InvalidParameterError):
        band_violations(np.zeros((2, 1)), [0.0], [1.0], 0.0)
