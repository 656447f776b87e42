"""Starting a scheduled live session now (docs/live.md, Starting a session): t_0 moves to
the step under way when its cut-off is still ahead, else to the next boundary; the
privacy is calibrated and the noise drawn again over the new calendar, exactly as a
session created with that t_0 would have them; the worker begins its steps from there;
a session that has started, ended or runs a simulated clock is refused (ConflictError)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from sqlalchemy import select

from dpflex.core.errors import ConflictError
from dpflex.services import live_sessions as live
from dpflex.services.live_steps import decide_due_steps
from dpflex.storage import live_sessions as repo
from dpflex.storage.models import AuditRow, LiveSessionRow
from live_backend_support import WALL0, create, make_org
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)

ZURICH = (47.4, 8.5)
"""A source whose nights (sun more than 6 degrees down) are public instants."""
NIGHT = datetime(2026, 7, 1, 22, 0, tzinfo=UTC)
"""The scheduled t_0: night at ZURICH (every step of the two hours public)."""
STEPS = 12


def _scheduled(db, org, **extra):  # noqa: F811
    return create(db, org, speed=None, start_at=NIGHT, steps=STEPS, **extra)


def _row(db, sid):  # noqa: F811
    with db.read() as session:
        row = session.get(LiveSessionRow, sid)
        assert row is not None
        session.expunge(row)
        return row


@pytest.mark.parametrize(("now", "step_minutes", "offset_s", "expected"), [
    (datetime(2026, 7, 1, 10, 0, 7, tzinfo=UTC), 10, 30.0, "10:00"),
    (datetime(2026, 7, 1, 10, 0, 0, tzinfo=UTC), 10, 30.0, "10:00"),
    (datetime(2026, 7, 1, 10, 0, 30, tzinfo=UTC), 10, 30.0, "10:10"),
    (datetime(2026, 7, 1, 10, 0, 0, tzinfo=UTC), 10, 0.0, "10:10"),
    (datetime(2026, 7, 1, 10, 4, 0, tzinfo=UTC), 10, 300.0, "10:00"),
    (datetime(2026, 7, 1, 10, 9, 0, tzinfo=UTC), 10, -300.0, "10:20"),
    (datetime(2026, 7, 1, 10, 0, 59, tzinfo=UTC), 1, 30.0, "10:01"),
])
def test_the_start_is_the_first_boundary_whose_cutoff_is_still_ahead(now, step_minutes,
                                                                     offset_s, expected):
    hour, minute = map(int, expected.split(":"))
    assert live.start_instant(now, step_minutes, offset_s) == now.replace(
        hour=hour, minute=minute, second=0)


def test_a_started_session_has_the_calendar_and_noise_of_one_created_then(db):  # noqa: F811
    org = make_org(db, location=ZURICH)
    view = _scheduled(db, org)
    assert view.status == "scheduled" and view.start_at == NIGHT
    assert repo.public_steps(_row(db, view.id)).all()  # at night, every step is public
    started = live.start_session(db, org.org_id, org.user_id, view.id, wall=WALL0)
    t0 = WALL0.replace(second=0)  # 10:00:07: step 10:00's cut-off (10:00:30) is ahead
    assert started.start_at == t0 and started.status == "running" and started.next_step == 0
    # the same seed and settings, created with that t_0: the same draw, bit for bit
    twin = create(db, org, speed=None, start_at=t0, steps=STEPS)
    a, b = _row(db, view.id), _row(db, twin.id)
    assert not repo.public_steps(a).any()  # by day, none is
    np.testing.assert_array_equal(repo.noise_kw(a), repo.noise_kw(b))
    np.testing.assert_array_equal(repo.public_steps(a), repo.public_steps(b))
    assert a.privacy == b.privacy and a.accounting == b.accounting
    assert started.noise_scale_kw == twin.noise_scale_kw
    with db.read() as session:
        audit = session.scalars(select(AuditRow).where(
            AuditRow.action == "live_session_changed")).all()
    assert [e.detail["start_at"] for e in audit] == [t0.isoformat()]
    assert audit[0].detail["start_at_before"] == NIGHT.isoformat()


def test_the_worker_begins_a_session_started_before_the_next_boundary(db):  # noqa: F811
    org = make_org(db)
    view = _scheduled(db, org)
    wall = WALL0 + timedelta(seconds=40)  # 10:00:47: step 10:00's cut-off has passed
    started = live.start_session(db, org.org_id, org.user_id, view.id, wall=wall)
    t0 = datetime(2026, 7, 1, 10, 10, tzinfo=UTC)
    assert started.start_at == t0 and started.status == "scheduled"
    assert decide_due_steps(db, "tests", now=t0 + timedelta(seconds=29)) == []
    assert decide_due_steps(db, "tests", now=t0 + timedelta(seconds=31)) == [(view.id, 0)]
    now = live.get_session(db, org.org_id, view.id, wall=t0 + timedelta(seconds=32))
    assert now.status == "running" and now.steps_decided == 1 and now.next_step == 1
    assert _row(db, view.id).status == "running"


def test_a_session_that_started_ended_or_runs_a_simulated_clock_cannot_start(db):  # noqa: F811
    org = make_org(db)
    view = _scheduled(db, org)
    live.start_session(db, org.org_id, org.user_id, view.id, wall=WALL0)
    noise = repo.noise_kw(_row(db, view.id))
    with pytest.raises(ConflictError, match="is running: it started at 2026-07-01T10:00"):
        live.start_session(db, org.org_id, org.user_id, view.id,
                           wall=WALL0 + timedelta(seconds=1))
    np.testing.assert_array_equal(repo.noise_kw(_row(db, view.id)), noise)
    simulated = create(db, org)
    with pytest.raises(ConflictError, match="simulated clock starts when"):
        live.start_session(db, org.org_id, org.user_id, simulated.id, wall=WALL0)
    stopped = _scheduled(db, org)
    live.update_session(db, org.org_id, org.user_id, stopped.id, stop=True, wall=WALL0)
    with pytest.raises(ConflictError, match="is stopped: it cannot start"):
        live.start_session(db, org.org_id, org.user_id, stopped.id, wall=WALL0)


def test_the_calendar_of_a_session_with_a_step_is_not_moved(db):  # noqa: F811
    org = make_org(db)
    view = _scheduled(db, org)
    live.start_session(db, org.org_id, org.user_id, view.id, wall=WALL0)
    decide_due_steps(db, "tests", now=WALL0 + timedelta(seconds=30))
    row = _row(db, view.id)
    with db.write() as session:  # a start racing the worker's first step
        session.get(LiveSessionRow, view.id).status = "scheduled"
        assert not repo.set_calendar(
            session=session, session_id=view.id, start_at=NIGHT, privacy=row.privacy,
            accounting=row.accounting, noise_kw=repo.noise_kw(row),
            public=repo.public_steps(row))
    assert _row(db, view.id).start_at == WALL0.replace(second=0)
