"""The Gaussian sigma per step against a zCDP -> (epsilon, delta) conversion computed here.

``PrivacySpec(mechanism="gaussian").scale_kw`` is the smallest sigma OpenDP certifies as
(epsilon, delta)-DP for one release: ``make_gaussian`` is rho-zCDP with
rho = (Delta / sigma)^2 / 2, converted by ``make_zCDP_to_approxDP`` (Canonne, Kamath &
Steinke 2020, "The discrete Gaussian for differential privacy", Proposition 12 /
Corollary 13). These tests recompute that conversion without OpenDP, so a sigma search
that returns a wrong sigma (too small: no protection; too large: needless noise) fails
here even when OpenDP's own accounting of that wrong sigma looks consistent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from dpflex.core.privacy import PrivacySpec


def cks_epsilon(rho: float, delta: float) -> float:
    """epsilon at delta of a rho-zCDP mechanism (CKS 2020, Corollary 13):
    min over alpha > 1 of alpha rho + log(1/delta)/(alpha-1) + log(1-1/alpha)
    - log(alpha)/(alpha-1); alpha = 1 + e^x, a grid over x then a bounded refinement."""

    def bound(x: float) -> float:
        alpha = 1.0 + math.exp(x)
        return (alpha * rho + math.log(1.0 / delta) / (alpha - 1.0)
                + math.log1p(-1.0 / alpha) - math.log(alpha) / (alpha - 1.0))

    grid = np.linspace(-30.0, 30.0, 2001)
    values = [bound(float(x)) for x in grid]
    i = int(np.argmin(values))
    lo, hi = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, len(grid) - 1)])
    refined = minimize_scalar(bound, bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})
    return min(float(refined.fun), values[i])


def test_the_conversion_here_is_the_zcdp_bound_it_claims_to_be() -> None:
    """The test's own conversion: positive, at most Bun & Steinke's looser
    rho + 2 sqrt(rho log(1/delta)), growing with rho and falling with delta (at a tiny rho
    and a large delta the bound drops below 0: such a mechanism is (0, delta)-DP)."""
    for rho in (0.03, 0.5, 10.0):
        for delta in (1e-20, 1e-5, 1e-3):
            eps = cks_epsilon(rho, delta)
            assert 0.0 < eps <= rho + 2.0 * math.sqrt(rho * math.log(1.0 / delta)) + 1e-12
            assert cks_epsilon(2.0 * rho, delta) > eps
            assert cks_epsilon(rho, delta / 10.0) > eps


# (epsilon, delta, sensitivity [kW]); (1e-4, 0.5, 1000): small sigmas of this budget
# overflow OpenDP's conversion, which the search must count as failing, not passing
CASES = [(0.5, 1e-5, 2.0), (1e-4, 0.5, 1000.0), (10.0, 0.9, 1.0), (0.1, 1e-20, 3.0)]


@pytest.mark.parametrize(("epsilon", "delta", "sensitivity_kw"), CASES)
def test_gaussian_sigma_is_the_smallest_the_zcdp_conversion_certifies(
    epsilon: float, delta: float, sensitivity_kw: float
) -> None:
    sigma = PrivacySpec(mechanism="gaussian", epsilon=epsilon, sensitivity_kw=sensitivity_kw,
                        delta=delta).scale_kw

    def rho(s: float) -> float:
        return (sensitivity_kw / s) ** 2 / 2.0

    certified = cks_epsilon(rho(sigma), delta)
    assert certified <= epsilon * (1 + 1e-9)  # never more than asked
    assert certified == pytest.approx(epsilon, rel=1e-6)  # and not needlessly noisy
    assert cks_epsilon(rho(sigma * (1 - 1e-4)), delta) > epsilon  # a smaller sigma fails


def test_gaussian_sigma_scales_with_sensitivity_and_falls_with_epsilon_and_delta() -> None:
    def sigma(epsilon: float, delta: float, sensitivity_kw: float) -> float:
        return PrivacySpec(mechanism="gaussian", epsilon=epsilon,
                           sensitivity_kw=sensitivity_kw, delta=delta).scale_kw

    unit = sigma(1e-4, 0.5, 1.0)
    assert sigma(1e-4, 0.5, 1000.0) == pytest.approx(1000.0 * unit, rel=1e-6)
    assert sigma(1e-4, 0.9, 1.0) < unit < sigma(1e-4, 1e-5, 1.0)
    assert sigma(0.1, 0.5, 1.0) < unit
