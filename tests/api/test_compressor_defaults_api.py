"""The organisation's compressor defaults (docs/model.md, Compressor protection): read by
everyone, set by admins (``PATCH /api/organisation/compressor-defaults``), range-checked,
audited, and used by a run for the units whose fleet row gives none when its control
says none; the manifest says which applied."""

from __future__ import annotations

import pytest

from dpflex.storage import audit as audit_repo
from dpflex.storage.database import Database
from service_support import (
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

URL = "/api/organisation/compressor-defaults"


def test_none_are_set_at_first_then_an_admin_sets_keeps_and_unsets_them(client, settings):
    first = client.get(URL)
    assert first.status_code == 200, first.text
    body = first.json()
    assert (body["min_on_minutes"], body["min_off_minutes"], body["max_starts_per_hour"]) == (
        None, None, None)
    assert "fleet row" in body["explanation"]
    out = client.patch(URL, json={"min_on_minutes": 20, "min_off_minutes": 10}).json()
    assert (out["min_on_minutes"], out["min_off_minutes"]) == (20.0, 10.0)
    out = client.patch(URL, json={"max_starts_per_hour": 3}).json()  # the others are kept
    assert (out["min_on_minutes"], out["min_off_minutes"], out["max_starts_per_hour"]) == (
        20.0, 10.0, 3.0)
    out = client.patch(URL, json={"min_off_minutes": None}).json()  # null unsets
    assert out["min_off_minutes"] is None and out["min_on_minutes"] == 20.0
    assert client.get(URL).json() == out
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            entries = audit_repo.list_entries(session=s, organisation_id=1, limit=50,
                                              offset=0, action="compressor_defaults_changed")
    finally:
        db.dispose()
    assert len(entries) == 3
    assert entries[0].detail["after"]["min_off_minutes"] is None  # newest first
    assert entries[0].detail["before"]["min_off_minutes"] == 10.0


@pytest.mark.parametrize("bad, field", [
    ({"min_on_minutes": -1}, "min_on_minutes"),
    ({"min_on_minutes": 241}, "min_on_minutes"),
    ({"min_off_minutes": 1e9}, "min_off_minutes"),
    ({"max_starts_per_hour": 0}, "max_starts_per_hour"),
    ({"max_starts_per_hour": 0.5}, "max_starts_per_hour"),
    ({"max_starts_per_hour": 61}, "max_starts_per_hour"),
    ({"colour": "red"}, None),
])
def test_bad_values_are_refused_with_422_naming_the_field_and_change_nothing(client, bad,
                                                                              field):
    client.patch(URL, json={"min_on_minutes": 15})
    r = client.patch(URL, json=bad)
    assert r.status_code == 422, r.text
    if field is not None:
        assert r.json()["field"] == field
    assert client.get(URL).json()["min_on_minutes"] == 15.0


def test_a_reader_sees_them_and_cannot_set_them(client):
    key = client.post("/api/keys", json={"scope": "read"}).json()["key"]
    headers = {"Authorization": f"Bearer {key}"}
    assert client.get(URL, headers=headers).status_code == 200
    r = client.patch(URL, json={"min_on_minutes": 10}, headers=headers)
    assert r.status_code == 403, r.text
    assert client.get(URL).json()["min_on_minutes"] is None


def _run(client, control):
    fleet = upload_fleet(client, fleet_csv(4)).json()["id"]
    profile = upload_profile(client, profile_csv(4, days=1, t_step_min=10)).json()["id"]
    r = client.post("/api/runs", json=run_body(fleet, profile, control=control))
    assert r.status_code == 202, r.text
    done = wait_for_status(client, r.json()["id"])
    assert done["status"] == "succeeded", done
    return client.get(f"/api/runs/{done['id']}/manifest.json").json()["compressor"]


def test_a_run_whose_control_says_none_takes_the_organisations_and_its_own_value_wins(client):
    client.patch(URL, json={"min_on_minutes": 30, "min_off_minutes": 20})
    taken = _run(client, {"controller": "greedy"})
    assert taken["defaults"] == {"min_on_minutes": {"value": 30.0, "source": "organisation"},
                                 "min_off_minutes": {"value": 20.0, "source": "organisation"},
                                 "max_starts_per_hour": {"value": None, "source": "none"}}
    assert taken["min_on_steps_max"] == 3 and taken["min_off_steps_max"] == 2
    own = _run(client, {"controller": "greedy", "min_on_minutes_default": 0,
                        "min_off_minutes_default": 10})
    assert own["defaults"] == {"min_on_minutes": {"value": 0.0, "source": "run control"},
                               "min_off_minutes": {"value": 10.0, "source": "run control"},
                               "max_starts_per_hour": {"value": None, "source": "none"}}
    assert own["min_on_steps_max"] == 0 and own["min_off_steps_max"] == 1
    client.patch(URL, json={"min_on_minutes": None, "min_off_minutes": None,
                            "max_starts_per_hour": 2})
    none = _run(client, {"controller": "greedy"})
    assert none["defaults"]["min_on_minutes"] == {"value": 0.0, "source": "none"}
    assert none["buildings_with_limits"] == 0
    assert none["defaults"]["max_starts_per_hour"] == {"value": 2.0, "source": "organisation"}
    assert none["starts_over_limit"] == 0 and none["max_starts_in_any_hour"] <= 2
