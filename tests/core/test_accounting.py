"""Tests of the tight (PLD) accounting, its basic bound and the daily calibration
(docs/privacy.md), against computations made here independently of dp-accounting:

- one Laplace step: the exact curve delta(eps) = 1 - exp((eps - eps0) / 2);
- k Laplace steps: an exact *lower* bound (the privacy loss rounded DOWN onto a fine grid
  and convolved here with numpy: delta(eps) = E_P[(1 - e^(eps - S))_+] grows with S, so
  rounding S down can only lower it) and two upper bounds, the optimal composition
  theorem for k-fold eps0-DP (Kairouz, Oh & Viswanath 2015, valid for every eps0-DP
  mechanism, so also for Laplace) and basic composition k * eps0;
- k Gaussian steps: the exact curve of one Gaussian with sigma / sqrt(k) (Balle & Wang
  2018), and OpenDP's zCDP conversion as an upper bound.

No randomness: every test is deterministic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal, special, stats

from dpflex.core.accounting import (
    StepMechanism,
    basic_epsilon,
    calibrate_daily,
    composed_epsilon,
    guarantee_figures,
)
from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import zcdp_to_epsilon

DELTA = 1e-6


def laplace(b: float, sensitivity: float = 1.0) -> StepMechanism:
    return StepMechanism("laplace", b, sensitivity)


def gaussian(sigma: float, sensitivity: float = 1.0) -> StepMechanism:
    return StepMechanism("gaussian", sigma, sensitivity)


def _epsilon_for_delta(delta_of: object, delta: float, hi: float) -> float:
    """Smallest eps in [0, hi] with delta_of(eps) <= delta (delta_of decreasing)."""
    f = delta_of  # type: ignore[assignment]
    lo = 0.0
    if f(lo) <= delta:  # type: ignore[operator]
        return 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) <= delta:  # type: ignore[operator]
            hi = mid
        else:
            lo = mid
    return hi


def laplace_lower_bound(groups: list[tuple[float, int]], delta: float,
                        grid: float) -> float:
    """A lower bound on the exact eps(delta) of composing Laplace steps of relative scales
    b (sensitivity 1), count times each: each step's privacy loss
    L = (|y - 1| - |y|) / b, y ~ Lap(0, b), rounded DOWN onto multiples of ``grid``,
    convolved with numpy's FFT."""
    total: np.ndarray | None = None
    for b, count in groups:
        eps0 = 1.0 / b
        n = int(math.ceil(eps0 / grid))
        # loss values grid * j, j in [-n, n]; masses of y in bins
        pmf = np.zeros(2 * n + 1)
        pmf[int(math.floor(eps0 / grid + 1e-12)) + n] += 0.5  # y <= 0: L = eps0
        pmf[int(math.floor(-eps0 / grid + 1e-12)) + n] += 0.5 * math.exp(-eps0)  # y >= 1
        # 0 < y < 1: L = (1 - 2y) / b, decreasing in y; split y at the grid's preimages
        edges_l = np.arange(-n, n + 1) * grid  # grid values of L
        y_at = (1.0 - edges_l * b) / 2.0  # y where L equals a grid value
        ys = np.clip(np.concatenate(([1.0], y_at[::-1], [0.0])), 0.0, 1.0)
        ys = np.unique(ys)
        cdf = stats.laplace.cdf(ys, scale=b)
        for y0, y1, c0, c1 in zip(ys[:-1], ys[1:], cdf[:-1], cdf[1:], strict=True):
            mass = c1 - c0
            if mass <= 0:
                continue
            loss_low = (1.0 - 2.0 * y1) / b  # the smallest loss on (y0, y1)
            j = int(math.floor(loss_low / grid + 1e-9))
            pmf[max(-n, min(n, j)) + n] += mass
            del y0
        powered = _power(pmf, count)
        total = powered if total is None else np.clip(
            signal.fftconvolve(total, powered), 0.0, None)
    assert total is not None
    half = (total.size - 1) // 2
    losses = (np.arange(total.size) - half) * grid

    def delta_of(eps: float) -> float:
        return float(np.sum(total * np.clip(1.0 - np.exp(eps - losses), 0.0, None)))

    return _epsilon_for_delta(delta_of, delta, float(losses[-1]) + 1.0)


def _power(pmf: np.ndarray, k: int) -> np.ndarray:
    """k-fold self-convolution of a centred pmf by FFT (result centred)."""
    size = (pmf.size - 1) * k + 1
    fft_n = 1 << (size - 1).bit_length()
    spectrum = np.fft.rfft(pmf, fft_n) ** k
    out = np.fft.irfft(spectrum, fft_n)[:size]
    return np.clip(out, 0.0, None)


def kairouz_upper_bound(eps0: float, k: int, delta: float) -> float:
    """The optimal composition theorem (Kairouz, Oh & Viswanath 2015, Theorem 3.3): k-fold
    eps0-DP is ((k - 2i) eps0, delta_i)-DP with
    delta_i = sum_{l<i} C(k, l) (e^{(k-l) eps0} - e^{(k-2i+l) eps0}) / (1 + e^eps0)^k;
    the smallest (k - 2i) eps0 whose delta_i <= delta (in log space against overflow)."""
    log_norm = k * math.log1p(math.exp(eps0))
    best = k * eps0
    for i in range(k // 2 + 1):
        terms = []
        for ell in range(i):
            log_c = special.gammaln(k + 1) - special.gammaln(ell + 1) - special.gammaln(
                k - ell + 1)
            a, b = (k - ell) * eps0, (k - 2 * i + ell) * eps0
            terms.append(log_c + a + math.log1p(-math.exp(b - a)))
        delta_i = 0.0 if not terms else math.exp(special.logsumexp(terms) - log_norm)
        if delta_i <= delta:
            best = (k - 2 * i) * eps0
        else:
            break
    return best


def gaussian_exact(mu: float, delta: float) -> float:
    """Exact eps(delta) of one Gaussian shift mu = sensitivity / sigma (Balle & Wang
    2018): delta(eps) = Phi(-eps/mu + mu/2) - e^eps Phi(-eps/mu - mu/2)."""
    def delta_of(eps: float) -> float:
        return float(stats.norm.cdf(-eps / mu + mu / 2)
                     - math.exp(eps) * stats.norm.cdf(-eps / mu - mu / 2))
    return _epsilon_for_delta(delta_of, delta, 10.0 * mu + 100.0)


# ---------------------------------------------------------------- reference numbers


@pytest.mark.parametrize(("b", "expected"), [(50.0, 1.00), (11.4, 5.02), (6.2, 10.04),
                                             (10.0, 5.81)])
def test_reference_numbers_for_144_laplace_steps(b: float, expected: float) -> None:
    got = composed_epsilon([(laplace(b), 144)], DELTA)
    assert got == pytest.approx(expected, abs=0.006)


def test_one_laplace_step_is_its_exact_curve() -> None:
    for b in (0.5, 10.0, 50.0, 300.0):
        eps0 = 1.0 / b
        exact = eps0 + 2.0 * math.log1p(-DELTA)  # inverse of 1 - exp((eps - eps0) / 2)
        got = composed_epsilon([(laplace(b * 3.0, 3.0), 1)], DELTA)
        assert exact - 1e-12 <= got <= exact + 1e-5 * eps0, (b, got, exact)


@pytest.mark.parametrize(("b", "k"), [(50.0, 144), (10.0, 144), (2.0, 24)])
def test_k_laplace_steps_lie_between_the_independent_bounds(b: float, k: int) -> None:
    got = composed_epsilon([(laplace(b), k)], DELTA)
    lower = laplace_lower_bound([(b, k)], DELTA, grid=(1.0 / b) / 4000)
    upper = kairouz_upper_bound(1.0 / b, k, DELTA)
    assert lower <= got <= upper <= k / b
    # tight: the pessimistic PLD is within 1e-3 of the exact lower bound
    assert got <= lower * (1 + 1e-3) + 1e-9, (got, lower)


def test_the_composition_count_is_used_exactly() -> None:
    # a count of k - 1 (or k + 1) moves epsilon out of the band [lower, lower (1 + 1e-3)]
    # that the exact lower bound of k steps allows
    b, k = 50.0, 144
    lower = laplace_lower_bound([(b, k)], DELTA, grid=(1.0 / b) / 4000)
    assert composed_epsilon([(laplace(b), k - 1)], DELTA) < lower
    assert composed_epsilon([(laplace(b), k + 1)], DELTA) > lower * (1 + 1e-3)


def test_every_group_counts() -> None:
    groups = [(50.0, 100), (20.0, 44)]
    lower = laplace_lower_bound(groups, DELTA, grid=(1.0 / 50.0) / 4000)
    got = composed_epsilon([(laplace(50.0), 100), (laplace(20.0), 44)], DELTA)
    assert lower <= got <= lower * (1 + 1e-3)
    assert got <= basic_epsilon([(laplace(50.0), 100), (laplace(20.0), 44)], DELTA)
    # identical steps merge; zero counts are ignored; order does not matter
    split = composed_epsilon([(laplace(20.0), 20), (laplace(50.0), 100), (laplace(20.0), 24),
                              (gaussian(5.0), 0)], DELTA)
    assert split == pytest.approx(got, rel=1e-12)


def test_gaussian_steps_against_the_exact_curve_and_opendp_zcdp() -> None:
    for sigma, k in ((50.0, 144), (5.0, 144), (2.0, 1), (10.0, 4320)):
        got = composed_epsilon([(gaussian(sigma * 2.0, 2.0), k)], DELTA)
        exact = gaussian_exact(math.sqrt(k) / sigma, DELTA)
        zcdp = zcdp_to_epsilon(k / (2.0 * sigma ** 2), DELTA)
        assert exact - 1e-9 <= got <= exact * (1 + 1e-3) + 1e-9, (sigma, k, got, exact)
        assert got <= zcdp
        assert got >= 0.6 * zcdp  # close: the zCDP route is a loose upper bound


def test_basic_epsilon_is_the_sum_of_per_step_epsilons() -> None:
    assert basic_epsilon([(laplace(10.0), 144)], DELTA) == pytest.approx(14.4, rel=1e-12)
    assert basic_epsilon([(laplace(10.0), 100), (laplace(5.0), 44)], DELTA) == pytest.approx(
        10.0 + 8.8, rel=1e-12)
    sigma, k = 50.0, 144
    per_step = zcdp_to_epsilon(1.0 / (2.0 * sigma ** 2), DELTA / k)
    assert basic_epsilon([(gaussian(sigma), k)], DELTA) == pytest.approx(k * per_step,
                                                                         rel=1e-12)
    # never below the tight figure (here: pure eps 1000 per step, 1 step)
    tiny = laplace(0.001)
    assert basic_epsilon([(tiny, 1)], DELTA) >= composed_epsilon([(tiny, 1)], DELTA)


def test_empty_and_invalid_groups() -> None:
    assert composed_epsilon([], DELTA) == 0.0
    assert basic_epsilon([(laplace(1.0), 0)], DELTA) == 0.0
    with pytest.raises(PrivacyParameterError, match="^delta"):
        composed_epsilon([(laplace(1.0), 1)], 0.0)
    with pytest.raises(PrivacyParameterError, match="^count"):
        composed_epsilon([(laplace(1.0), -1)], DELTA)
    with pytest.raises(PrivacyParameterError, match="^noise_scale_kw"):
        StepMechanism("laplace", 0.0, 1.0)
    with pytest.raises(PrivacyParameterError, match="^sensitivity_kw"):
        StepMechanism("laplace", 1.0, math.inf)
    with pytest.raises(PrivacyParameterError, match="^mechanism"):
        StepMechanism("cauchy", 1.0, 1.0)
    assert laplace(4.0, 2.0).pure_epsilon() == 0.5
    assert gaussian(4.0).pure_epsilon() is None


def test_guarantee_figures_per_step_day_month_year() -> None:
    step = laplace(50.0)
    figures = guarantee_figures(step, 144, DELTA)
    assert [figures[h]["steps"] for h in ("per_step", "per_24h", "per_30d", "per_365d")] == [
        1, 144, 30 * 144, 365 * 144]
    for horizon in ("per_step", "per_24h", "per_30d", "per_365d"):
        f = figures[horizon]
        assert f["epsilon_pld"] == composed_epsilon([(step, f["steps"])], DELTA)
        assert f["epsilon_pld"] <= f["epsilon_basic"]
    assert figures["per_24h"]["epsilon_basic"] == pytest.approx(2.88)
    assert figures["per_24h"]["epsilon_pld"] == pytest.approx(1.0, abs=1e-3)
    assert figures["per_365d"]["epsilon_pld"] < figures["per_365d"]["epsilon_basic"] / 30


# ---------------------------------------------------------------- calibration


@pytest.mark.parametrize(("target", "reference_b"), [(1.0, 50.0), (5.0, 11.4), (10.0, 6.2)])
def test_calibration_meets_the_target_and_no_less_noise_would(
        target: float, reference_b: float) -> None:
    cal = calibrate_daily(target, DELTA, 1.0, 144)
    assert round(cal.noise_scale_kw, 1) == reference_b
    assert cal.achieved_epsilon_per_day <= target
    assert cal.achieved_epsilon_per_day == composed_epsilon(
        [(laplace(cal.noise_scale_kw), 144)], DELTA)
    less = laplace(cal.noise_scale_kw * (1 - 1e-3))
    assert composed_epsilon([(less, 144)], DELTA) > target
    assert cal.epsilon_per_step == pytest.approx(1.0 / cal.noise_scale_kw, rel=1e-15)
    assert cal.basic_epsilon_per_day == pytest.approx(144 / cal.noise_scale_kw)


def test_calibration_scales_with_the_sensitivity_and_the_private_steps() -> None:
    one = calibrate_daily(5.81, DELTA, 1.0, 144)
    three = calibrate_daily(5.81, DELTA, 3.0, 144)
    assert three.noise_scale_kw == pytest.approx(3.0 * one.noise_scale_kw, rel=1e-3)
    fewer = calibrate_daily(1.0, DELTA, 1.0, 96)
    assert fewer.noise_scale_kw < calibrate_daily(1.0, DELTA, 1.0, 144).noise_scale_kw
    # basic composition would need 144 / 5.81 = 24.8 kW: PLD needs less than 1/2.3 of it
    assert one.noise_scale_kw <= (144 / 5.81) / 2.3


def test_gaussian_calibration_meets_the_target() -> None:
    cal = calibrate_daily(1.0, DELTA, 2.0, 144, mechanism="gaussian")
    assert cal.achieved_epsilon_per_day <= 1.0
    less = gaussian(cal.noise_scale_kw * (1 - 1e-3), 2.0)
    assert composed_epsilon([(less, 144)], DELTA) > 1.0
    exact = gaussian_exact(math.sqrt(144) * 2.0 / cal.noise_scale_kw, DELTA)
    assert exact <= cal.achieved_epsilon_per_day <= exact * (1 + 1e-3)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"epsilon_per_day": 0.0}, "epsilon_per_day"),
    ({"epsilon_per_day": -1.0}, "epsilon_per_day"),
    ({"epsilon_per_day": math.inf}, "epsilon_per_day"),
    ({"epsilon_per_day": math.nan}, "epsilon_per_day"),
    ({"epsilon_per_day": 2e6}, "epsilon_per_day"),
    ({"delta": 0.0}, "delta"),
    ({"delta": 2e-3}, "delta"),
    ({"delta": math.nan}, "delta"),
    ({"sensitivity_kw": 0.0}, "sensitivity_kw"),
    ({"steps_per_day_private": 0}, "steps_per_day_private"),
    ({"mechanism": "cauchy"}, "mechanism"),
])
def test_calibration_refuses_bad_input_naming_the_field(kwargs: dict[str, object],
                                                        field: str) -> None:
    args: dict[str, object] = {"epsilon_per_day": 1.0, "delta": DELTA, "sensitivity_kw": 1.0,
                               "steps_per_day_private": 144, "mechanism": "laplace"}
    args.update(kwargs)
    with pytest.raises(PrivacyParameterError, match=f"^{field}"):
        calibrate_daily(**args)  # type: ignore[arg-type]
