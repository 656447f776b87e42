"""Runs compared on the steps they all share (dpflex.core.shared_steps)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

from dpflex.core.shared_steps import NoSharedStepsError, TrackingSeries, shared_step_tracking

T0 = datetime(2016, 7, 15, tzinfo=UTC)


def _series(n: int, start: datetime, error_kw: list[float]) -> TrackingSeries:
    starts = [start + timedelta(minutes=10 * k) for k in range(n)]
    reference = np.full(n, 50.0)
    return TrackingSeries(step_starts=starts, reference_kw=reference,
                          fleet_power_kw=reference + np.asarray(error_kw),
                          envelope_min_kw=np.zeros(n), envelope_max_kw=np.full(n, 100.0))


def test_a_longer_run_is_judged_only_on_the_steps_the_shorter_one_has() -> None:
    short = _series(3, T0, [1.0, -1.0, 1.0])
    long = _series(6, T0, [2.0, 2.0, 2.0, 40.0, 40.0, 40.0])
    shared = shared_step_tracking([long, short])
    assert shared.steps == 3 and shared.steps_of_run == [6, 3]
    assert not shared.all_steps_shared
    assert shared.rmse_all_kw == pytest.approx([2.0, 1.0])
    assert shared.first_step == T0 and shared.last_step == T0 + timedelta(minutes=20)


def test_instants_written_with_another_utc_offset_line_up() -> None:
    east = timezone(timedelta(hours=2))
    a = _series(4, T0, [3.0, 3.0, 0.0, 0.0])
    b = _series(4, (T0 + timedelta(minutes=20)).astimezone(east), [4.0, 4.0, 4.0, 4.0])
    shared = shared_step_tracking([a, b])
    assert shared.steps == 2
    assert shared.rmse_all_kw == pytest.approx([0.0, 4.0])


def test_only_steps_with_the_reference_inside_a_runs_envelope_count_inside() -> None:
    run = _series(4, T0, [1.0, 1.0, 5.0, 5.0])
    narrow = TrackingSeries(step_starts=run.step_starts, reference_kw=run.reference_kw,
                            fleet_power_kw=run.fleet_power_kw,
                            envelope_min_kw=np.array([0.0, 0.0, 60.0, 60.0]),
                            envelope_max_kw=np.full(4, 100.0))
    shared = shared_step_tracking([narrow, run])
    assert shared.rmse_inside_envelope_kw[0] == pytest.approx(1.0)
    assert shared.steps_inside_envelope == [2, 4]


def test_runs_of_other_days_cannot_be_compared() -> None:
    with pytest.raises(NoSharedStepsError):
        shared_step_tracking([_series(3, T0, [0.0] * 3),
                              _series(3, T0 + timedelta(days=1), [0.0] * 3)])
    with pytest.raises(NoSharedStepsError):
        shared_step_tracking([])
