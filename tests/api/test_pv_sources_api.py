"""/api/pv-sources: an admin declares sources and their sensitivity (others read them,
403 on a change), fields are range-checked (422 naming the field), a name is unique (409),
the sensitivity can be raised but not lowered while releases exist (409 naming
sensitivity_kw), every change is audited; an upload joins the named source (multipart or
JSON) or the default one, and another organisation's source is not found (404 naming
pv_source_id)."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from release_support import set_budget, succeeded_run, upload_inputs
from service_support import bearer, create_key, profile_csv


def _source(client, **body):
    return client.post("/api/pv-sources", json=body)


def _audit(client, action):
    return [e for e in client.get("/api/audit").json() if e["action"] == action]


def test_an_admin_declares_sources_and_others_only_read_them(client, settings):
    listed = client.get("/api/pv-sources").json()
    assert [(s["name"], s["is_default"], s["sensitivity_kw"]) for s in listed] == [
        ("Default", True, None)]
    made = _source(client, name="Roof A", sensitivity_kw=4.5, latitude=39.74, longitude=-105.18)
    assert made.status_code == 201, made.text
    body = made.json()
    assert body["sensitivity_kw"] == 4.5 and body["releasable"] is True
    assert client.get(f"/api/pv-sources/{body['id']}").json() == body
    assert _audit(client, "pv_source_created")[0]["detail"]["sensitivity_kw"] == 4.5
    app = create_app(settings.model_copy(update={"embedded_worker": False}))
    for role in ("operator", "viewer"):
        key = create_key(settings, email=f"{role}@example.org", role=role)
        with TestClient(app, headers=bearer(key)) as other:
            assert other.get("/api/pv-sources").status_code == 200
            assert _source(other, name="Mine", sensitivity_kw=1.0).status_code == 403
            patch = other.patch(f"/api/pv-sources/{body['id']}", json={"sensitivity_kw": 0.1})
            assert patch.status_code == 403
    outsider = create_key(settings, email="admin@other.example", org="Other")
    with TestClient(app, headers=bearer(outsider)) as other:
        assert other.get(f"/api/pv-sources/{body['id']}").status_code == 404
        assert other.patch(f"/api/pv-sources/{body['id']}",
                           json={"sensitivity_kw": 9.0}).status_code == 404
        assert [s["name"] for s in other.get("/api/pv-sources").json()] == ["Default"]
    assert client.get(f"/api/pv-sources/{body['id']}").json()["sensitivity_kw"] == 4.5


@pytest.mark.parametrize(("body", "field"), [
    ({"name": "x", "sensitivity_kw": 0}, "sensitivity_kw"),
    ({"name": "x", "sensitivity_kw": -1}, "sensitivity_kw"),
    ({"name": "x", "sensitivity_kw": 1e7}, "sensitivity_kw"),
    ({"name": "x", "latitude": 91, "longitude": 0}, "latitude"),
    ({"name": "x", "latitude": 0, "longitude": -181}, "longitude"),
    ({"name": "x", "latitude": 10}, "longitude"),
    ({"name": "x", "longitude": 10}, "latitude"),
    ({"name": "  "}, "name"),
    ({"name": "x" * 201}, "name"),
])
def test_bad_fields_are_refused_naming_them_and_nothing_is_stored(client, body, field):
    r = _source(client, **body)
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field
    assert len(client.get("/api/pv-sources").json()) == 1
    assert _audit(client, "pv_source_created") == []


def test_a_taken_name_is_a_conflict(client):
    assert _source(client, name="Roof A").status_code == 201
    again = _source(client, name="Roof A", sensitivity_kw=2.0)
    assert again.status_code == 409 and again.json()["field"] == "name"


def test_the_sensitivity_is_raised_freely_but_not_lowered_once_released(client):
    fleet_id, profile_id = upload_inputs(client)  # the default source at 3 kW
    source_id = client.get(f"/api/profiles/{profile_id}").json()["pv_source_id"]
    lowered = client.patch(f"/api/pv-sources/{source_id}", json={"sensitivity_kw": 2.0})
    assert lowered.status_code == 200, lowered.text  # no release yet
    assert client.patch(f"/api/pv-sources/{source_id}",
                        json={"sensitivity_kw": 3.0}).status_code == 200
    set_budget(client, 100.0)
    run = succeeded_run(client, fleet_id, profile_id)
    assert client.post(f"/api/runs/{run}/releases").status_code == 201
    for value in (2.9, None):
        refused = client.patch(f"/api/pv-sources/{source_id}", json={"sensitivity_kw": value})
        assert refused.status_code == 409, refused.text
        assert refused.json()["field"] == "sensitivity_kw"
        assert "3 kW" in refused.json()["detail"]
    raised = client.patch(f"/api/pv-sources/{source_id}", json={"sensitivity_kw": 6.0})
    assert raised.status_code == 200 and raised.json()["releases"] == 1
    # the release's draw now spends twice as much per step as when it was made
    ledger = client.get(f"/api/pv-sources/{source_id}/ledger").json()
    assert ledger["pv_source"]["sensitivity_kw"] == 6.0
    assert ledger["epsilon_basic_max_window"] == pytest.approx(24 * 6.0 / 6.0)
    changes = _audit(client, "pv_source_changed")
    assert [c["detail"]["after"]["sensitivity_kw"] for c in changes] == [6.0, 3.0, 2.0, 3.0]
    moved = client.patch(f"/api/pv-sources/{source_id}", json={"latitude": 1.0})
    assert moved.status_code == 422 and moved.json()["field"] == "longitude"
    # a run claiming less than the raised sensitivity is refused
    r = client.post("/api/runs", json={"fleet_id": fleet_id, "profile_id": profile_id,
                                       "privacy": {"epsilon": 0.5, "sensitivity_kw": 3.0},
                                       "control": {"controller": "greedy"}})
    assert r.status_code == 422 and r.json()["field"] == "privacy.sensitivity_kw"
    assert "6 kW" in r.json()["detail"]


def test_an_upload_joins_the_source_it_names_or_the_default(client, settings):
    roof = _source(client, name="Roof A", sensitivity_kw=2.0).json()["id"]
    default = next(s["id"] for s in client.get("/api/pv-sources").json() if s["is_default"])
    text = profile_csv(3)
    multipart = client.post("/api/profiles", data={"name": "m", "pv_source_id": str(roof)},
                            files={"file": ("p.csv", text, "text/csv")})
    assert multipart.status_code == 201 and multipart.json()["pv_source_id"] == roof
    header, *rows = text.strip().splitlines()
    points = [dict(zip(header.split(","), r.split(","), strict=True)) for r in rows]
    for p in points:
        for k in p:
            if k != "timestamp":
                p[k] = float(p[k])
    as_json = client.post("/api/profiles", content=json.dumps(
        {"name": "j", "pv_source_id": roof, "points": points}),
        headers={"content-type": "application/json"})
    assert as_json.status_code == 201, as_json.text
    assert as_json.json()["pv_source_id"] == roof
    plain = client.post("/api/profiles", files={"file": ("p.csv", text, "text/csv")})
    assert plain.json()["pv_source_id"] == default
    outsider = create_key(settings, email="admin@other.example", org="Other")
    app = create_app(settings.model_copy(update={"embedded_worker": False}))
    with TestClient(app, headers=bearer(outsider)) as other:
        theirs = other.post("/api/profiles", data={"pv_source_id": str(roof)},
                            files={"file": ("p.csv", text, "text/csv")})
        assert theirs.status_code == 404 and theirs.json()["field"] == "pv_source_id"
        assert other.get("/api/profiles").json() == []
    for bad in ("abc", "0", "-3", "1.5"):
        r = client.post("/api/profiles", data={"pv_source_id": bad},
                        files={"file": ("p.csv", text, "text/csv")})
        assert r.status_code == 422 and r.json()["field"] == "pv_source_id", (bad, r.text)
    assert len(client.get("/api/profiles").json()) == 3
