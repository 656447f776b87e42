"""/api/live and the public live link (docs/live.md): a session made, read, switched,
stopped and deleted over HTTP; telemetry in as JSON and CSV, refusals named (422 by field,
or by row and column for CSV; 409 for a changed value); commands paged with ``since``;
steps and status; the decided steps as server-sent events; the public link's page, JSON,
CSV and events. Steps are decided by the service's own function at injected wall
instants (nothing sleeps)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from dpflex.api.database_gate import uses_database
from dpflex.api.live_page import render_live_page
from dpflex.config import Settings
from live_api_support import (
    N_BUILDINGS,
    START,
    database,
    decide_step,
    make_world,
    session_body,
    t,
)
from service_support import InProcessUvicorn, bearer, create_key, migrated_settings


def _create(client: Any, world: dict[str, Any], **extra: Any) -> dict[str, Any]:
    r = client.post("/api/live", json=session_body(world, **extra))
    assert r.status_code == 201, r.text
    return dict(r.json())


def _readings(world: dict[str, Any], k: int = 0, temp: float = 23.0) -> dict[str, Any]:
    return {"buildings": [{"building_id": b, "valid_at": t(k), "temp_indoor_c": temp,
                           "hvac_on": 0} for b in world["building_ids"]]}


def test_a_session_is_made_read_listed_switched_stopped_and_deleted(client):
    world = make_world(client)
    made = client.post("/api/live", json=session_body(world, mode="shadow",
                                                      privacy={"epsilon_per_day": 50.0}))
    assert made.status_code == 201, made.text
    out = made.json()
    sid = out["id"]
    assert made.headers["location"] == f"/api/live/{sid}"
    assert out["status"] == "running" and out["mode"] == "shadow"
    assert out["start_at"] == t(0) and out["steps"] == 6 and out["speed"] == 1.0
    assert out["n_buildings"] == N_BUILDINGS and out["seeded"] is False
    assert out["public_url"].startswith("http://testserver/public/live/")
    assert "public_token" not in out
    # the link is in the answer to the creation only
    got = client.get(f"/api/live/{sid}").json()
    assert got["id"] == sid and got["has_public_link"] is True and "public_url" not in got
    assert [s["id"] for s in client.get("/api/live").json()] == [sid]
    switched = client.patch(f"/api/live/{sid}", json={"mode": "dispatch"})
    assert switched.status_code == 200 and switched.json()["mode"] == "dispatch"
    nothing = client.patch(f"/api/live/{sid}", json={})
    assert nothing.status_code == 422 and nothing.json()["field"] == "body"
    stopped = client.patch(f"/api/live/{sid}", json={"stop": True})
    assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
    again = client.patch(f"/api/live/{sid}", json={"mode": "shadow"})
    assert again.status_code == 409 and again.json()["error"] == "ConflictError"
    assert client.delete(f"/api/live/{sid}").status_code == 204
    gone = client.get(f"/api/live/{sid}")
    assert gone.status_code == 404 and gone.json()["error"] == "NotFoundError"
    actions = [e["action"] for e in client.get("/api/audit").json()]
    assert {"live_session_created", "live_session_changed",
            "live_session_deleted"} <= set(actions)


@pytest.mark.parametrize(("change", "status", "field"), [
    ({"step_minutes": 7}, 422, "step_minutes"),
    ({"fleet_id": 999}, 404, "fleet_id"),
    ({"pv_source_id": 999}, 404, "pv_source_id"),
    ({"control": {"forecast": "perfect"}}, 422, "control.forecast"),
    ({"control": {"controller": "oracle"}}, 422, "control.controller"),
    ({"start_at": "2024-07-01T12:00:00"}, 422, "start_at"),
    ({"start_at": "2024-07-01T12:05:00Z"}, 422, "start_at"),
    ({"clock": {"speed": -1}}, 422, "speed"),
    ({"privacy": {"epsilon_per_day": 1.0, "delta": 0.5}}, 422, "delta"),
    ({"cutoff_offset_s": 400}, 422, "cutoff_offset_s"),
    ({"mode": "loud"}, 422, "mode"),
])
def test_a_bad_session_is_refused_naming_the_field(client, change, status, field):
    world = make_world(client)
    r = client.post("/api/live", json=session_body(world, **change))
    assert r.status_code == status, r.text
    assert r.json()["field"] == field, r.json()
    assert client.get("/api/live").json() == []


def test_another_organisation_sees_none_of_it(client, settings):
    world = make_world(client)
    sid = _create(client, world)["id"]
    other = bearer(create_key(settings, email="admin@other.example", org="Other"))
    for path in (f"/api/live/{sid}", f"/api/live/{sid}/status", f"/api/live/{sid}/commands"):
        assert client.get(path, headers=other).status_code == 404, path
    assert client.get("/api/live", headers=other).json() == []
    r = client.post(f"/api/live/{sid}/telemetry", json=_readings(world), headers=other)
    assert r.status_code == 404


def test_telemetry_as_json_and_csv_with_its_refusals(client):
    world = make_world(client)
    sid = _create(client, world)["id"]
    path = f"/api/live/{sid}/telemetry"
    first, second = world["building_ids"][:2]
    body = {"meter": [{"valid_at": t(0), "pv_kw": 80.0, "temp_outdoor_c": 30.0,
                       "ghi_w_m2": 700.0}],
            "buildings": [{"building_id": first, "valid_at": t(0), "temp_indoor_c": 23.5,
                           "hvac_on": 1}]}
    r = client.post(path, json=body)
    assert r.status_code == 200, r.text
    assert r.json() == {"accepted": 2, "duplicates": 0, "late": 0}
    assert client.post(path, json=body).json() == {"accepted": 0, "duplicates": 2, "late": 0}
    changed = client.post(path, json={"buildings": [{**body["buildings"][0],
                                                     "temp_indoor_c": 24.0}]})
    assert changed.status_code == 409 and first in changed.json()["detail"]
    # a CSV building file, then a meter file (told apart by the header)
    csv = f"valid_at,building_id,temp_indoor_c,hvac_on\n{t(0)},{second},22.0,0\n"
    r = client.post(path, content=csv, headers={"content-type": "text/csv"})
    assert r.status_code == 200 and r.json()["accepted"] == 1, r.text
    meter_csv = f"valid_at,pv_kw,temp_outdoor_c,ghi_w_m2\n{t(0)},80.0,30.0,700.0\n"
    r = client.post(path, content=meter_csv, headers={"content-type": "text/csv"})
    assert r.json() == {"accepted": 0, "duplicates": 1, "late": 0}
    # refusals, each naming where; nothing of a refused request is stored
    third = world["building_ids"][2]
    refusals = [
        ({"content": f"valid_at,building_id,temp_indoor_c,hvac_on\n{t(0)},{third},22,0\n"
                     f"{t(0)},{third},22,3\n", "headers": {"content-type": "text/csv"}},
         {"row": 2, "column": "hvac_on", "error": "InvalidTelemetryError"}),
        ({"content": f"valid_at,building_id,temp_indoor_c\n{t(0)},{third},22\n"
                     f"{t(0)},nobody,22\n", "headers": {"content-type": "text/csv"}},
         {"row": 2, "column": "building_id", "file": "request body (CSV)"}),
        ({"json": {"buildings": [{"building_id": third, "valid_at": t(0),
                                  "temp_indoor_c": 22.0},
                                 {"building_id": third, "valid_at": "2030-01-01T00:00:00Z",
                                  "temp_indoor_c": 22.0}]}},
         {"field": "buildings[1].valid_at", "error": "InvalidParameterError"}),
        ({"json": {"meter": [{"valid_at": "2024-07-01T12:05:00Z", "pv_kw": 1.0,
                              "temp_outdoor_c": 20.0, "ghi_w_m2": 10.0}]}},
         {"field": "meter[0].valid_at"}),
        ({"json": {"buildings": [{"building_id": third, "valid_at": t(0),
                                  "temp_indoor_c": 22.0, "hvac_on": 2}]}},
         {"field": "buildings[0].hvac_on"}),
        ({"content": b'{"buildings": [', "headers": {"content-type": "application/json"}},
         {"field": "body"}),
    ]
    for kwargs, named in refusals:
        r = client.post(path, **kwargs)
        assert r.status_code == 422, (kwargs, r.text)
        assert {k: r.json()[k] for k in named} == named, r.json()
    unsupported = client.post(path, content=b"x", headers={"content-type": "text/plain"})
    assert unsupported.status_code == 415
    # the third building's first reading was in refused requests only: new now
    r = client.post(path, json={"buildings": [{"building_id": third, "valid_at": t(0),
                                               "temp_indoor_c": 22.0}]})
    assert r.json() == {"accepted": 1, "duplicates": 0, "late": 0}


def test_commands_page_with_since_and_steps_and_status_follow_the_decisions(client, settings):
    world = make_world(client)
    sid = _create(client, world)["id"]
    assert client.post(f"/api/live/{sid}/telemetry", json=_readings(world)).status_code == 200
    empty = client.get(f"/api/live/{sid}/commands").json()
    assert empty == {"commands": [], "next_since": 0}
    status = client.get(f"/api/live/{sid}/status").json()
    assert status["next_step"] == 0 and status["steps_decided"] == 0
    db = database(settings)
    try:
        assert decide_step(db, sid, 0) == [(sid, 0)]
        page = client.get(f"/api/live/{sid}/commands", params={"since": 0, "limit": 3}).json()
        assert len(page["commands"]) == 3
        assert page["next_since"] == page["commands"][-1]["seq"]
        rest = client.get(f"/api/live/{sid}/commands",
                          params={"since": page["next_since"]}).json()
        step0 = page["commands"] + rest["commands"]
        assert len(step0) == N_BUILDINGS
        assert sorted(c["building_id"] for c in step0) == sorted(world["building_ids"])
        assert {(c["k"], c["valid_from"]) for c in step0} == {(0, t(0))}
        seqs = [c["seq"] for c in step0]
        assert seqs == sorted(seqs) and len(set(seqs)) == N_BUILDINGS
        after = client.get(f"/api/live/{sid}/commands",
                           params={"since": rest["next_since"]}).json()
        assert after == {"commands": [], "next_since": rest["next_since"]}
        assert decide_step(db, sid, 1) == [(sid, 1)]
        step1 = client.get(f"/api/live/{sid}/commands",
                           params={"since": rest["next_since"]}).json()["commands"]
        assert len(step1) == N_BUILDINGS and {c["k"] for c in step1} == {1}
        assert min(c["seq"] for c in step1) > max(seqs)
    finally:
        db.dispose()
    steps = client.get(f"/api/live/{sid}/steps").json()
    assert [(s["k"], s["status"]) for s in steps] == [(0, "decided"), (1, "decided")]
    assert steps[0]["units_fresh"] == N_BUILDINGS and steps[0]["valid_from"] == t(0)
    status = client.get(f"/api/live/{sid}/status").json()
    assert status["steps_decided"] == 2 and status["units_fresh"] is not None
    bad = client.get(f"/api/live/{sid}/commands", params={"since": -1})
    assert bad.status_code == 422 and bad.json()["field"] == "since"


def test_a_shadow_session_publishes_no_command(client, settings):
    world = make_world(client)
    sid = _create(client, world, mode="shadow")["id"]
    db = database(settings)
    try:
        assert decide_step(db, sid, 0) == [(sid, 0)]
    finally:
        db.dispose()
    assert client.get(f"/api/live/{sid}/commands").json()["commands"] == []
    assert client.get(f"/api/live/{sid}/steps").json()[0]["status"] == "decided"


def test_event_streams_pass_the_database_gate():
    assert not uses_database("/api/live/3/events")
    assert uses_database("/api/live/3") and uses_database("/api/live/3/steps")


# --- over a real server: the event streams and the public link ------------------------


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[Settings, InProcessUvicorn, httpx.Client]]:
    with migrated_settings("sqlite", tmp_path, embedded_worker=False, heartbeat_s=0.0) as s:
        key = create_key(s)
        with InProcessUvicorn(s) as srv, httpx.Client(base_url=srv.url, timeout=60,
                                                      headers=bearer(key)) as c:
            yield s, srv, c


def _events(lines: Iterator[str]) -> Iterator[tuple[str, str | None, dict[str, Any]]]:
    """(event, id, data) of a server-sent event stream."""
    event = event_id = None
    for line in lines:
        if line.startswith("id: "):
            event_id = line.removeprefix("id: ")
        elif line.startswith("event: "):
            event = line.removeprefix("event: ")
        elif line.startswith("data: ") and event is not None:
            yield event, event_id, json.loads(line.removeprefix("data: "))
            event = event_id = None


def test_the_event_stream_sends_each_step_as_it_is_decided(served):
    settings, _, c = served
    world = make_world(c)
    sid = _create(c, world)["id"]
    db = database(settings)
    try:
        with c.stream("GET", f"/api/live/{sid}/events") as r:
            assert r.status_code == 200
            assert r.headers["content-type"].startswith("text/event-stream")
            events = _events(r.iter_lines())
            kind, _, data = next(events)
            assert (kind, data["id"], data["status"], data["steps_decided"]) == (
                "session", sid, "running", 0)
            assert decide_step(db, sid, 0) == [(sid, 0)]
            kind, event_id, data = next(events)
            assert (kind, event_id, data["k"], data["status"]) == ("step", "0", 0, "decided")
            assert decide_step(db, sid, 1) == [(sid, 1)]
            assert next(events)[:2] == ("step", "1")
            assert c.patch(f"/api/live/{sid}", json={"stop": True}).status_code == 200
            assert next(events) == ("end", None, {"id": sid, "status": "stopped"})
            assert list(events) == []
        # a client that comes back after step 0 gets what followed only
        with c.stream("GET", f"/api/live/{sid}/events", headers={"last-event-id": "0"}) as r:
            seen = [(kind, event_id) for kind, event_id, _ in _events(r.iter_lines())]
        assert seen == [("session", None), ("step", "1"), ("end", None)]
    finally:
        db.dispose()


def _numbers(value: object) -> list[float]:
    """Every number in a JSON document."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [float(value)] if isinstance(value, int | float) and not isinstance(value, bool) else []


def test_the_public_link_shows_the_released_reference_and_follows_it(served):
    settings, srv, c = served
    world = make_world(c)
    seeded = _create(c, world)
    assert seeded["public_url"] is None  # a seeded session's noise is not private: no link
    made = _create(c, world, privacy={"epsilon_per_day": 50.0, "delta": 1e-6})
    sid, url = made["id"], made["public_url"]
    assert url.startswith(f"{srv.url}/public/live/")
    token = url.rsplit("/", 1)[1]
    anonymous = httpx.Client(base_url=srv.url, timeout=60)
    meter = {"meter": [{"valid_at": t(0), "pv_kw": 80.0, "temp_outdoor_c": 30.0,
                        "ghi_w_m2": 700.0}]}
    assert c.post(f"/api/live/{sid}/telemetry", json=meter).status_code == 200
    db = database(settings)
    try:
        doc = anonymous.get(f"/public/live/{token}.json")
        assert doc.status_code == 200 and doc.json()["released"] == []
        assert doc.headers["x-robots-tag"].startswith("noindex")
        with anonymous.stream("GET", f"/public/live/{token}/events") as r:
            assert r.status_code == 200 and r.headers["referrer-policy"] == "no-referrer"
            events = _events(r.iter_lines())
            decide_step(db, sid, 0)
            decide_step(db, sid, 1)  # releases r_0 = pv_0 - n_0
            kind, event_id, data = next(events)
            assert (kind, event_id, data["step"], data["timestamp"]) == ("release", "0", 0,
                                                                         t(0))
            released_kw = data["reference_kw"]
            assert c.patch(f"/api/live/{sid}", json={"stop": True}).status_code == 200
            assert next(events) == ("end", None, {"status": "stopped"})
    finally:
        db.dispose()
    doc = anonymous.get(f"/public/live/{token}.json").json()
    assert doc["released"] == [{"timestamp": t(0), "step": 0, "reference_kw": released_kw}]
    assert doc["status"] == "stopped" and doc["start"] == t(0)
    assert doc["privacy"]["epsilon_per_day"] == 50.0
    assert doc["privacy"]["epsilon_per_step"] == pytest.approx(
        doc["privacy"]["sensitivity_kw"] / doc["privacy"]["noise_scale_kw"])
    text = json.dumps(doc)
    assert "pv_kw" not in text and "fleet" not in text
    # the meter's PV (80 kW) is nowhere in it (the released reference may come close to it)
    assert 80.0 not in _numbers(doc)
    csv = anonymous.get(f"/public/live/{token}.csv")
    assert csv.text.splitlines() == ["timestamp,step,reference_kw",
                                     f"{t(0)},0,{released_kw!r}"]
    page = anonymous.get(f"/public/live/{token}", headers={"accept": "text/html"})
    assert page.status_code == 200 and 'id="release-figure"' in page.text
    assert f'href="/public/live/{token}.csv"' in page.text and "feeder 7" not in page.text
    assert 'http-equiv="refresh"' not in page.text  # stopped: nothing more will come
    again = anonymous.get(f"/public/live/{token}.json",
                          headers={"if-none-match": anonymous.get(
                              f"/public/live/{token}.json").headers["etag"]})
    assert again.status_code == 304
    for path in (f"/public/live/{'x' * 43}", f"/public/live/{'x' * 43}.json",
                 f"/public/live/{'x' * 43}/events", "/public/live/short.csv"):
        assert anonymous.get(path).status_code == 404, path
    wrong = anonymous.get(f"/public/live/{'x' * 43}", headers={"accept": "text/html"})
    assert wrong.status_code == 404 and 'id="live-not-found"' in wrong.text
    assert c.delete(f"/api/live/{sid}").status_code == 204
    assert anonymous.get(f"/public/live/{token}.json").status_code == 404
    anonymous.close()


def test_the_public_page_escapes_what_it_shows():
    page = render_live_page(base="/public/live/tok", facts=[("<b>x</b>", "<script>1</script>")],
                            scope="a & b", figure={"data": [{"name": "</script><img>"}]},
                            released=1, running=True)
    assert "<script>1</script>" not in page and "&lt;script&gt;1&lt;/script&gt;" in page
    assert "&lt;b&gt;x&lt;/b&gt;" in page and "a &amp; b" in page
    assert "</script><img>" not in page and "\\u003c/script\\u003e\\u003cimg\\u003e" in page
    assert 'http-equiv="refresh"' in page and START not in page
