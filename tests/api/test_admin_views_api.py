"""What the admins' pages and the site-time switch read from the API: the audit log
filtered by actor (case-insensitive, literally) and action, paged newest first with its
total in ``X-Total-Count``; each user's newest sign-in; the site's UTC offset of a
profile and of its runs (none once the profile is gone)."""

from __future__ import annotations

from datetime import datetime

from fastapi.testclient import TestClient

from dpflex.services import accounts
from dpflex.storage.database import Database
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

PASSWORD = "a long enough password"


def _user(settings, email, role="operator", org="Local"):
    db = Database.from_settings(settings)
    try:
        return accounts.create_user(db, organisation=org, email=email, role=role,
                                    password=PASSWORD, actor_name="tests")[0]
    finally:
        db.dispose()


def _sign_in(client, email, password=PASSWORD):
    r = client.post("/api/session", json={"email": email, "password": password})
    assert r.status_code == 200, r.text
    return r


def _page(client, **params):
    r = client.get("/api/audit", params=params)
    assert r.status_code == 200, r.text
    return r.json(), int(r.headers["x-total-count"])


def test_the_audit_log_filters_by_actor_and_action_and_pages_newest_first(settings, client):
    for email in ("op@example.org", "a_b@example.org", "axb@example.org"):
        _user(settings, email)
    _, created = _page(client)  # the users' and the test key's creation, audited as "tests"
    anonymous = TestClient(client.app)
    for _ in range(3):
        _sign_in(anonymous, "op@example.org")
    _sign_in(anonymous, "a_b@example.org")
    _sign_in(anonymous, "axb@example.org")
    assert upload_fleet(client, fleet_csv()).status_code == 201

    everything, total = _page(client)
    assert total == len(everything) == created + 6  # five sign-ins and the upload
    assert [e["id"] for e in everything] == sorted((e["id"] for e in everything), reverse=True)

    ops, total = _page(client, actor="OP@Example")  # case-insensitive "contains"
    assert total == 3 and {e["actor"] for e in ops} == {"op@example.org"}
    # an underscore is a character, not SQL's any-one-character
    literal, total = _page(client, actor="a_b@")
    assert total == 1 and literal[0]["actor"] == "a_b@example.org"
    assert _page(client, actor="%")[1] == 0
    via_key, total = _page(client, actor="(key ")
    assert total == 1 and via_key[0]["action"] == "upload"

    both, total = _page(client, action="sign_in", actor="example.org")
    assert total == 5 and {e["action"] for e in both} == {"sign_in"}
    assert _page(client, action="upload", actor="op@")[1] == 0

    first, total_first = _page(client, limit=4, offset=0)
    rest, total_rest = _page(client, limit=4, offset=4)
    assert total_first == total_rest == created + 6
    assert len(first) == 4 and len(rest) == min(4, created + 2)
    assert [e["id"] for e in first + rest] == [e["id"] for e in everything][:len(first + rest)]

    when = datetime.fromisoformat(everything[0]["created_at"])
    assert when.utcoffset() is not None and when.utcoffset().total_seconds() == 0

    assert client.get("/api/audit", params={"actor": ""}).status_code == 422
    signed = _sign_in(anonymous, "op@example.org")  # an operator
    headers = {"x-csrf-token": signed.json()["csrf_token"], "origin": "http://testserver"}
    assert anonymous.get("/api/audit", headers=headers).status_code == 403
    other = TestClient(client.app, headers=bearer(create_key(
        settings, email="boss@other.example", org="Other")))
    assert _page(other, actor="example.org") == ([], 0)


def test_the_users_list_says_when_each_user_last_signed_in(settings, client):
    made = client.post("/api/users", json={"email": "new@example.org", "role": "viewer",
                                           "password": PASSWORD})
    assert made.status_code == 201, made.text
    assert made.json()["last_sign_in_at"] is None
    listed = {u["email"]: u for u in client.get("/api/users").json()}
    assert listed["new@example.org"]["last_sign_in_at"] is None
    created = datetime.fromisoformat(listed["new@example.org"]["created_at"])
    assert created.utcoffset() is not None and created.utcoffset().total_seconds() == 0

    anonymous = TestClient(client.app)
    _sign_in(anonymous, "new@example.org")
    _sign_in(anonymous, "new@example.org")
    assert anonymous.post("/api/session", json={
        "email": "new@example.org", "password": "a wrong password"}).status_code == 401
    sign_ins, _ = _page(client, action="sign_in", actor="new@example.org")
    assert len(sign_ins) == 2
    listed = {u["email"]: u for u in client.get("/api/users").json()}
    # the newest successful sign-in, never the failed one after it
    assert (datetime.fromisoformat(listed["new@example.org"]["last_sign_in_at"])
            == datetime.fromisoformat(sign_ins[0]["created_at"]))
    patched = client.patch(f"/api/users/{made.json()['id']}", json={"role": "operator"})
    assert patched.status_code == 200
    assert patched.json()["last_sign_in_at"] == listed["new@example.org"]["last_sign_in_at"]
    # a user who never signed in with a password (the admin's key) has none
    assert listed["admin@example.org"]["last_sign_in_at"] is None


def test_a_profile_and_its_runs_carry_the_sites_utc_offset(client):
    text = profile_csv()
    assert "-05:00" in text
    chicago = upload_profile(client, text, name="chicago").json()
    berlin = upload_profile(client, text.replace("-05:00", "+02:00"), name="berlin").json()
    assert chicago["utc_offset_minutes"] == -300
    assert berlin["utc_offset_minutes"] == 120
    listed = {p["name"]: p for p in client.get("/api/profiles").json()}
    assert listed["berlin"]["utc_offset_minutes"] == 120

    fleet = upload_fleet(client, fleet_csv()).json()["id"]
    made = client.post("/api/runs", json=run_body(fleet, berlin["id"]))
    assert made.status_code == 202, made.text
    assert made.json()["site_utc_offset_minutes"] == 120
    run = wait_for_status(client, made.json()["id"])
    assert run["site_utc_offset_minutes"] == 120
    other = client.post("/api/runs", json=run_body(fleet, chicago["id"])).json()
    wait_for_status(client, other["id"])
    by_id = {r["id"]: r for r in client.get("/api/runs").json()}
    assert by_id[run["id"]]["site_utc_offset_minutes"] == 120
    assert by_id[other["id"]]["site_utc_offset_minutes"] == -300

    assert client.delete(f"/api/profiles/{berlin['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}").json()["site_utc_offset_minutes"] is None
    by_id = {r["id"]: r for r in client.get("/api/runs").json()}
    assert by_id[run["id"]]["site_utc_offset_minutes"] is None
    assert by_id[other["id"]]["site_utc_offset_minutes"] == -300
