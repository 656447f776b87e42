"""The plant reads the session's clock from ``GET /api/live/{id}`` (docs/live.md, Time):
s(w) = start_at + (w - w_origin) · speed, the wall origin given or worked out from the
session's now at the instant the server answered."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from dpflex.plant.runner import iso, session_clock

START = datetime(2024, 7, 1, tzinfo=UTC)
WALL = datetime(2026, 12, 24, 19, 0, tzinfo=UTC)


def _doc(**extra):
    return {"start_at": iso(START), "step_minutes": 10, "steps": 144, **extra}


def test_a_simulated_clock_from_its_wall_origin():
    clock = session_clock(_doc(speed=60.0, wall_origin=iso(WALL)))
    assert clock.t(3) == START + timedelta(minutes=30)
    assert clock.wall_of(clock.t(3)) == WALL + timedelta(seconds=30)
    assert clock.now(WALL + timedelta(seconds=1)) == START + timedelta(minutes=1)


def test_the_wall_origin_is_worked_out_from_the_sessions_now_when_not_given():
    now = START + timedelta(minutes=5)  # 5 s of wall time after the origin at 60x
    clock = session_clock(_doc(speed=60.0, now=iso(now)), WALL + timedelta(seconds=5))
    assert clock.wall_origin == WALL
    assert clock.wall_of(clock.t(1)) == WALL + timedelta(seconds=10)


def test_without_a_speed_session_time_is_the_wall_clock():
    clock = session_clock(_doc(speed=None, now=iso(WALL)), WALL)
    assert clock.speed is None and clock.wall_of(clock.t(2)) == clock.t(2)
    assert clock.now(WALL) == WALL


def test_a_simulated_clock_without_origin_nor_now_is_not_known_yet():
    assert session_clock(_doc(speed=60.0)) is None


def test_instants_are_written_in_utc_with_z():
    assert iso(datetime(2024, 7, 1, 14, 0, tzinfo=UTC).astimezone(
        datetime.now().astimezone().tzinfo)) == "2024-07-01T14:00:00Z"
