"""The plant takes a simulated clock's wall origin from the session's ``clock.wall_origin``
(docs/live.md, Time) and works it out from the session's ``now`` only for a server that
does not say it: a told origin wins over the inference, and a told null with a speed is a
clock not started yet, not one to infer."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from dpflex.plant.runner import iso, session_clock

START = datetime(2024, 7, 1, tzinfo=UTC)
WALL = datetime(2026, 12, 24, 19, 0, tzinfo=UTC)


def _doc(**extra):
    return {"start_at": iso(START), "step_minutes": 10, "steps": 144, **extra}


def test_the_told_wall_origin_wins_over_the_sessions_now():
    # the answer was slow: its now (5 min of session time, 5 s at 60x) is read 3 s late
    answered = WALL + timedelta(seconds=8)
    doc = _doc(speed=60.0, now=iso(START + timedelta(minutes=5)),
               clock={"speed": 60.0, "wall_origin": iso(WALL)})
    clock = session_clock(doc, answered)
    assert clock is not None and clock.wall_origin == WALL
    assert clock.wall_of(clock.t(1)) == WALL + timedelta(seconds=10)


def test_a_told_null_origin_with_a_speed_is_a_clock_not_started():
    doc = _doc(speed=60.0, now=iso(START), clock={"speed": 60.0, "wall_origin": None})
    assert session_clock(doc, WALL) is None


def test_a_server_that_does_not_tell_it_has_it_worked_out():
    doc = _doc(speed=60.0, now=iso(START + timedelta(minutes=5)))
    clock = session_clock(doc, WALL + timedelta(seconds=8))
    assert clock is not None and clock.wall_origin == WALL + timedelta(seconds=3)


def test_the_wall_clock_has_no_origin():
    doc = _doc(speed=None, now=iso(WALL), clock={"speed": None, "wall_origin": None})
    clock = session_clock(doc, WALL)
    assert clock is not None and clock.speed is None and clock.wall_origin is None
    assert clock.now(WALL) == WALL
