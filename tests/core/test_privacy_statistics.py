"""The noise, tested as samples (docs/privacy.md, Mechanisms): its distribution
(Kolmogorov-Smirnov) and the privacy loss on neighbouring inputs.

Statistical tests use the unseeded OpenDP sampler, so they are random; each states its
false-failure rate. Tests of a *wrong* mechanism draw from a fixed-seed numpy generator,
so they are deterministic."""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np
import pytest
from scipy import stats

from dpflex.core.privacy import (
    PrivacySpec,
    release_reference_kw,
    sample_noise_kw,
)
from privacy_support import gaussian_spec, laplace_spec

FAST_STATISTICS = os.environ.get("DPFLEX_FAST_STATISTICS") == "1"
"""Set by ``make mutation``: the tests of OpenDP's sampler draw 4-5x fewer samples. Their
false-failure rates stay exactly as stated (a KS p-value is uniform under the null at any
n; Clopper-Pearson bounds hold at any n); only the power against a wrong sampler drops
(see KS_DRAWS). The tests of the tests' power draw from numpy and keep the full n."""

KS_DRAWS_FULL = 20_000
KS_DRAWS = 5_000 if FAST_STATISTICS else KS_DRAWS_FULL
# KS tests reject when p < 1e-6: a correct sampler fails a given test run with probability
# 1e-6. n = 20 000 rather than 5 000: against a scale off by 25 % the KS distance is about
# 0.041 while the p = 1e-6 critical value is 0.038 at n = 5 000 (power only ~60 %) and
# 0.019 at n = 20 000 (power essentially 1). Under DPFLEX_FAST_STATISTICS (5 000) a scale
# off by 25 % is caught about 60 % of the time, one off by 2x always.
KS_P_MIN = 1e-6


def ks_pvalue(noise_kw: np.ndarray, scale_kw: float, law: str) -> float:
    return float(stats.kstest(noise_kw / scale_kw, law).pvalue)


@pytest.mark.parametrize("seed", [None, 2024], ids=["opendp", "seeded-numpy"])
def test_laplace_noise_follows_laplace_of_scale_b(seed: int | None) -> None:
    spec = laplace_spec(epsilon=0.1, sensitivity_kw=1.5, seed=seed)
    noise = sample_noise_kw(spec, KS_DRAWS)
    # false-failure rate 1e-6 per test run
    assert ks_pvalue(noise, spec.scale_kw, "laplace") >= KS_P_MIN


@pytest.mark.parametrize("seed", [None, 2024], ids=["opendp", "seeded-numpy"])
def test_gaussian_noise_follows_normal_of_scale_sigma(seed: int | None) -> None:
    spec = gaussian_spec(seed=seed)
    noise = sample_noise_kw(spec, KS_DRAWS)
    # false-failure rate 1e-6 per test run
    assert ks_pvalue(noise, spec.scale_kw, "norm") >= KS_P_MIN


@pytest.mark.parametrize("seed", [None, 2024], ids=["opendp", "seeded-numpy"])
@pytest.mark.parametrize(("make_spec", "std_per_scale"), [(laplace_spec, math.sqrt(2.0)),
                                                          (gaussian_spec, 1.0)])
def test_noise_is_centred_on_zero(
    make_spec: Callable[..., PrivacySpec], std_per_scale: float, seed: int | None
) -> None:
    """The sample mean of n draws lies within 5 standard errors of 0. False-failure rate
    P(|Z| > 5) = 5.7e-7 per run of the OpenDP case (CLT); the seeded case is fixed (it
    passes or fails on every run). Seeded draws are cheap, so they use n = 100 000: a mean
    off by 1 kW (sigma = 15.3 kW here, 5 standard errors = 0.24 kW) is caught."""
    spec = make_spec(seed=seed)
    n = KS_DRAWS if seed is None else 100_000
    noise = sample_noise_kw(spec, n)
    assert abs(float(noise.mean())) <= 5.0 * std_per_scale * spec.scale_kw / math.sqrt(n)


@pytest.mark.parametrize("factor", [1.25, 0.8])
def test_ks_test_catches_laplace_noise_at_the_wrong_scale(factor: float) -> None:
    spec = laplace_spec(epsilon=0.1, sensitivity_kw=1.5)
    wrong = np.random.default_rng(31337).laplace(0.0, factor * spec.scale_kw, KS_DRAWS_FULL)
    assert ks_pvalue(wrong, spec.scale_kw, "laplace") < KS_P_MIN


@pytest.mark.parametrize("factor", [1.25, 0.8])
def test_ks_test_catches_gaussian_noise_at_the_wrong_scale(factor: float) -> None:
    spec = gaussian_spec()
    wrong = np.random.default_rng(31337).normal(0.0, factor * spec.scale_kw, KS_DRAWS_FULL)
    assert ks_pvalue(wrong, spec.scale_kw, "norm") < KS_P_MIN


DP_DRAWS_FULL = 100_000  # per neighbour; OpenDP's exact sampler takes ~20 us a draw
DP_DRAWS = 20_000 if FAST_STATISTICS else DP_DRAWS_FULL  # same false-failure rate, less power
DP_FALSE_FAILURE = 1e-6
DP_THRESHOLDS = np.arange(-3.0, 4.0 + 1e-9, 0.5)  # [kW], for x = 0, x' = Delta = 1, b = 1


def clopper_pearson(count: int, n: int, alpha: float) -> tuple[float, float]:
    """One-sided Clopper-Pearson bounds, each holding with probability >= 1 - alpha."""
    lower = 0.0 if count == 0 else float(stats.beta.ppf(alpha, count, n - count + 1))
    upper = 1.0 if count == n else float(stats.beta.ppf(1 - alpha, count + 1, n - count))
    return lower, upper


def events_refuting_dp(y_x: np.ndarray, y_x2: np.ndarray, epsilon: float) -> list[str]:
    """Events S for which the samples prove P(M(a) in S) > e^eps P(M(b) in S).

    Events: {y > t} and {y <= t} for t in DP_THRESHOLDS, both directions (a, b) = (x, x')
    and (x', x). Every event needs 4 one-sided bounds (lower and upper for each input);
    Bonferroni over all of them gives an overall false-failure rate <= DP_FALSE_FAILURE
    when the mechanism is epsilon-DP.
    """
    events = [(f"y > {t:g}", lambda y, t=t: y > t) for t in DP_THRESHOLDS]
    events += [(f"y <= {t:g}", lambda y, t=t: y <= t) for t in DP_THRESHOLDS]
    alpha = DP_FALSE_FAILURE / (4 * len(events))
    bound = math.exp(epsilon)
    refuting = []
    for name, member in events:
        lo_x, up_x = clopper_pearson(int(np.count_nonzero(member(y_x))), y_x.size, alpha)
        lo_x2, up_x2 = clopper_pearson(int(np.count_nonzero(member(y_x2))), y_x2.size, alpha)
        if lo_x > bound * up_x2:
            refuting.append(f"P(M(x) in {name}) > e^eps P(M(x') in {name})")
        if lo_x2 > bound * up_x:
            refuting.append(f"P(M(x') in {name}) > e^eps P(M(x) in {name})")
    return refuting


def test_samples_cannot_refute_epsilon_dp_of_the_default_laplace_mechanism() -> None:
    # scalar query per step: x = 0 and x' = Delta differ by the sensitivity in one step;
    # a vector of n equal values is released as n independent draws
    spec = laplace_spec(epsilon=1.0, sensitivity_kw=1.0)
    y_x = release_reference_kw(spec, np.zeros(DP_DRAWS)).reference_kw
    y_x2 = release_reference_kw(spec, np.full(DP_DRAWS, 1.0)).reference_kw
    # false-failure rate <= 1e-6 per test run (Bonferroni, see events_refuting_dp)
    assert events_refuting_dp(y_x, y_x2, spec.epsilon) == []


def test_privacy_loss_test_detects_laplace_at_half_the_scale() -> None:
    # noise at b/2 is only 2*eps-DP: the same test must refute eps-DP
    spec = laplace_spec(epsilon=1.0, sensitivity_kw=1.0)
    rng = np.random.default_rng(8)
    half = spec.scale_kw / 2
    y_x = 0.0 + rng.laplace(0.0, half, DP_DRAWS_FULL)
    y_x2 = 1.0 + rng.laplace(0.0, half, DP_DRAWS_FULL)
    assert len(events_refuting_dp(y_x, y_x2, spec.epsilon)) > 0
