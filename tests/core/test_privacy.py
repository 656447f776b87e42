"""The privacy settings (docs/privacy.md, Mechanisms): what a spec accepts and refuses,
naming the field; its noise scale and labels."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from dpflex.core import privacy
from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import (
    PrivacySpec,
    opendp_measurement,
    privacy_accounting,
    release_reference_kw,
    zcdp_to_epsilon,
)
from privacy_support import gaussian_spec, laplace_spec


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
    assert vars(spec).keys() == {"mechanism", "epsilon", "sensitivity_kw", "delta", "seed",
                                 "noise_scale_kw", "daily_target"}
    assert spec.noise_scale_kw is None and spec.daily_target is None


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
