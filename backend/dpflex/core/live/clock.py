"""A live session's time (docs/live.md, Time).

Session time s(w) = t_origin + (w - w_origin) · speed for a simulated clock (w_origin the
wall instant the session started, t_origin its start t_0), s(w) = w for the wall clock.
Step k spans [t_k, t_k + Δ), t_k = t_0 + kΔ; its cut-off is c_k = t_k + offset. Every
instant is a timezone-aware UTC datetime; arithmetic is in whole microseconds (timedelta).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from ..errors import InvalidParameterError

MINUTES_PER_DAY = 24 * 60
_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def check_step_minutes(step_minutes: object) -> int:
    """``step_minutes``: an integer in [1, 60] that divides a day."""
    if (not isinstance(step_minutes, int) or isinstance(step_minutes, bool)
            or not 1 <= step_minutes <= 60 or MINUTES_PER_DAY % step_minutes):
        raise InvalidParameterError(
            "step_minutes", f"must be a whole number of minutes in [1, 60] that divides a "
            f"day, got {step_minutes!r}")
    return step_minutes


def _utc(parameter: str, instant: datetime) -> datetime:
    if instant.tzinfo is None or instant.utcoffset() is None:
        raise InvalidParameterError(parameter, f"must be timezone-aware (UTC), got {instant!r}")
    return instant.astimezone(UTC)


def next_boundary(instant: datetime, step_minutes: int) -> datetime:
    """The first step boundary (a multiple of Δ since midnight UTC) at or after ``instant``."""
    step = timedelta(minutes=check_step_minutes(step_minutes))
    since = _utc("instant", instant) - _EPOCH
    steps = -(-since // step)  # ceil on whole microseconds
    return _EPOCH + steps * step


@dataclass(frozen=True)
class SessionClock:
    """The session's clock.

    Attributes
    ----------
    start_at : t_0 (UTC, on a step boundary)
    step_minutes : Δ [min]
    steps : K, the planned length [steps]
    speed : s [-] session seconds per wall second; None: the wall clock
    wall_origin : the wall instant the session started (needed with a speed)
    """

    start_at: datetime
    step_minutes: int
    steps: int
    speed: float | None = None
    wall_origin: datetime | None = None

    def __post_init__(self) -> None:
        check_step_minutes(self.step_minutes)
        start = _utc("start_at", self.start_at)
        if next_boundary(start, self.step_minutes) != start:
            raise InvalidParameterError(
                "start_at", f"must be on a {self.step_minutes}-minute step boundary (UTC), "
                f"got {start.isoformat()}")
        object.__setattr__(self, "start_at", start)
        if not isinstance(self.steps, int) or isinstance(self.steps, bool) or self.steps < 1:
            raise InvalidParameterError("steps", f"must be an integer >= 1, got {self.steps!r}")
        if self.speed is not None:
            speed = self.speed
            if (isinstance(speed, bool) or not isinstance(speed, int | float)
                    or not math.isfinite(speed) or speed <= 0):
                raise InvalidParameterError("speed", f"must be a number > 0, got {speed!r}")
            if self.wall_origin is None:
                raise InvalidParameterError("wall_origin", "a simulated clock needs the wall "
                                                           "instant the session started")
            object.__setattr__(self, "speed", float(speed))
        if self.wall_origin is not None:
            object.__setattr__(self, "wall_origin", _utc("wall_origin", self.wall_origin))

    @property
    def step(self) -> timedelta:
        """Δ."""
        return timedelta(minutes=self.step_minutes)

    @property
    def t_step_h(self) -> float:
        """Δ [h]."""
        return self.step_minutes / 60.0

    @property
    def end_at(self) -> datetime:
        """t_K, the end of the last planned step."""
        return self.t(self.steps)

    def now(self, wall: datetime | None = None) -> datetime:
        """Session time at the wall instant ``wall`` (default: now)."""
        w = datetime.now(UTC) if wall is None else _utc("wall", wall)
        if self.speed is None:
            return w
        assert self.wall_origin is not None
        return self.start_at + (w - self.wall_origin) * self.speed

    def wall_of(self, session_instant: datetime) -> datetime:
        """The wall instant at which session time reaches ``session_instant`` (to sleep
        until)."""
        s = _utc("session_instant", session_instant)
        if self.speed is None:
            return s
        assert self.wall_origin is not None
        return self.wall_origin + (s - self.start_at) / self.speed

    def t(self, k: int) -> datetime:
        """t_k = t_0 + kΔ."""
        return self.start_at + k * self.step

    def step_of(self, instant: datetime) -> int:
        """The step k with t_k <= instant < t_{k+1} (negative before t_0, K or more after
        the planned end)."""
        return (_utc("instant", instant) - self.start_at) // self.step

    def on_boundary(self, instant: datetime) -> bool:
        """True when ``instant`` is some t_k."""
        return (_utc("instant", instant) - self.start_at) % self.step == timedelta(0)

    def check_cutoff_offset_s(self, offset_s: float) -> float:
        """``offset_s`` within [-Δ/2, +Δ/2] [s]."""
        half = self.step_minutes * 30.0
        if (isinstance(offset_s, bool) or not isinstance(offset_s, int | float)
                or not math.isfinite(offset_s) or not -half <= offset_s <= half):
            raise InvalidParameterError(
                "cutoff_offset_s", f"must be a number of seconds in [{-half:g}, {half:g}], "
                f"got {offset_s!r}")
        return float(offset_s)

    def cutoff(self, k: int, offset_s: float) -> datetime:
        """c_k = t_k + offset, the instant step k is decided at."""
        return self.t(k) + timedelta(seconds=self.check_cutoff_offset_s(offset_s))
