"""Fixtures of the core tests."""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest

from dpflex.core import privacy
from dpflex.core.fleet import Fleet


@pytest.fixture(autouse=True)
def _uncached_privacy_under_mutmut_stats() -> Iterator[None]:
    """In mutmut's stats run (``make mutation``), every test computes its Gaussian sigma and
    OpenDP measurements afresh: mutmut runs a mutant against the tests it saw call the
    mutated function, and with the caches kept only the first test of each (epsilon, delta,
    sensitivity) reached ``_search_gaussian_sigma_kw`` (3 tests of the privacy selection)."""
    if os.environ.get("MUTANT_UNDER_TEST") == "stats":
        privacy._gaussian_sigma_kw.cache_clear()
        privacy._cached_measurement.cache_clear()
    yield


@pytest.fixture
def one_building() -> Fleet:
    return Fleet(
        ("only",),
        thermal_resistance_c_per_kw=np.array([2.0]),
        thermal_capacitance_kwh_per_c=np.array([10.0]),
        hvac_power_kw=np.array([5.6]),
        cop=np.array([2.5]),
        solar_aperture_m2=np.array([3.0]),
        internal_gain_kw=np.array([1.0]),
        temp_min_c=np.array([22.5]),
        temp_max_c=np.array([23.5]),
        temp_setpoint_c=np.array([23.0]),
        temp_initial_c=np.array([23.0]),
    )
