"""A step's decision input, each building's last reading with ``valid_from <= valid_at <=
valid_until`` recorded by the cut-off (``last_building_readings``): the right reading per
building, found by seeking the (session, valid_at) index over the window rather than by
walking every reading the session has recorded so far (whose number grows by the fleet's
size every step, so the recorded_at index would read them all)."""

from __future__ import annotations

from datetime import timedelta
from typing import Any

from dpflex.storage import live_sessions as repo
from live_backend_support import create, make_org, readings_query_plan, t
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)

CUTOFF_S = 30.0
"""The cut-off of the step at t(4) is this long after t(4)."""


def _reading(sid: int, building: str, k: int, *, late: bool = False,
             temp_c: float = 22.0) -> dict[str, Any]:
    """The reading valid at t(k), recorded 5 s later, or (``late``) after the cut-off."""
    recorded_at = (t(4) + timedelta(seconds=CUTOFF_S + 60.0) if late
                   else t(k) + timedelta(seconds=5.0))
    return {"session_id": sid, "building_id": building, "valid_at": t(k),
            "recorded_at": recorded_at,
            "temp_indoor_c": temp_c + k, "hvac_on": k % 2}


def _seed(database) -> tuple[int, list[str]]:
    org = make_org(database, n=4)
    sid = create(database, org).id
    b0, b1, b2, b3 = org.building_ids
    rows = [
        # b0: before the window, two inside, the last inside recorded after the cut-off
        _reading(sid, b0, 1), _reading(sid, b0, 2), _reading(sid, b0, 3),
        _reading(sid, b0, 4, late=True),
        # b1: inside, and one valid after the window (recorded before the cut-off)
        _reading(sid, b1, 3), _reading(sid, b1, 4), _reading(sid, b1, 5),
        # b2: only before the window; b3: only inside, recorded after the cut-off
        _reading(sid, b2, 1), _reading(sid, b3, 2, late=True),
    ]
    with database.write() as session:
        repo.add_building_readings(session=session, rows=rows)
    return sid, [b0, b1, b2, b3]


def _last(database, sid: int) -> dict[str, repo.LastReading]:
    with database.read() as session:
        return repo.last_building_readings(session=session, session_id=sid,
                                           valid_until=t(4), valid_from=t(2),
                                           cutoff=t(4) + timedelta(seconds=CUTOFF_S))


def test_the_last_reading_in_the_window_recorded_by_the_cutoff(db):  # noqa: F811
    sid, (b0, b1, _, _) = _seed(db)
    last = _last(db, sid)
    assert sorted(last) == [b0, b1]  # b2 only before the window, b3 only too late
    assert last[b0].valid_at == t(3)  # t(4) was recorded after the cut-off
    assert last[b0].temp_indoor_c == 22.0 + 3
    assert last[b0].hvac_on == 1
    assert last[b1].valid_at == t(4)  # t(5) is after the window
    assert last[b1].temp_indoor_c == 22.0 + 4
    assert last[b1].hvac_on == 0


def test_sqlite_seeks_the_valid_instant_index(db, backend):  # noqa: F811
    if backend != "sqlite":
        return
    sid, _ = _seed(db)
    plan = readings_query_plan(db, lambda: _last(db, sid))
    assert ("SEARCH live_building_readings USING INDEX ix_live_building_readings_session_valid"
            " (session_id=? AND valid_at>? AND valid_at<?)") in plan, plan
    assert "SCAN" not in plan, plan
    assert "session_recorded" not in plan, plan
