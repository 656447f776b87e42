"""/api/live/{id} over HTTP (docs/live.md, Time; Starting a session): the answer says its
clock, ``clock.wall_origin`` the wall instant a simulated clock showed t_0 (null for the
wall clock), which the plant takes as it is; ``PATCH {"start": true}`` starts a
scheduled session now, audited, and a session that has started or ended is refused
(409, saying why)."""

from __future__ import annotations

from datetime import timedelta
from typing import Any

from dpflex.core.live.clock import next_boundary
from dpflex.plant.runner import session_clock
from dpflex.services.live_sessions import start_instant
from dpflex.storage.clock import utcnow
from live_api_support import CUTOFF_OFFSET_S, STEP_MINUTES, database, make_world, session_body
from live_api_support import wall_origin as stored_wall_origin


def _create(client: Any, world: dict[str, Any], **extra: Any) -> dict[str, Any]:
    r = client.post("/api/live", json=session_body(world, **extra))
    assert r.status_code == 201, r.text
    return dict(r.json())


def test_the_answer_says_the_clocks_wall_origin(client, settings):
    world = make_world(client)
    made = _create(client, world)
    db = database(settings)
    try:
        origin = stored_wall_origin(db, made["id"])
    finally:
        db.dispose()
    expected = {"speed": 1.0, "wall_origin": origin.isoformat()}
    got = client.get(f"/api/live/{made['id']}").json()
    assert made["clock"] == expected and got["clock"] == expected
    assert client.get("/api/live").json()[0]["clock"] == expected
    # the plant takes it as it is: nothing worked out from the session's now
    clock = session_clock(got)
    assert clock is not None and clock.wall_origin == origin
    walled = _create(client, world, clock=None, start_at=None)
    assert walled["clock"] == {"speed": None, "wall_origin": None}


def test_a_scheduled_session_starts_now_over_the_api(client):
    world = make_world(client)
    later = next_boundary(utcnow() + timedelta(days=1), STEP_MINUTES)
    made = _create(client, world, clock=None, start_at=later.isoformat())
    assert made["status"] == "scheduled"
    before = utcnow()
    r = client.patch(f"/api/live/{made['id']}", json={"start": True})
    after = utcnow()
    assert r.status_code == 200, r.text
    out = r.json()
    starts = {start_instant(w, STEP_MINUTES, CUTOFF_OFFSET_S).isoformat()
              for w in (before, after)}
    assert out["start_at"] in starts and out["start_at"] != made["start_at"]
    assert out["status"] == ("running" if out["start_at"] <= before.isoformat()
                             else "scheduled")
    assert client.get(f"/api/live/{made['id']}").json()["start_at"] == out["start_at"]
    changes = [e for e in client.get("/api/audit").json()
               if e["action"] == "live_session_changed"]
    assert changes and changes[0]["detail"]["start_at"] == out["start_at"]


def test_start_is_refused_once_a_session_has_started_or_ended(client):
    world = make_world(client)
    running = _create(client, world)  # a simulated clock: running from its creation
    r = client.patch(f"/api/live/{running['id']}", json={"start": True})
    assert r.status_code == 409 and r.json()["error"] == "ConflictError", r.text
    assert "is running: a simulated clock starts when" in r.json()["detail"]
    both = client.patch(f"/api/live/{running['id']}", json={"start": True, "mode": "shadow"})
    assert both.status_code == 422 and both.json()["field"] == "start", both.text
    assert client.patch(f"/api/live/{running['id']}", json={"stop": True}).status_code == 200
    r = client.patch(f"/api/live/{running['id']}", json={"start": True})
    assert r.status_code == 409 and "is stopped: it cannot start" in r.json()["detail"]
