"""The privacy accounting of a run (docs/privacy.md, Accounting): the domain example, the
windows, the composition of rho step by step, the zCDP conversion."""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import pytest

from dpflex.core import privacy
from dpflex.core.errors import PrivacyParameterError
from dpflex.core.privacy import (
    PrivacySpec,
    privacy_accounting,
    zcdp_to_epsilon,
)
from privacy_support import gaussian_spec, laplace_spec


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
