"""Tests of the per-source, per-instant privacy ledger (docs/privacy.md, "Ledger"): which
spends each 24-hour window holds (against brute force over every minute as a window
start), what they compose to (the accountant's PLD and basic figures of exactly that
multiset), and the budget check."""

from __future__ import annotations

import math
from collections import Counter
from datetime import UTC, datetime, timedelta, timezone
from functools import lru_cache

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from dpflex.core.accounting import StepMechanism, basic_epsilon, composed_epsilon
from dpflex.core.errors import PrivacyBudgetExceededError, PrivacyParameterError
from dpflex.core.ledger import (
    PLD_MAX_EPSILON_PER_STEP,
    Composer,
    Spend,
    check_release,
    ledger_windows,
    per_step_epsilon,
    step_mechanism,
    worst_window,
)

T0 = datetime(2024, 6, 1, tzinfo=UTC)
DQ = 1.0
DELTA = 1e-6


def steps(n: int, minutes: float, start: datetime = T0) -> list[datetime]:
    return [start + timedelta(minutes=minutes * k) for k in range(n)]


def draw(stamps: list[datetime], b: float, mechanism: str = "laplace") -> list[Spend]:
    return [Spend(t, mechanism, b) for t in stamps]


def mech(b: float, mechanism: str = "laplace") -> StepMechanism:
    return StepMechanism(mechanism=mechanism, noise_scale_kw=b, sensitivity_kw=DQ)


def composed(counts: dict[float, int]) -> float:
    return _composed(tuple(sorted((b, n) for b, n in counts.items() if n)))


@lru_cache(maxsize=4096)
def _composed(counts: tuple[tuple[float, int], ...]) -> float:
    return composed_epsilon([(mech(b), n) for b, n in counts], DELTA)


def brute_counts(spends: list[Spend], start: datetime) -> Counter[float]:
    end = start + timedelta(hours=24)
    return Counter(s.noise_scale_kw for s in spends if start <= s.instant < end)


def test_one_draw_of_432_ten_minute_steps_holds_144_spends_in_its_fullest_day() -> None:
    spends = draw(steps(432, 10), 10.0)
    windows = ledger_windows(spends, sensitivity_kw=DQ, delta=DELTA)
    assert len(windows.starts) == 432
    assert windows.spends[0] == 144 and windows.spends[-1] == 1
    assert windows.spends[431 - 143] == 144 and windows.spends[432 - 143] == 143
    assert_allclose(windows.epsilon_basic_max, 14.4, rtol=1e-12)
    assert_allclose(windows.epsilon_max, composed({10.0: 144}), rtol=1e-12)
    assert windows.epsilon_max < windows.epsilon_basic_max


def test_spends_compose_as_one_multiset_per_window() -> None:
    # A: day 1 at b = 10 kW; B: from 12 h on at b = 5 kW. The window at 12 h holds 72 of A
    # and all 144 of B, the fullest after B.
    a = draw(steps(144, 10), 10.0)
    b = draw(steps(144, 10, T0 + timedelta(hours=12)), 5.0)
    worst = worst_window(a, b, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=1000.0)
    assert worst.start == T0 + timedelta(hours=12) and worst.end == T0 + timedelta(hours=36)
    assert (worst.spends_before, worst.spends_release) == (72, 144)
    assert_allclose(worst.epsilon_after, composed({10.0: 72, 5.0: 144}), rtol=1e-12)
    assert_allclose(worst.epsilon_spent, composed({10.0: 72}), rtol=1e-12)
    assert_allclose(worst.epsilon_basic_after, 7.2 + 28.8, rtol=1e-12)
    assert worst.fits and worst.epsilon_remaining_after == pytest.approx(
        1000.0 - worst.epsilon_after)


def test_the_same_instant_in_two_offsets_is_one_instant_of_the_ledger() -> None:
    a = draw(steps(6, 60), 2.0)
    b = [Spend(t.astimezone(timezone(timedelta(hours=2))), "laplace", 2.0) for t in steps(6, 60)]
    windows = ledger_windows(a + b, sensitivity_kw=DQ, delta=DELTA)
    assert len(windows.starts) == 6
    assert windows.spends[0] == 12
    assert_allclose(windows.epsilon_basic_max, 6.0, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 100), st.integers(1, 40), st.sampled_from([10, 15, 60]),
                          st.sampled_from([2.0, 5.0, 20.0])), min_size=1, max_size=4))
def test_the_windows_at_instants_hold_the_most_of_any_window_start(
        spec: list[tuple[int, int, int, float]]) -> None:
    spends = [s for offset, n, minutes, b in spec
              for s in draw(steps(n, minutes, T0 + timedelta(minutes=5 * offset)), b)]
    windows = ledger_windows(spends, sensitivity_kw=DQ, delta=DELTA, pld=False)
    first = min(s.instant for s in spends)
    best_n, best_basic = 0, 0.0
    for minute in range(-24 * 60, 60 * 48, 5):
        c = brute_counts(spends, first + timedelta(minutes=minute))
        best_n = max(best_n, sum(c.values()))
        best_basic = max(best_basic, math.fsum(n * DQ / b for b, n in c.items()))
    assert int(windows.spends.max()) == best_n
    assert_allclose(windows.epsilon_basic_max, best_basic, rtol=1e-12)


@settings(max_examples=10, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 60), st.integers(1, 30), st.sampled_from([2.0, 8.0])),
                min_size=1, max_size=3),
       st.tuples(st.integers(0, 60), st.integers(1, 30), st.sampled_from([2.0, 8.0])))
def test_the_worst_window_is_the_worst_of_all_window_starts(
        old: list[tuple[int, int, float]], new: tuple[int, int, float]) -> None:
    existing = [s for o, n, b in old for s in draw(steps(n, 60, T0 + timedelta(hours=o)), b)]
    o, n, b = new
    release = draw(steps(n, 60, T0 + timedelta(hours=o)), b)
    composer = Composer(DQ, DELTA)
    worst = worst_window(existing, release, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=None,
                         composer=composer)
    released = {s.instant for s in release}
    best = 0.0
    for hour in range(-24, 120):
        start = T0 + timedelta(hours=hour)
        if not any(start <= t < start + timedelta(hours=24) for t in released):
            continue
        best = max(best, composed(brute_counts(existing + release, start)))
    assert_allclose(worst.epsilon_after, best, rtol=1e-12)


def test_windows_no_other_window_dominates_are_composed_once_each() -> None:
    # a window holding 24 of b = 2 kW, another 24 of b = 8 kW and one in between with some
    # of each: three undominated multisets, and nothing composed twice
    a = draw(steps(24, 60), 2.0)
    b = draw(steps(24, 60, T0 + timedelta(hours=36)), 8.0)
    release = draw(steps(60, 60), 20.0)
    composer = Composer(DQ, DELTA)
    worst = worst_window(a + b, release, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=None,
                         composer=composer)
    windows_touched = 60
    assert composer.compositions < windows_touched / 2
    assert worst.epsilon_after >= composed({2.0: 24, 20.0: 24})


def test_three_draws_that_fit_exactly_are_accepted_and_a_fourth_is_refused() -> None:
    run = steps(432, 10)
    cap = composed({10.0: 3 * 144})
    ledger: list[Spend] = []
    for k in range(3):
        window = check_release(ledger, draw(run, 10.0), sensitivity_kw=DQ, delta=DELTA,
                               epsilon_cap=cap)
        assert_allclose(window.epsilon_after, composed({10.0: 144 * (k + 1)}), rtol=1e-12)
        ledger += draw(run, 10.0)
    assert window.fits and window.epsilon_remaining_after == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(PrivacyBudgetExceededError) as caught:
        check_release(ledger, draw(run, 10.0), sensitivity_kw=DQ, delta=DELTA, epsilon_cap=cap)
    err = caught.value
    assert err.window_start == T0.isoformat()
    assert err.window_end == (T0 + timedelta(hours=24)).isoformat()
    assert err.epsilon_remaining == 0.0 or err.epsilon_remaining < 1e-9 * cap
    assert "2024-06-01T00:00:00+00:00 to 2024-06-02T00:00:00+00:00" in str(err)
    assert "remains" in str(err)


def test_a_release_over_the_budget_by_a_millionth_is_refused() -> None:
    run = steps(144, 10)
    cap = composed({10.0: 288}) * (1 - 1e-6)
    with pytest.raises(PrivacyBudgetExceededError) as caught:
        check_release(draw(run, 10.0), draw(run, 10.0), sensitivity_kw=DQ, delta=DELTA,
                      epsilon_cap=cap)
    assert_allclose(caught.value.epsilon_spent, composed({10.0: 144}), rtol=1e-12)


def test_a_window_over_a_lowered_budget_does_not_block_a_release_on_other_days() -> None:
    day1 = draw(steps(144, 10), 10.0)
    day3 = draw(steps(144, 10, T0 + timedelta(days=2)), 10.0)
    cap = composed({10.0: 200})
    window = check_release(day1 + day1, day3, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=cap)
    assert window.start == T0 + timedelta(days=2) and window.epsilon_spent == 0.0
    with pytest.raises(PrivacyBudgetExceededError):  # one touching day 1 sees it
        check_release(day1 + day1, draw(steps(1, 10, T0 + timedelta(hours=23)), 10.0),
                      sensitivity_kw=DQ, delta=DELTA, epsilon_cap=cap)


def test_what_a_spend_costs_follows_its_noise_against_the_sources_sensitivity() -> None:
    assert per_step_epsilon("laplace", 6.0, 3.0, DELTA) == 0.5
    gauss = StepMechanism(mechanism="gaussian", noise_scale_kw=4.0, sensitivity_kw=1.0)
    assert_allclose(per_step_epsilon("gaussian", 4.0, 1.0, DELTA),
                    composed_epsilon([(gauss, 1)], DELTA), rtol=1e-12)
    # a larger Delta Q makes the same noise spend more
    spends = draw(steps(24, 60), 6.0)
    small = ledger_windows(spends, sensitivity_kw=3.0, delta=DELTA).epsilon_max
    large = ledger_windows(spends, sensitivity_kw=6.0, delta=DELTA).epsilon_max
    assert large > small
    # a step revealing more than PLD_MAX_EPSILON_PER_STEP is counted by basic composition
    tiny = 1.0 / (2 * PLD_MAX_EPSILON_PER_STEP)
    composer = Composer(DQ, DELTA)
    groups = ((mech(tiny), 24),)
    assert composer.pld(groups) == basic_epsilon(list(groups), DELTA) == 24 / tiny
    assert composer.compositions == 0


def test_bad_inputs_are_refused() -> None:
    run = draw(steps(3, 10), 1.0)
    assert not worst_window([], run, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=None).fits
    with pytest.raises(PrivacyParameterError, match="epsilon_cap"):
        check_release([], run, sensitivity_kw=DQ, delta=DELTA, epsilon_cap=0.0)
    with pytest.raises(PrivacyParameterError, match="at least one instant"):
        worst_window([], [], sensitivity_kw=DQ, delta=DELTA, epsilon_cap=1.0)
    with pytest.raises(PrivacyParameterError, match="UTC offset"):
        ledger_windows([Spend(datetime(2024, 6, 1), "laplace", 1.0)], sensitivity_kw=DQ,
                       delta=DELTA)
    with pytest.raises(PrivacyParameterError, match="noise_scale_kw"):
        step_mechanism("laplace", 0.0, 1.0)
    with pytest.raises(PrivacyParameterError, match="sensitivity_kw"):
        step_mechanism("laplace", 1.0, math.nan)
    with pytest.raises(PrivacyParameterError, match="delta"):
        Composer(1.0, 0.0)
    unset = ledger_windows(run, sensitivity_kw=None, delta=DELTA)
    assert unset.spends[0] == 3 and math.isnan(unset.epsilon_max)
