"""Injected telemetry faults are seeded (the same seed, the same faults) and happen at the
rates asked for."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.plant.faults import FaultInjector, FaultSpec


def _draws(spec: FaultSpec, steps: int = 200, n: int = 50):
    faults = FaultInjector(spec)
    drops, dups = [], []
    for _ in range(steps):
        drops.append(faults.dropped(n))
        dups.append(faults.duplicated())
    return np.array(drops), np.array(dups)


def test_the_same_seed_gives_the_same_faults_and_another_seed_others():
    a = _draws(FaultSpec(drop_rate=0.05, duplicate_rate=0.2, seed=11))
    b = _draws(FaultSpec(drop_rate=0.05, duplicate_rate=0.2, seed=11))
    c = _draws(FaultSpec(drop_rate=0.05, duplicate_rate=0.2, seed=12))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_the_rates_are_those_asked_for():
    drops, dups = _draws(FaultSpec(drop_rate=0.05, duplicate_rate=0.2, seed=3))
    # 10,000 Bernoulli(0.05) draws: the mean lies within 5 standard errors (0.0022)
    assert abs(drops.mean() - 0.05) < 5 * np.sqrt(0.05 * 0.95 / drops.size)
    assert abs(dups.mean() - 0.2) < 5 * np.sqrt(0.2 * 0.8 / dups.size)


def test_no_faults_drop_nothing_and_duplicate_nothing():
    spec = FaultSpec(seed=1)
    assert spec.none
    drops, dups = _draws(spec, steps=20)
    assert not drops.any() and not dups.any()
    assert not FaultSpec(delay_s=1.0).none


def test_every_reading_drops_at_rate_one():
    drops, dups = _draws(FaultSpec(drop_rate=1.0, duplicate_rate=1.0, seed=1), steps=5)
    assert drops.all() and dups.all()


@pytest.mark.parametrize("kwargs, name", [
    ({"drop_rate": -0.1}, "drop_rate"), ({"drop_rate": 1.5}, "drop_rate"),
    ({"duplicate_rate": float("nan")}, "duplicate_rate"), ({"delay_s": -1.0}, "delay_s"),
    ({"delay_s": float("inf")}, "delay_s"),
])
def test_impossible_fault_settings_are_refused_by_name(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FaultSpec(**kwargs)


def test_shuffling_permutes_the_posts_of_a_step_seeded_and_only_when_asked():
    plain = FaultInjector(FaultSpec(seed=4))
    assert [plain.order(4) for _ in range(3)] == [[0, 1, 2, 3]] * 3
    a = FaultInjector(FaultSpec(shuffle=True, seed=4))
    b = FaultInjector(FaultSpec(shuffle=True, seed=4))
    orders = [a.order(4) for _ in range(20)]
    assert orders == [b.order(4) for _ in range(20)]
    assert all(sorted(o) == [0, 1, 2, 3] for o in orders)
    assert any(o != [0, 1, 2, 3] for o in orders)
    assert not FaultSpec(shuffle=True).none


def test_a_silent_meter_sends_its_rows_before_step_m_only():
    spec = FaultSpec(meter_silent_from=3)
    assert [spec.meter_sent(k) for k in range(5)] == [True, True, True, False, False]
    assert all(FaultSpec().meter_sent(k) for k in range(5))
    assert not spec.none
    with pytest.raises(ValueError, match="meter_silent_from"):
        FaultSpec(meter_silent_from=-1)
