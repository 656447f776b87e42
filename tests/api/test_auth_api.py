"""Authentication and authorization of the API: sessions (cookie, CSRF token, Origin),
API keys (scope, revocation, expiry), organisations (another's objects are 404), the
first-run link and the throttling of failed sign-ins."""

from __future__ import annotations

from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from dpflex.api.app import create_app
from dpflex.api.auth import accounts
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow
from service_support import bearer, create_key, fleet_csv, upload_fleet

PASSWORD = "a long enough password"
ORIGIN = "http://testserver"


@pytest.fixture
def anonymous(settings):
    with TestClient(create_app(settings.model_copy(update={"embedded_worker": False}))) as c:
        yield c


def _sign_in(client, email="op@example.org", password=PASSWORD):
    return client.post("/api/session", json={"email": email, "password": password})


def _user(settings, email="op@example.org", role="operator", org="Local", password=PASSWORD):
    db = Database.from_settings(settings)
    try:
        return accounts.create_user(db, organisation=org, email=email, role=role,
                                    password=password)[0]
    finally:
        db.dispose()


def test_anonymous_requests_get_401_except_health_and_sign_in(anonymous):
    assert anonymous.get("/api/health").status_code == 200
    for method, path in (("GET", "/api/runs"), ("GET", "/api/fleets/1"),
                         ("DELETE", "/api/fleets/1"), ("POST", "/api/runs"),
                         ("GET", "/api/templates/fleet.csv"), ("GET", "/api/session")):
        r = anonymous.request(method, path)
        assert r.status_code == 401, (method, path, r.text)
        assert r.json()["error"] == "AuthenticationError"
        assert r.headers["www-authenticate"].startswith("Bearer")
    assert _sign_in(anonymous, "nobody@example.org").status_code == 401


def test_a_read_key_reads_but_cannot_write(settings, anonymous):
    key = create_key(settings, scope="read")
    assert anonymous.get("/api/fleets", headers=bearer(key)).status_code == 200
    r = upload_fleet(TestClient(anonymous.app, headers=bearer(key)), fleet_csv())
    assert r.status_code == 403 and r.json()["error"] == "PermissionDeniedError"
    assert anonymous.get("/api/fleets", headers=bearer(key)).json() == []


def test_a_revoked_key_is_refused_from_the_next_request(settings, anonymous):
    key = create_key(settings)
    assert anonymous.get("/api/runs", headers=bearer(key)).status_code == 200
    key_id = key.split("_")[1]
    assert anonymous.delete(f"/api/keys/{key_id}", headers=bearer(key)).status_code == 204
    r = anonymous.get("/api/runs", headers=bearer(key))
    assert r.status_code == 401 and "revoked" in r.json()["detail"]


def test_an_expired_key_is_refused(settings, anonymous):
    key = create_key(settings, expires_days=1)
    assert anonymous.get("/api/runs", headers=bearer(key)).status_code == 200
    db = Database.from_settings(settings)
    with db.write() as s:
        s.execute(update(ApiKeyRow).values(expires_at=utcnow() - timedelta(seconds=1)))
    db.dispose()
    r = anonymous.get("/api/runs", headers=bearer(key))
    assert r.status_code == 401 and "expired" in r.json()["detail"]


def test_a_wrong_or_malformed_key_is_refused(settings, anonymous):
    key = create_key(settings)
    key_id, secret = key.split("_", 2)[1:]
    flipped = secret[:-1] + ("A" if secret[-1] != "A" else "B")
    for bad in (f"dpf_{key_id}_{flipped}", f"dpf_{'0' * 12}_{secret}", "dpf_", "x"):
        assert anonymous.get("/api/runs", headers=bearer(bad)).status_code == 401, bad
    assert anonymous.get("/api/runs", headers={"Authorization": key}).status_code == 401


def test_a_key_cannot_be_above_its_users_role(settings, anonymous):
    _user(settings, "viewer@example.org", role="viewer")
    with pytest.raises(Exception, match="cannot be above"):
        create_key(settings, email="viewer@example.org", scope="operate")
    key = create_key(settings, email="viewer@example.org", scope="read")
    viewer = TestClient(anonymous.app, headers=bearer(key))
    assert viewer.post("/api/keys", json={"scope": "read"}).status_code == 403  # keys: admin


def test_another_organisations_objects_answer_404(settings, client):
    fleet_id = upload_fleet(client, fleet_csv()).json()["id"]
    other = TestClient(client.app, headers=bearer(create_key(
        settings, email="admin@other.example", org="Other")))
    for method, path in (("GET", f"/api/fleets/{fleet_id}"),
                         ("GET", f"/api/fleets/{fleet_id}/buildings.csv"),
                         ("DELETE", f"/api/fleets/{fleet_id}")):
        r = other.request(method, path)
        assert r.status_code == 404, (method, path, r.text)
    assert other.get("/api/fleets").json() == []
    assert client.get(f"/api/fleets/{fleet_id}").status_code == 200


def test_sign_in_sets_an_httponly_lax_cookie_and_writes_need_the_csrf_token(settings,
                                                                            anonymous):
    _user(settings)
    r = _sign_in(anonymous)
    assert r.status_code == 200, r.text
    cookie = r.headers["set-cookie"]
    assert "dpflex_session=" in cookie and "HttpOnly" in cookie and "SameSite=lax" in cookie
    assert "Secure" not in cookie  # plain HTTP here
    csrf = r.json()["csrf_token"]
    assert anonymous.get("/api/session").json()["user"]["email"] == "op@example.org"
    files = {"file": ("f.csv", fleet_csv(), "text/csv")}
    no_token = anonymous.post("/api/fleets", files=files, headers={"origin": ORIGIN})
    assert no_token.status_code == 403 and no_token.json()["error"] == "CsrfError"
    foreign = anonymous.post("/api/fleets", files=files,
                             headers={"x-csrf-token": csrf, "origin": "http://evil.example"})
    assert foreign.status_code == 403 and "evil.example" in foreign.json()["detail"]
    no_origin = anonymous.post("/api/fleets", files=files, headers={"x-csrf-token": csrf})
    assert no_origin.status_code == 403
    assert anonymous.get("/api/fleets").json() == []  # nothing stored from a refused write
    ok = anonymous.post("/api/fleets", files=files,
                        headers={"x-csrf-token": csrf, "referer": f"{ORIGIN}/fleets"})
    assert ok.status_code == 201, ok.text


def test_sign_out_ends_the_session_in_the_database(settings, anonymous):
    _user(settings)
    r = _sign_in(anonymous)
    token = anonymous.cookies["dpflex_session"]
    csrf = r.json()["csrf_token"]
    assert anonymous.delete("/api/session", headers={"x-csrf-token": csrf,
                                                     "origin": ORIGIN}).status_code == 204
    again = TestClient(anonymous.app, cookies={"dpflex_session": token})
    assert again.get("/api/session").status_code == 401


def test_unknown_email_and_wrong_password_get_the_same_answer(settings, anonymous):
    _user(settings)
    wrong = _sign_in(anonymous, password="not the password at all")
    unknown = _sign_in(anonymous, email="nobody@example.org")
    assert wrong.status_code == unknown.status_code == 401
    assert wrong.json() == unknown.json()


def test_the_first_run_link_signs_in_once(settings, anonymous):
    db = Database.from_settings(settings)
    token = accounts.first_run_link_token(db, settings)
    db.dispose()
    assert token is not None
    r = anonymous.get(f"/api/session/link/{token}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/"
    assert "HttpOnly" in r.headers["set-cookie"]
    me = anonymous.get("/api/session").json()
    assert me["user"]["email"] == accounts.FIRST_ADMIN_EMAIL
    assert me["organisation"]["name"] == "Local" and me["user"]["role"] == "admin"
    fresh = TestClient(anonymous.app)
    assert fresh.get(f"/api/session/link/{token}", follow_redirects=False).status_code == 401


def test_the_first_run_admin_without_a_password_cannot_sign_in_by_password(settings,
                                                                         anonymous):
    db = Database.from_settings(settings)
    assert accounts.first_run_link_token(db, settings) is not None
    db.dispose()
    for password in ("", PASSWORD):
        r = _sign_in(anonymous, accounts.FIRST_ADMIN_EMAIL, password)
        assert r.status_code in (401, 422), r.text
    assert _sign_in(anonymous, accounts.FIRST_ADMIN_EMAIL, PASSWORD).status_code == 401
    assert anonymous.get("/api/session").status_code == 401


def test_no_first_run_link_once_there_are_users(settings):
    _user(settings)
    db = Database.from_settings(settings)
    assert accounts.first_run_link_token(db, settings) is None
    db.dispose()


def test_an_expired_first_run_link_is_refused(settings, anonymous):
    db = Database.from_settings(settings)
    token = accounts.first_run_link_token(db, settings.model_copy(
        update={"signin_link_ttl_h": 1e-9}))
    db.dispose()
    assert token is not None
    assert anonymous.get(f"/api/session/link/{token}",
                         follow_redirects=False).status_code == 401


def test_keys_are_shown_once_and_listed_without_the_secret(settings, client):
    created = client.post("/api/keys", json={"scope": "read", "expires_days": 7})
    assert created.status_code == 201, created.text
    body = created.json()
    assert body["key"].startswith(f"dpf_{body['id']}_") and len(body["key"]) >= 4 + 12 + 1 + 22
    listed = client.get("/api/keys").json()
    assert body["id"] in {k["id"] for k in listed}
    assert all("key" not in k for k in listed)
    assert body["key"] not in client.get("/api/keys").text


def test_a_keys_last_use_is_recorded_and_written_at_most_once_a_minute(settings, anonymous):
    key = create_key(settings)
    key_id = key.split("_")[1]
    client = TestClient(anonymous.app, headers=bearer(key))

    def last_used():
        rows = {k["id"]: k for k in client.get("/api/keys").json()}
        return rows[key_id]["last_used_at"]

    first = last_used()  # this request is the key's first use
    assert first is not None
    assert client.get("/api/runs").status_code == 200
    assert last_used() == first  # within TOUCH_INTERVAL: not written again
    db = Database.from_settings(settings)
    with db.write() as s:
        s.execute(update(ApiKeyRow).values(last_used_at=utcnow() - timedelta(minutes=5)))
    db.dispose()
    assert last_used() > first  # older than a minute: written again
