"""Tests of the privacy noise and its accounting (docs/privacy.md).

Statistical tests use the unseeded OpenDP sampler, so they are random; each states its
false-failure rate. Tests of a *wrong* mechanism draw from a fixed-seed numpy generator,
so they are deterministic.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from importlib import metadata
from typing import Any

import numpy as np
import pytest
from scipy import stats

from dpflex.core import privacy
from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import (
    NoiseRelease,
    PrivacySpec,
    opendp_measurement,
    privacy_accounting,
    release_reference_kw,
    sample_noise_kw,
    zcdp_to_epsilon,
)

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


def laplace_spec(
    epsilon: float = 0.1, sensitivity_kw: float = 1.0, seed: int | None = None
) -> PrivacySpec:
    return PrivacySpec(epsilon=epsilon, sensitivity_kw=sensitivity_kw, seed=seed)


def gaussian_spec(
    epsilon: float = 0.5, sensitivity_kw: float = 2.0, delta: float = 1e-5, seed: int | None = None
) -> PrivacySpec:
    return PrivacySpec(
        mechanism="gaussian", epsilon=epsilon, sensitivity_kw=sensitivity_kw, delta=delta, seed=seed
    )


# --- validation ---------------------------------------------------------------------------


@pytest.mark.parametrize("epsilon", [0.0, -0.1, math.nan, math.inf, -math.inf, "0.1", True])
def test_spec_rejects_epsilon_outside_positive_finite(epsilon: object) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(epsilon=epsilon, sensitivity_kw=1.0)  # type: ignore[arg-type]
    assert err.value.parameter == "epsilon"


@pytest.mark.parametrize("sensitivity", [0.0, -1.0, math.nan, math.inf])
def test_spec_rejects_sensitivity_not_positive_finite(sensitivity: float) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(epsilon=0.1, sensitivity_kw=sensitivity)
    assert err.value.parameter == "sensitivity_kw"


@pytest.mark.parametrize("mechanism", ["laplace", "gaussian"])
@pytest.mark.parametrize("delta", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_spec_rejects_delta_outside_open_unit_interval(mechanism: str, delta: float) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(mechanism=mechanism, epsilon=0.5, sensitivity_kw=1.0, delta=delta)
    assert err.value.parameter == "delta"


def test_spec_rejects_gaussian_without_delta() -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(mechanism="gaussian", epsilon=0.5, sensitivity_kw=1.0)
    assert err.value.parameter == "delta"


@pytest.mark.parametrize("mechanism", ["Laplace", "exponential", "", None])
def test_spec_rejects_unknown_mechanism(mechanism: object) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(mechanism=mechanism, epsilon=0.1, sensitivity_kw=1.0)  # type: ignore[arg-type]
    assert err.value.parameter == "mechanism"


@pytest.mark.parametrize("seed", [-1, 1.5, "7", True])
def test_spec_rejects_seed_that_is_not_a_non_negative_int(seed: object) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(epsilon=0.1, sensitivity_kw=1.0, seed=seed)  # type: ignore[arg-type]
    assert err.value.parameter == "seed"


@pytest.mark.parametrize(
    ("field", "bounds"),
    [("epsilon", privacy.EPSILON_RANGE), ("sensitivity_kw", privacy.SENSITIVITY_KW_RANGE)],
)
def test_spec_accepts_the_ends_of_the_stated_ranges_and_nothing_beyond(
    field: str, bounds: tuple[float, float]
) -> None:
    low, high = bounds
    base = {"epsilon": 1.0, "sensitivity_kw": 1.0}
    for inside in (low, high):
        assert getattr(PrivacySpec(**(base | {field: inside})), field) == inside
    for outside in (low * (1 - 1e-9), high * (1 + 1e-9)):
        with pytest.raises(PrivacyParameterError) as err:
            PrivacySpec(**(base | {field: outside}))
        assert err.value.parameter == field
        assert f"[{low:g}, {high:g}]" in str(err.value)


def test_spec_accepts_delta_from_1e_20_to_just_below_1() -> None:
    low, high = privacy.DELTA_RANGE
    assert (low, high) == (1e-20, 1.0)
    for inside in (low, 0.5, math.nextafter(high, 0.0)):
        assert PrivacySpec(epsilon=0.5, sensitivity_kw=1.0, delta=inside).delta == inside
    for outside in (low * (1 - 1e-9), high):
        with pytest.raises(PrivacyParameterError) as err:
            PrivacySpec(epsilon=0.5, sensitivity_kw=1.0, delta=outside)
        assert err.value.parameter == "delta"


def test_spec_refuses_a_noise_scale_above_the_stated_maximum() -> None:
    # b = sensitivity / epsilon: 1e3 / 1e-6 = 1e9 kW is the largest accepted
    at_max = PrivacySpec(epsilon=1e-6, sensitivity_kw=1e3)
    assert at_max.scale_kw == privacy.MAX_SCALE_KW == 1e9  # exactly, in floating point
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(epsilon=1e-6, sensitivity_kw=1.001e3)
    assert err.value.parameter == "epsilon" and "noise scale" in str(err.value)


_LAPLACE = {"epsilon": 1.0, "sensitivity_kw": 1.0}


@pytest.mark.parametrize(("refused", "message"), [
    (lambda: PrivacySpec(epsilon="0.1", sensitivity_kw=1.0),
     "epsilon: must be a number, got '0.1'"),
    (lambda: PrivacySpec(epsilon=math.nan, sensitivity_kw=1.0),
     "epsilon: must be a finite number, got nan"),
    (lambda: PrivacySpec(epsilon=0.0, sensitivity_kw=1.0),
     "epsilon: must lie in [1e-06, 1000], got 0.0"),
    (lambda: PrivacySpec(epsilon=1.0, sensitivity_kw=2e6),
     "sensitivity_kw: must lie in [1e-06, 1e+06], got 2000000.0"),
    (lambda: PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, delta=1.0),
     "delta: must lie in [1e-20, 1) (strictly below 1), got 1.0"),
    (lambda: PrivacySpec(mechanism="gaussian", epsilon=1.0, sensitivity_kw=1.0),
     "delta: the gaussian mechanism needs a delta strictly between 0 and 1"),
    (lambda: PrivacySpec(mechanism="x", epsilon=1.0, sensitivity_kw=1.0),
     "mechanism: must be one of laplace, gaussian, got 'x'"),
    (lambda: PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, seed=1.5),
     "seed: must be None or a non-negative integer, got 1.5"),
    (lambda: PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, seed=-1),
     "seed: must be a non-negative integer, got -1"),
    (lambda: PrivacySpec(epsilon=1e-6, sensitivity_kw=1.001e3),
     "epsilon: with sensitivity_kw = 1001 kW the noise scale would be 1.001e+09 kW; at most "
     "1e+09 kW is accepted (raise epsilon or lower sensitivity_kw)"),
    (lambda: zcdp_to_epsilon(0.0, 1e-6), "rho: must be a finite number > 0, got 0.0"),
    (lambda: privacy_accounting(PrivacySpec(**_LAPLACE), n_steps=10, t_step_h=-1.0,
                                delta_run=1e-6),
     "t_step_h: must be a finite number > 0, got -1.0"),
    (lambda: release_reference_kw(PrivacySpec(**_LAPLACE), np.ones((2, 3))),
     "pv_kw: must be a 1-D vector (one value per step), got shape (2, 3)"),
    # the first step that is not finite is the one named
    (lambda: release_reference_kw(PrivacySpec(**_LAPLACE), [1.0, 2.0, np.nan, np.inf]),
     "pv_kw: must be finite, step 2 is nan"),
], ids=["epsilon-text", "epsilon-nan", "epsilon-range", "sensitivity-range", "delta-range",
        "gaussian-no-delta", "mechanism", "seed-type", "seed-negative", "scale", "rho",
        "t_step_h", "pv-2-D", "pv-finite"])
def test_each_refusal_names_the_field_and_says_what_is_accepted(
    refused: Callable[[], object], message: str
) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        refused()
    assert str(err.value) == message
    assert err.value.parameter == message.split(":")[0]


def test_accepted_fields_are_stored_as_plain_python_numbers() -> None:
    # numpy scalars and ints come in; the spec keeps the checked float / int, so the JSON of
    # a run and OpenDP's float-typed measurements see exactly the value that was checked
    spec = PrivacySpec(mechanism="gaussian", epsilon=np.float32(0.5), sensitivity_kw=2,
                       delta=np.float64(1e-5), seed=np.int64(3))
    for name, kind, value in (("epsilon", float, 0.5), ("sensitivity_kw", float, 2.0),
                              ("delta", float, 1e-5), ("seed", int, 3)):
        assert type(getattr(spec, name)) is kind, name
        assert getattr(spec, name) == value, name
    assert vars(spec).keys() == {"mechanism", "epsilon", "sensitivity_kw", "delta", "seed"}


def test_seed_zero_is_a_non_negative_seed_and_is_accepted() -> None:
    spec = PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, seed=0)
    assert spec.seed == 0 and spec.seeded
    with pytest.raises(PrivacyParameterError) as err:
        PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, seed=-1)
    assert err.value.parameter == "seed"


def test_pv_that_is_not_numbers_is_refused_as_pv_kw_with_the_reason() -> None:
    with pytest.raises(PrivacyParameterError) as err:
        release_reference_kw(PrivacySpec(**_LAPLACE), ["a", "b"])  # type: ignore[arg-type]
    assert err.value.parameter == "pv_kw"
    assert str(err.value).startswith("pv_kw: must be a vector of numbers [kW]: ")
    assert "'a'" in str(err.value)  # numpy's own reason follows


def test_spec_fields_are_keyword_only_so_no_budget_is_silently_defaulted() -> None:
    with pytest.raises(TypeError):
        PrivacySpec("laplace", 0.1, 1.0)  # type: ignore[call-arg]


# --- scale and labels ---------------------------------------------------------------------


@pytest.mark.parametrize(("epsilon", "sensitivity"), [(0.1, 1.0), (1.0, 2.5), (0.37, 12.0)])
def test_laplace_scale_is_sensitivity_over_epsilon(epsilon: float, sensitivity: float) -> None:
    spec = laplace_spec(epsilon, sensitivity)
    assert spec.scale_kw == sensitivity / epsilon


def test_opendp_laplace_privacy_map_at_sensitivity_is_epsilon() -> None:
    spec = laplace_spec(0.1, 3.0)
    assert opendp_measurement(spec).map(3.0) == pytest.approx(0.1, rel=1e-12)


def test_gaussian_sigma_gives_the_requested_epsilon_at_delta_for_one_release() -> None:
    spec = gaussian_spec(epsilon=0.5, sensitivity_kw=2.0, delta=1e-5)
    accounting = privacy_accounting(spec, n_steps=1, t_step_h=1.0)
    assert accounting.epsilon_per_step <= spec.epsilon * (1 + 1e-9)
    assert accounting.epsilon_per_step == pytest.approx(spec.epsilon, rel=1e-6)
    # zCDP calibration is valid but looser than the classic sqrt(2 ln(1.25/delta)) bound
    classic = 2.0 * math.sqrt(2 * math.log(1.25 / 1e-5)) / 0.5
    assert 0 < spec.scale_kw < classic


def test_default_spec_is_laplace_unseeded_and_labelled_opendp() -> None:
    spec = laplace_spec()
    assert spec.mechanism == "laplace"
    assert not spec.seeded
    assert spec.library.startswith("opendp 0.16")
    assert "make_laplace" in spec.library
    assert "opendp" in gaussian_spec().library and "make_gaussian" in gaussian_spec().library


def test_seeded_spec_is_labelled_not_private() -> None:
    spec = laplace_spec(seed=7)
    assert spec.seeded
    assert "default_rng(7).laplace" in spec.library and "not private" in spec.library
    assert "default_rng(7).normal" in gaussian_spec(seed=7).library


# --- release ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [None, 11])
@pytest.mark.parametrize("make_spec", [laplace_spec, gaussian_spec])
def test_release_reference_equals_pv_minus_noise(
    make_spec: Callable[..., PrivacySpec], seed: int | None
) -> None:
    pv = np.linspace(0.0, 50.0, 432)
    release = release_reference_kw(make_spec(seed=seed), pv)
    assert isinstance(release, NoiseRelease)
    assert release.reference_kw.shape == pv.shape == release.noise_kw.shape
    np.testing.assert_allclose(release.reference_kw, pv - release.noise_kw, rtol=0, atol=1e-12)
    assert np.all(release.noise_kw != 0.0)
    assert release.seeded is (seed is not None)


def test_default_release_is_unseeded_opendp() -> None:
    release = release_reference_kw(laplace_spec(), np.ones(10))
    assert release.seeded is False
    assert "opendp" in release.library


class MeasurementSpy:
    """Wraps a real OpenDP measurement: records what goes in and what comes out."""

    def __init__(self, real: Any, scale: float) -> None:
        self.real, self.scale = real, scale
        self.inputs: list[list[float]] = []
        self.outputs: list[list[float]] = []

    def __call__(self, arg: list[float]) -> Any:
        out = self.real(arg)
        self.inputs.append(list(arg))
        self.outputs.append(list(out))
        return out

    def __getattr__(self, name: str) -> object:
        return getattr(self.real, name)


@pytest.fixture
def opendp_spy(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[MeasurementSpy]]:
    """Every OpenDP Laplace / Gaussian measurement made while the test runs, spied on."""
    made: list[MeasurementSpy] = []
    for name in ("make_laplace", "make_gaussian"):
        real_make = getattr(privacy.dp.m, name)

        def spying_make(
            *args: Any, real_make: Callable[..., Any] = real_make, **kwargs: Any
        ) -> Any:
            real = real_make(*args, **kwargs)
            if not str(args[0]).startswith("VectorDomain"):
                # a scalar carrier (the Gaussian sigma search, the zCDP conversion) is
                # handed to OpenDP's combinators, which need the real Measurement; the
                # release itself always measures a vector
                return real
            spy = MeasurementSpy(real, float(kwargs["scale"]))
            made.append(spy)
            return spy

        monkeypatch.setattr(privacy.dp.m, name, spying_make)
    privacy._cached_measurement.cache_clear()  # measurements made earlier are not spied on
    yield made
    privacy._cached_measurement.cache_clear()  # nor are the spies kept for later tests


@pytest.mark.parametrize("make_spec", [laplace_spec, gaussian_spec])
def test_unseeded_release_is_exactly_what_the_opendp_measurement_returned(
    make_spec: Callable[..., PrivacySpec], opendp_spy: list[MeasurementSpy]
) -> None:
    spec = make_spec()
    pv = np.linspace(0.0, 40.0, 97)
    release = release_reference_kw(spec, pv)
    invoked = [spy for spy in opendp_spy if spy.inputs]
    assert len(invoked) == 1 and len(invoked[0].inputs) == 1, "one OpenDP release per call"
    spy = invoked[0]
    assert spy.scale == spec.scale_kw
    assert spy.inputs[0] == pv.tolist()  # the PV itself goes into the mechanism
    np.testing.assert_array_equal(release.reference_kw, np.array(spy.outputs[0]))
    np.testing.assert_array_equal(release.noise_kw, pv - np.array(spy.outputs[0]))
    assert release.seeded is False
    assert release.library == f"opendp {metadata.version('opendp')} make_{spec.mechanism}"


@pytest.mark.parametrize("make_spec", [laplace_spec, gaussian_spec])
def test_seeded_release_never_invokes_opendp_and_says_numpy(
    make_spec: Callable[..., PrivacySpec], opendp_spy: list[MeasurementSpy]
) -> None:
    spec = make_spec(seed=3)
    release = release_reference_kw(spec, np.ones(20))
    assert all(not spy.inputs for spy in opendp_spy)
    assert release.seeded is True
    assert release.library.startswith(f"numpy {np.__version__} default_rng(3).")
    assert release.library.endswith("(reproducible, not private)")


@pytest.mark.parametrize(("make_spec", "draw"), [(laplace_spec, "laplace"),
                                                 (gaussian_spec, "normal")])
def test_a_seeded_release_names_the_numpy_draw_of_its_own_mechanism(
    make_spec: Callable[..., PrivacySpec], draw: str
) -> None:
    # the label is set by the path that drew the noise, not copied from the spec
    release = release_reference_kw(make_spec(seed=3), np.ones(4))
    assert release.library == (
        f"numpy {np.__version__} default_rng(3).{draw} (reproducible, not private)")


def test_default_release_differs_between_calls() -> None:
    spec = laplace_spec()
    first = release_reference_kw(spec, np.zeros(50)).noise_kw
    second = release_reference_kw(spec, np.zeros(50)).noise_kw
    assert not np.array_equal(first, second)


def test_seeded_release_is_reproducible_and_seed_dependent() -> None:
    pv = np.full(100, 20.0)
    a = release_reference_kw(laplace_spec(seed=42), pv)
    b = release_reference_kw(laplace_spec(seed=42), pv)
    c = release_reference_kw(laplace_spec(seed=43), pv)
    assert a.seeded and "not private" in a.library
    np.testing.assert_array_equal(a.noise_kw, b.noise_kw)
    np.testing.assert_array_equal(a.reference_kw, b.reference_kw)
    assert not np.array_equal(a.noise_kw, c.noise_kw)


def test_release_arrays_are_read_only() -> None:
    release = release_reference_kw(laplace_spec(seed=1), np.ones(3))
    with pytest.raises(ValueError):
        release.reference_kw[0] = 0.0
    with pytest.raises(ValueError):
        release.noise_kw[0] = 0.0


@pytest.mark.parametrize(
    "pv",
    [np.ones((2, 3)), np.float64(3.0), np.array([1.0, np.nan]), [1.0, math.inf], ["a", "b"]],
    ids=["2-D", "scalar", "nan", "inf", "text"],
)
def test_release_rejects_pv_that_is_not_a_finite_vector(pv: object) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        release_reference_kw(laplace_spec(), pv)  # type: ignore[arg-type]
    assert err.value.parameter == "pv_kw"


def test_release_of_empty_vector_is_empty() -> None:
    release = release_reference_kw(laplace_spec(), np.empty(0))
    assert release.reference_kw.shape == (0,) and release.noise_kw.shape == (0,)
    assert release.seeded is False and release.library.startswith("opendp ")


@pytest.mark.parametrize("make_spec", [laplace_spec, gaussian_spec])
def test_an_unseeded_release_of_one_step_is_one_noisy_value(
    make_spec: Callable[..., PrivacySpec]
) -> None:
    release = release_reference_kw(make_spec(), [5.0])
    assert release.reference_kw.shape == release.noise_kw.shape == (1,)
    assert release.noise_kw[0] != 0.0
    assert release.reference_kw[0] == pytest.approx(5.0 - release.noise_kw[0], abs=1e-12)


def test_sample_noise_has_requested_length_and_rejects_negative_n() -> None:
    assert sample_noise_kw(laplace_spec(), 17).shape == (17,)
    with pytest.raises(PrivacyParameterError) as err:
        sample_noise_kw(laplace_spec(), -1)
    assert err.value.parameter == "n"


def test_sample_noise_of_zero_draws_is_empty_and_n_must_be_a_non_negative_integer() -> None:
    assert sample_noise_kw(laplace_spec(), 0).shape == (0,)
    assert sample_noise_kw(laplace_spec(seed=1), 0).shape == (0,)
    for n in (-1, True, 1.5, "3"):
        with pytest.raises(PrivacyParameterError, match="non-negative integer") as err:
            sample_noise_kw(laplace_spec(), n)  # type: ignore[arg-type]
        assert err.value.parameter == "n"


def test_seeded_sample_noise_matches_seeded_release_noise() -> None:
    spec = laplace_spec(seed=5)
    pv = np.linspace(1.0, 9.0, 64)
    np.testing.assert_allclose(
        sample_noise_kw(spec, 64), release_reference_kw(spec, pv).noise_kw, rtol=0, atol=1e-12
    )


# --- distribution (KS) --------------------------------------------------------------------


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


# --- privacy loss on neighbouring inputs --------------------------------------------------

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


# --- accounting ---------------------------------------------------------------------------


def test_accounting_reproduces_the_domain_example() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=432, t_step_h=10 / 60)
    assert acc.epsilon_per_step == pytest.approx(0.1)
    assert acc.epsilon_per_hour == pytest.approx(0.6)
    assert acc.epsilon_per_day == pytest.approx(14.4)
    assert acc.epsilon_run_pure == pytest.approx(43.2)
    assert 10.0 < acc.epsilon_run_approx < 12.5
    assert acc.delta_run_approx == 1e-6
    assert acc.delta_per_step is None
    assert (acc.steps, acc.steps_per_hour, acc.steps_per_day) == (432, 6, 144)
    assert acc.rho_per_step == pytest.approx(0.005)
    assert acc.rho_run == pytest.approx(432 * 0.005)
    assert "make_zCDP_to_approxDP" in acc.method


def test_accounting_approx_is_below_pure_for_long_runs() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=432, t_step_h=1 / 6)
    assert acc.epsilon_run_pure is not None
    assert acc.epsilon_run_approx < acc.epsilon_run_pure
    assert "(the zCDP figure is the smaller)." in acc.method


def test_accounting_approx_never_exceeds_pure_for_short_runs() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=1, t_step_h=1 / 6)
    assert acc.epsilon_run_pure == pytest.approx(0.1)
    assert acc.epsilon_run_approx == acc.epsilon_run_pure
    assert "minimum" in acc.method
    assert "(basic composition is the smaller here, so it is reported)." in acc.method


def test_accounting_falls_back_to_pure_when_opendp_conversion_overflows() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=1000.0), n_steps=432, t_step_h=1 / 6)
    assert acc.epsilon_run_approx == acc.epsilon_run_pure == pytest.approx(432_000.0)
    assert "(OpenDP's conversion overflowed, so basic composition is reported)." in acc.method


def test_gaussian_sigma_search_survives_budgets_that_overflow_opendp() -> None:
    spec = gaussian_spec(epsilon=1e-4, sensitivity_kw=1000.0, delta=0.5)
    acc = privacy_accounting(spec, n_steps=1, t_step_h=1.0)
    assert acc.epsilon_per_step == pytest.approx(1e-4, rel=1e-6)


@pytest.mark.parametrize(("n_steps", "how"), [
    (1, "a single step"),
    (2, "the 2 steps composed by OpenDP make_composition (rho adds up)"),
    (4096, "the 4096 steps composed by OpenDP make_composition (rho adds up)"),
    (4097, "the 4097 steps composed analytically as 4097 x rho"),
])
def test_the_run_composes_rho_step_by_step_and_the_method_says_how(
    n_steps: int, how: str
) -> None:
    """Laplace at epsilon 1: rho = 1/2 a step, n/2 for the run; OpenDP composes up to
    MAX_OPENDP_COMPOSITION = 4096 steps itself, beyond it rho is added analytically."""
    acc = privacy_accounting(laplace_spec(epsilon=1.0), n_steps, 1 / 6)
    assert acc.rho_per_step == pytest.approx(0.5, rel=1e-12)
    assert acc.rho_run == pytest.approx(n_steps / 2, rel=1e-12)
    assert how in acc.method


def test_accounting_for_15_minute_steps() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.2), n_steps=3 * 96, t_step_h=0.25)
    assert acc.steps_per_hour == 4 and acc.steps_per_day == 96
    assert acc.epsilon_per_hour == pytest.approx(4 * 0.2)
    assert acc.epsilon_per_day == pytest.approx(96 * 0.2)


def test_accounting_for_hourly_steps() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.2), n_steps=72, t_step_h=1.0)
    assert acc.epsilon_per_hour == pytest.approx(0.2)
    assert acc.epsilon_per_day == pytest.approx(24 * 0.2)


def test_accounting_windows_are_capped_by_the_run_length() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=3, t_step_h=1 / 6)
    assert acc.steps_per_hour == 3 and acc.steps_per_day == 3
    assert acc.epsilon_per_day == pytest.approx(acc.epsilon_run_pure)


def test_accounting_counts_a_partial_step_in_a_window() -> None:
    # 7 h steps: a 24 h window can hold 4 step starts (0, 7, 14, 21 h)
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=100, t_step_h=7.0)
    assert acc.steps_per_hour == 1 and acc.steps_per_day == 4


def test_accounting_analytic_composition_matches_opendp_composition(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    spec = laplace_spec(epsilon=0.1)
    by_opendp = privacy_accounting(spec, n_steps=432, t_step_h=1 / 6)
    monkeypatch.setattr(privacy, "MAX_OPENDP_COMPOSITION", 0)
    analytic = privacy_accounting(spec, n_steps=432, t_step_h=1 / 6)
    assert "analytically" in analytic.method
    assert analytic.epsilon_run_approx == pytest.approx(by_opendp.epsilon_run_approx, rel=1e-9)


def test_accounting_is_fast_for_a_year_of_10_minute_steps() -> None:
    acc = privacy_accounting(laplace_spec(epsilon=0.1), n_steps=52_560, t_step_h=1 / 6)
    assert acc.epsilon_run_pure == pytest.approx(5256.0)
    assert acc.epsilon_run_approx < 5256.0


def test_gaussian_accounting_is_finite_and_per_step_matches_spec() -> None:
    spec = gaussian_spec(epsilon=0.5, sensitivity_kw=2.0, delta=1e-5)
    acc = privacy_accounting(spec, n_steps=432, t_step_h=1 / 6)
    assert acc.epsilon_per_step == pytest.approx(spec.epsilon, rel=1e-6)
    assert acc.delta_per_step == 1e-5
    assert acc.epsilon_run_pure is None
    for value in (acc.epsilon_per_hour, acc.epsilon_per_day, acc.epsilon_run_approx):
        assert math.isfinite(value) and value > 0
    assert acc.epsilon_per_hour < acc.epsilon_per_day < acc.epsilon_run_approx
    sigma = spec.scale_kw
    assert acc.rho_per_step == pytest.approx(2.0**2 / (2 * sigma**2))
    assert acc.rho_run == pytest.approx(432 * acc.rho_per_step)


def test_gaussian_hours_days_and_run_beyond_opendps_composition_limit_add_rho() -> None:
    """Half-second steps for one day: 7 200 steps an hour and 172 800 a day, all above
    MAX_OPENDP_COMPOSITION (4 096), so the hour, the day and the run add rho analytically;
    each is converted at delta_run by the conversion checked by hand above."""
    spec = gaussian_spec(epsilon=0.5, sensitivity_kw=2.0, delta=1e-5)
    acc = privacy_accounting(spec, n_steps=172_800, t_step_h=1 / 7200, delta_run=1e-6)
    rho = 2.0**2 / (2 * spec.scale_kw**2)
    assert acc.rho_per_step == pytest.approx(rho)
    assert (acc.steps_per_hour, acc.steps_per_day, acc.steps) == (7200, 172_800, 172_800)
    assert acc.epsilon_per_hour == pytest.approx(zcdp_to_epsilon(7200 * rho, 1e-6))
    assert acc.epsilon_per_day == pytest.approx(zcdp_to_epsilon(172_800 * rho, 1e-6))
    assert acc.epsilon_run_approx == acc.epsilon_per_day
    assert acc.rho_run == pytest.approx(172_800 * rho)
    assert acc.delta_run_approx == 1e-6 and acc.delta_per_step == 1e-5
    assert acc.method.startswith("Gaussian mechanism, sigma = ")
    assert "the 172800 steps composed analytically as 172800 x rho" in acc.method


@pytest.mark.parametrize("make_spec", [laplace_spec, gaussian_spec])
def test_accounting_as_dict_is_strict_json(make_spec: Callable[..., PrivacySpec]) -> None:
    acc = privacy_accounting(make_spec(), n_steps=10, t_step_h=0.5)
    text = json.dumps(acc.as_dict(), allow_nan=False)
    assert json.loads(text)["steps"] == 10


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"n_steps": 0}, "n_steps"),
        ({"n_steps": 2.5}, "n_steps"),
        ({"t_step_h": 0.0}, "t_step_h"),
        ({"t_step_h": -1.0}, "t_step_h"),
        ({"t_step_h": math.nan}, "t_step_h"),
        ({"delta_run": 0.0}, "delta_run"),
        ({"delta_run": 1.0}, "delta_run"),
    ],
)
def test_accounting_rejects_invalid_run_parameters(
    kwargs: dict[str, float], parameter: str
) -> None:
    args: dict[str, float] = {"n_steps": 10, "t_step_h": 1.0, "delta_run": 1e-6} | kwargs
    with pytest.raises(PrivacyParameterError) as err:
        privacy_accounting(laplace_spec(), **args)  # type: ignore[arg-type]
    assert err.value.parameter == parameter


@pytest.mark.parametrize(("rho", "delta", "epsilon"), [
    (0.5, 1e-6, 5.2215344445),     # one Laplace step at epsilon = 1 (rho = 1/2)
    (0.005, 1e-5, 0.3752612357),
    (2.0, 1e-9, 14.1501475539),
])
def test_zcdp_to_epsilon_is_the_canonne_kamath_steinke_conversion(
    rho: float, delta: float, epsilon: float
) -> None:
    """epsilon = min over alpha > 1 of alpha rho + (ln(1/delta) + (alpha - 1) ln(1 - 1/alpha)
    - ln alpha) / (alpha - 1) (Canonne, Kamath & Steinke 2020), minimised by hand (scipy, bounded
    scalar search to 1e-12; the minimising alpha is 5.91, 40.5 and 4.11). It is below
    Bun & Steinke's rho + 2 sqrt(rho ln(1/delta)) (5.757, 0.485, 14.876)."""
    got = zcdp_to_epsilon(rho, delta)
    assert got == pytest.approx(epsilon, rel=1e-9)
    assert got < rho + 2.0 * math.sqrt(rho * math.log(1.0 / delta))


@pytest.mark.parametrize(("rho", "delta", "parameter"), [
    (0.0, 1e-6, "rho"), (-0.5, 1e-6, "rho"), (math.inf, 1e-6, "rho"), (math.nan, 1e-6, "rho"),
    (0.5, 0.0, "delta"), (0.5, 1.0, "delta"), (0.5, math.nan, "delta"),
])
def test_zcdp_to_epsilon_names_the_bad_parameter(
    rho: float, delta: float, parameter: str
) -> None:
    with pytest.raises(PrivacyParameterError) as err:
        zcdp_to_epsilon(rho, delta)
    assert err.value.parameter == parameter


def test_a_vanishing_step_length_counts_every_step_in_the_window() -> None:
    """A step of 5e-324 h (the API accepts any t_step_h > 0) puts the whole run in one
    24-hour window instead of overflowing."""
    spec = PrivacySpec(mechanism="laplace", epsilon=0.1, sensitivity_kw=3.0)
    acc = privacy_accounting(spec, 432, 5e-324)
    assert acc.as_dict()["epsilon_per_day"] == pytest.approx(432 * 0.1)
