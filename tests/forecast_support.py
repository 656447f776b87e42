"""Shared helpers of the forecaster tests (tests/core/test_forecast*.py)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from dpflex.core.forecast import StepCalendar


def calendar(n: int, steps_per_day: int = 4, n_history: int = 0) -> StepCalendar:
    """``n`` evenly spaced steps from 2016-07-01 00:00 UTC, ``steps_per_day`` a day, the
    first ``n_history`` of them history."""
    start = datetime(2016, 7, 1, tzinfo=UTC)
    dt_h = 24 / steps_per_day
    return StepCalendar.of([start + timedelta(hours=dt_h * i) for i in range(n)], dt_h,
                           n_history)
