"""The session clock (docs/live.md, Time): simulated at a speed, or the wall clock."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import pytest

from dpflex.core.errors import InvalidParameterError
from dpflex.core.live.clock import SessionClock, next_boundary

T0 = datetime(2024, 7, 1, 12, 0, tzinfo=UTC)
W0 = datetime(2026, 12, 24, 19, 3, 7, 250000, tzinfo=UTC)


def _speed_60() -> SessionClock:
    return SessionClock(T0, 10, 144, speed=60.0, wall_origin=W0)


def test_at_speed_60_a_wall_second_is_a_session_minute():
    clock = _speed_60()
    assert clock.now(W0) == T0
    assert clock.now(W0 + timedelta(seconds=10)) == T0 + timedelta(minutes=10) == clock.t(1)
    assert clock.now(W0 + timedelta(seconds=1.5)) == T0 + timedelta(seconds=90)
    assert clock.wall_of(clock.t(3)) == W0 + timedelta(seconds=30)
    assert clock.wall_of(clock.cutoff(3, 30)) == W0 + timedelta(seconds=30.5)
    for k in (0, 1, 7, 143):
        assert clock.now(clock.wall_of(clock.t(k))) == clock.t(k)


def test_steps_boundaries_and_cutoffs():
    clock = _speed_60()
    assert clock.t(0) == T0 and clock.t(6) == T0 + timedelta(hours=1)
    assert clock.end_at == T0 + timedelta(days=1)
    assert clock.step_of(T0) == 0
    assert clock.step_of(clock.t(5) - timedelta(microseconds=1)) == 4
    assert clock.step_of(clock.t(5)) == 5
    assert clock.step_of(T0 - timedelta(seconds=1)) == -1
    assert clock.on_boundary(clock.t(9))
    assert not clock.on_boundary(clock.t(9) + timedelta(seconds=1))
    assert clock.cutoff(2, 30) == clock.t(2) + timedelta(seconds=30)
    assert clock.cutoff(2, -300) == clock.t(2) - timedelta(minutes=5)
    with pytest.raises(InvalidParameterError, match="cutoff_offset_s"):
        clock.cutoff(2, 301)
    assert clock.t_step_h == pytest.approx(1 / 6)


def test_the_wall_clock_is_session_time():
    clock = SessionClock(T0, 15, 96)
    w = datetime(2024, 7, 1, 12, 7, 3, tzinfo=UTC)
    assert clock.now(w) == w and clock.wall_of(w) == w
    assert clock.step_of(w) == 0 and clock.step_of(clock.t(1)) == 1
    assert clock.now().tzinfo == UTC
    local = datetime(2024, 7, 1, 14, 7, 3, tzinfo=timezone(timedelta(hours=2)))
    assert clock.now(local) == w  # any offset, returned in UTC
    assert clock.now(local).tzinfo == UTC


def test_start_must_be_aligned_and_the_default_start_is_the_next_boundary():
    with pytest.raises(InvalidParameterError, match="step boundary"):
        SessionClock(T0 + timedelta(minutes=5), 10, 10)
    with pytest.raises(InvalidParameterError, match="timezone-aware"):
        SessionClock(datetime(2024, 7, 1, 12), 10, 10)
    assert next_boundary(datetime(2024, 7, 1, 12, 0, 1, tzinfo=UTC), 10) == \
        datetime(2024, 7, 1, 12, 10, tzinfo=UTC)
    assert next_boundary(T0, 10) == T0
    assert next_boundary(datetime(2024, 7, 1, 23, 59, tzinfo=UTC), 60) == \
        datetime(2024, 7, 2, tzinfo=UTC)


@pytest.mark.parametrize("kwargs", [
    {"step_minutes": 7}, {"step_minutes": 0}, {"step_minutes": 90}, {"steps": 0},
    {"speed": 0.0, "wall_origin": W0}, {"speed": float("inf"), "wall_origin": W0},
    {"speed": 2.0},
])
def test_bad_settings_are_refused_by_name(kwargs):
    args = {"start_at": T0, "step_minutes": 10, "steps": 10} | kwargs
    with pytest.raises(InvalidParameterError):
        SessionClock(**args)
