"""Looking up stored building readings by (building, valid_at), as ingestion does for
every reading it is given: exactly the keys asked for, found by seeking the unique
(session, building, valid_at) index rather than by walking the session's readings (whose
number grows by the fleet's size every step)."""

from __future__ import annotations

from dpflex.storage import live_sessions as repo
from live_backend_support import create, feed, make_org, readings_query_plan, t
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)


def test_the_keys_asked_for_and_no_other(db):  # noqa: F811
    org = make_org(db, n=3)
    sid = create(db, org).id
    for k in (0, 1):
        feed(db, org, sid, k)
    b0, b1, _ = org.building_ids
    with db.read() as session:
        found = repo.building_readings_at(session=session, session_id=sid,
                                          keys=[(b0, t(0)), (b1, t(1)), ("b-none", t(0))])
    assert sorted(found) == [(b0, t(0)), (b1, t(1))]  # not (b0, t1) nor (b1, t0)
    assert found[(b1, t(1))].temp_indoor_c == 23.0 + 0.1 + 0.2


def test_sqlite_seeks_the_unique_index(db, backend):  # noqa: F811
    if backend != "sqlite":
        return
    org = make_org(db, n=3)
    sid = create(db, org).id
    feed(db, org, sid, 0)
    def lookup() -> None:
        with db.read() as session:
            repo.building_readings_at(session=session, session_id=sid,
                                      keys=[(b, t(0)) for b in org.building_ids])

    plan = readings_query_plan(db, lookup)
    assert "session_id=? AND building_id=? AND valid_at=?" in plan, plan
