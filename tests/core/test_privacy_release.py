"""The release of the reference through the mechanism (docs/privacy.md, Mechanisms):
exactly what OpenDP's measurement returned, seeded draws from numpy and labelled so, the
shapes and values accepted."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from importlib import metadata
from typing import Any

import numpy as np
import pytest

from dpflex.core import privacy
from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import (
    NoiseRelease,
    PrivacySpec,
    release_reference_kw,
    sample_noise_kw,
)
from privacy_support import gaussian_spec, laplace_spec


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
