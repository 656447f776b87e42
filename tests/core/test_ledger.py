"""Tests of the privacy budget ledger (docs/privacy.md) against hand-computed values."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dpflex.core.errors import PrivacyBudgetExceededError, PrivacyParameterError
from dpflex.core.ledger import (
    ReleaseSteps,
    check_release,
    data_fingerprint,
    ledger_windows,
    step_spend,
    worst_window,
)
from dpflex.core.privacy import PrivacySpec, privacy_accounting, zcdp_to_epsilon

T0 = datetime(2024, 6, 1, tzinfo=UTC)


def steps(n: int, minutes: float, start: datetime = T0) -> list[datetime]:
    return [start + timedelta(minutes=minutes * k) for k in range(n)]


def release(stamps: list[datetime], epsilon: float, delta: float = 0.0) -> ReleaseSteps:
    return ReleaseSteps(step_starts=stamps, epsilon_per_step=epsilon, delta_per_step=delta)


# --- fingerprint -------------------------------------------------------------------------

def test_the_fingerprint_is_the_same_for_the_same_instants_written_in_another_offset() -> None:
    pv = [0.0, 1.5, 2.25]
    utc = steps(3, 10)
    minus5 = [t.astimezone(timezone(timedelta(hours=-5))) for t in utc]
    assert data_fingerprint(utc, pv) == data_fingerprint(minus5, np.array(pv))
    assert data_fingerprint(utc, [-0.0, 1.5, 2.25]) == data_fingerprint(utc, pv)


def test_the_fingerprint_changes_with_one_pv_value_or_one_instant() -> None:
    pv = [0.0, 1.5, 2.25]
    stamps = steps(3, 10)
    base = data_fingerprint(stamps, pv)
    assert len(base) == 64
    assert data_fingerprint(stamps, [0.0, 1.5, 2.2500000001]) != base
    assert data_fingerprint(steps(3, 10, T0 + timedelta(minutes=1)), pv) != base
    assert data_fingerprint(stamps[:2], pv[:2]) != base


def test_the_fingerprint_refuses_naive_timestamps_and_mismatched_lengths() -> None:
    with pytest.raises(PrivacyParameterError, match="UTC offset"):
        data_fingerprint([datetime(2024, 6, 1)], [1.0])
    with pytest.raises(PrivacyParameterError, match="2 values for 3 timestamps"):
        data_fingerprint(steps(3, 10), [1.0, 2.0])


# --- per-step spend ----------------------------------------------------------------------

def test_a_laplace_step_spends_its_epsilon_and_rho_is_epsilon_squared_over_two() -> None:
    spend = step_spend(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0), delta=1e-6)
    assert spend.mechanism == "laplace"
    assert_allclose(spend.epsilon_per_step, 0.1, rtol=1e-12)
    assert_allclose(spend.rho_per_step, 0.005, rtol=1e-12)
    assert spend.delta_per_step is None


def test_a_gaussian_step_spends_its_rho_converted_at_the_given_delta() -> None:
    spec = PrivacySpec(mechanism="gaussian", epsilon=0.5, sensitivity_kw=2.0, delta=1e-5)
    rho = 2.0 ** 2 / (2 * spec.scale_kw ** 2)  # Delta^2 / (2 sigma^2)
    at_run_delta = step_spend(spec, delta=1e-5)
    assert_allclose(at_run_delta.rho_per_step, rho, rtol=1e-9)
    # at the run's own delta the conversion gives back the run accounting's epsilon
    per_step = privacy_accounting(spec, 1, 1.0).epsilon_per_step
    assert_allclose(at_run_delta.epsilon_per_step, per_step, rtol=1e-9)
    assert at_run_delta.epsilon_per_step <= 0.5 * (1 + 1e-9)
    # a smaller delta costs more epsilon, within the classic rho + 2 sqrt(rho ln 1/delta)
    strict = step_spend(spec, delta=1e-9)
    assert strict.delta_per_step == 1e-9
    assert strict.epsilon_per_step > at_run_delta.epsilon_per_step
    assert strict.epsilon_per_step <= rho + 2 * math.sqrt(rho * math.log(1e9))
    assert_allclose(strict.epsilon_per_step, zcdp_to_epsilon(rho, 1e-9), rtol=1e-9)


def test_step_spend_refuses_a_delta_outside_0_1() -> None:
    with pytest.raises(PrivacyParameterError, match="delta"):
        step_spend(PrivacySpec(epsilon=0.1, sensitivity_kw=1.0), delta=0.0)


# --- windows -----------------------------------------------------------------------------

def test_one_release_of_432_ten_minute_steps_spends_14_4_per_day_at_epsilon_0_1() -> None:
    windows = ledger_windows([release(steps(432, 10), 0.1)])
    assert len(windows.starts) == 432
    assert_allclose(windows.epsilon_max, 14.4, rtol=1e-12)
    assert_allclose(windows.epsilon[0], 14.4, rtol=1e-12)
    assert_allclose(windows.epsilon[-1], 0.1, rtol=1e-12)  # the last window holds one step
    assert_allclose(windows.epsilon[431 - 143], 14.4, rtol=1e-12)
    assert_allclose(windows.epsilon[432 - 143], 14.3, rtol=1e-12)


def test_overlapping_releases_add_up_on_the_steps_they_share() -> None:
    # A: day 1 (steps 0..143) at 0.1; B: steps 72..215 at 0.2. The window [s, s + 24 h)
    # for s = 12 h holds 72 steps of A and all 144 of B: 7.2 + 28.8 = 36.0, the worst.
    a = release(steps(144, 10), 0.1)
    b = release(steps(144, 10, T0 + timedelta(hours=12)), 0.2)
    windows = ledger_windows([a, b])
    assert_allclose(windows.epsilon_max, 36.0, rtol=1e-12)
    assert windows.starts[int(np.argmax(windows.epsilon))] == T0 + timedelta(hours=12)
    assert_allclose(windows.epsilon[0], 14.4 + 14.4, rtol=1e-12)  # s = 0: 144 of A, 72 of B
    worst = worst_window([a], b, epsilon_cap=40.0)
    assert worst.start == T0 + timedelta(hours=12)
    assert worst.end == T0 + timedelta(hours=36)
    assert_allclose([worst.epsilon_spent, worst.epsilon_release, worst.epsilon_after],
                    [7.2, 28.8, 36.0], rtol=1e-12)
    assert_allclose(worst.epsilon_remaining, 40.0 - 7.2, rtol=1e-12)
    assert_allclose(worst.epsilon_remaining_after, 4.0, rtol=1e-9)
    assert worst.fits


def test_steps_of_different_lengths_compose_on_the_instants_they_start() -> None:
    # hourly steps over 48 h at 0.5 (12 per day) and 10-minute steps over the first 6 h
    # at 0.1 (3.6): the window at T0 holds 24 + 36 steps = 15.6; one starting 10 min
    # later loses one 10-minute step (15.5).
    hourly = release(steps(48, 60), 0.5)
    fine = release(steps(36, 10), 0.1)
    windows = ledger_windows([hourly, fine])
    assert_allclose(windows.epsilon_max, 15.6, rtol=1e-12)
    by_start = dict(zip(windows.starts, windows.epsilon.tolist(), strict=True))
    assert_allclose(by_start[T0], 15.6, rtol=1e-12)
    assert_allclose(by_start[T0 + timedelta(minutes=10)], 15.5, rtol=1e-12)
    assert_allclose(by_start[T0 + timedelta(hours=24)], 12.0, rtol=1e-12)
    worst = worst_window([hourly], fine, epsilon_cap=20.0)
    assert worst.start == T0
    assert_allclose([worst.epsilon_spent, worst.epsilon_release], [12.0, 3.6], rtol=1e-12)


def test_a_step_of_one_seventh_hour_counts_168_steps_per_day() -> None:
    stamps = [T0 + timedelta(seconds=round(k * 3600 / 7, 6)) for k in range(400)]
    windows = ledger_windows([release(stamps, 0.01)])
    assert_allclose(windows.epsilon_max, 1.68, rtol=1e-12)
    assert privacy_accounting(PrivacySpec(epsilon=0.01, sensitivity_kw=1.0), 400,
                              1 / 7).steps_per_day == 168


def test_the_same_instant_in_two_offsets_is_one_step_of_the_ledger() -> None:
    a = release(steps(6, 60), 1.0)
    b = release([t.astimezone(timezone(timedelta(hours=2))) for t in steps(6, 60)], 1.0)
    windows = ledger_windows([a, b])
    assert len(windows.starts) == 6
    assert_allclose(windows.epsilon_max, 12.0, rtol=1e-12)


def test_gaussian_deltas_add_up_in_a_window() -> None:
    a = release(steps(24, 60), 0.3, delta=1e-7)
    b = release(steps(24, 60), 0.2)
    worst = worst_window([a], b, epsilon_cap=20.0)
    assert_allclose([worst.epsilon_spent, worst.epsilon_release], [7.2, 4.8], rtol=1e-12)
    assert_allclose(worst.delta_spent, 24e-7, rtol=1e-12)
    assert worst.delta_release == 0.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 100), st.integers(1, 60), st.sampled_from([10, 15, 60]),
                          st.floats(0.01, 2.0)), min_size=1, max_size=4))
def test_the_windows_at_step_starts_find_the_worst_of_all_window_starts(
        spec: list[tuple[int, int, int, float]]) -> None:
    releases = [release(steps(n, minutes, T0 + timedelta(minutes=5 * offset)), eps)
                for offset, n, minutes, eps in spec]
    found = ledger_windows(releases).epsilon_max
    # brute force over every minute as a window start
    masses = [(t, r.epsilon_per_step) for r in releases for t in r.step_starts]
    first = min(t for t, _ in masses)
    best = 0.0
    for minute in range(-24 * 60, 60 * 48):
        s = first + timedelta(minutes=minute)
        best = max(best, math.fsum(e for t, e in masses if s <= t < s + timedelta(hours=24)))
    assert_allclose(found, best, rtol=1e-12)


# --- the cap -----------------------------------------------------------------------------

def test_the_release_that_fits_exactly_is_accepted_and_the_next_is_refused() -> None:
    run = steps(432, 10)
    ledger: list[ReleaseSteps] = []
    for k in range(3):
        window = check_release(ledger, release(run, 0.1), epsilon_cap=43.2)
        assert_allclose(window.epsilon_after, 14.4 * (k + 1), rtol=1e-12)
        ledger.append(release(run, 0.1))
    assert window.fits
    assert_allclose(window.epsilon_remaining_after, 0.0, atol=1e-9)
    with pytest.raises(PrivacyBudgetExceededError) as caught:
        check_release(ledger, release(run, 0.1), epsilon_cap=43.2)
    err = caught.value
    assert err.window_start == T0.isoformat()
    assert err.window_end == (T0 + timedelta(hours=24)).isoformat()
    assert_allclose([err.epsilon_spent, err.epsilon_release, err.epsilon_remaining],
                    [43.2, 14.4, 0.0], atol=1e-9)
    assert "2024-06-01T00:00:00+00:00 to 2024-06-02T00:00:00+00:00" in str(err)
    assert "remains" in str(err)


def test_a_release_over_the_cap_by_a_millionth_is_refused() -> None:
    run = steps(144, 10)
    with pytest.raises(PrivacyBudgetExceededError) as caught:
        check_release([release(run, 0.1)], release(run, 0.1), epsilon_cap=28.8 * (1 - 1e-6))
    assert_allclose(caught.value.epsilon_spent, 14.4, rtol=1e-12)
    assert_allclose(caught.value.epsilon_remaining, 28.8 * (1 - 1e-6) - 14.4, rtol=1e-9)


def test_a_window_over_a_lowered_cap_does_not_block_a_release_on_other_days() -> None:
    day1 = release(steps(144, 10), 0.1)
    day3 = release(steps(144, 10, T0 + timedelta(days=2)), 0.1)
    window = check_release([day1, day1], day3, epsilon_cap=20.0)
    assert window.start == T0 + timedelta(days=2)
    assert window.epsilon_spent == 0.0
    # but a release touching day 1 sees it
    with pytest.raises(PrivacyBudgetExceededError):
        check_release([day1, day1], release(steps(1, 10, T0 + timedelta(hours=23)), 0.1),
                      epsilon_cap=20.0)


def test_a_release_without_a_cap_does_not_fit_and_bad_inputs_are_refused() -> None:
    run = steps(3, 10)
    assert not worst_window([], release(run, 0.1), epsilon_cap=None).fits
    with pytest.raises(PrivacyParameterError, match="epsilon_cap"):
        check_release([], release(run, 0.1), epsilon_cap=0.0)
    with pytest.raises(PrivacyParameterError, match="appears twice"):
        ledger_windows([release([T0, T0], 0.1)])
    with pytest.raises(PrivacyParameterError, match="at least one step"):
        worst_window([], release([], 0.1), epsilon_cap=1.0)
    with pytest.raises(PrivacyParameterError, match="epsilon_per_step"):
        ledger_windows([release(run, math.nan)])
