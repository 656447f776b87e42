"""Authentication and authorization of the API: sessions (cookie, CSRF token, Origin),
API keys (scope, revocation, expiry), organisations (another's objects are 404), the
first-run link and the throttling of failed sign-ins."""

from __future__ import annotations

from datetime import datetime, timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from dpflex.api.app import create_app
from dpflex.api.auth.errors import (
    AuthenticationError,
    PermissionDeniedError,
    TooManyAttemptsError,
)
from dpflex.services import accounts
from dpflex.services.audit import Actor
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow, SessionRow, SignInFailureRow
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
                                    password=password, actor_name="tests")[0]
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
    assert wrong.json()["detail"] == "wrong e-mail or password"  # which one, it does not say


def test_the_first_run_link_signs_in_once(settings, anonymous):
    db = Database.from_settings(settings)
    token = accounts.first_run_link_token(db, settings)
    db.dispose()
    assert token is not None
    r = anonymous.get(f"/api/session/link/{token}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/account?welcome=1"
    assert "HttpOnly" in r.headers["set-cookie"]
    me = anonymous.get("/api/session").json()
    assert me["user"]["email"] == accounts.FIRST_ADMIN_EMAIL
    assert me["organisation"]["name"] == "Local" and me["user"]["role"] == "admin"
    fresh = TestClient(anonymous.app)
    assert fresh.get(f"/api/session/link/{token}", follow_redirects=False).status_code == 401
    # a browser opening the used link again gets a page that says so, with a way on
    page = fresh.get(f"/api/session/link/{token}", headers={"accept": "text/html"})
    assert page.status_code == 401 and page.headers["content-type"].startswith("text/html")
    assert "This sign-in link is unknown, used or expired" in page.text
    assert 'href="/sign-in"' in page.text and '"detail"' not in page.text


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


# -- sign-in, sessions, throttle and origin rules, each stated
#    with the clock the code reads (dpflex.storage.clock.utcnow, as imported by the
#    accounts service) set by the test: no wall-clock thresholds

class _Clock:
    """A clock the test moves: what ``utcnow()`` answers in the accounts service."""

    def __init__(self) -> None:
        self.now = utcnow()

    def __call__(self):
        return self.now

    def advance(self, **delta: float) -> None:
        self.now += timedelta(**delta)


@pytest.fixture
def clock(monkeypatch):
    c = _Clock()
    monkeypatch.setattr(accounts, "utcnow", c)
    return c


def _rows(settings, model):
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            return s.scalars(select(model)).all()
    finally:
        db.dispose()


def _csrf_headers(response):
    return {"x-csrf-token": response.json()["csrf_token"], "origin": ORIGIN}


def test_a_session_ends_session_ttl_h_after_sign_in_and_expired_ones_are_deleted(
        settings, clock):
    _user(settings)
    short = settings.model_copy(update={"embedded_worker": False, "session_ttl_h": 2.0})
    with TestClient(create_app(short)) as client:
        start = clock.now
        r = _sign_in(client)
        assert r.status_code == 200, r.text
        assert datetime.fromisoformat(r.json()["expires_at"]) == start + timedelta(hours=2)
        assert f"Max-Age={2 * 3600}" in r.headers["set-cookie"]
        clock.advance(hours=2, microseconds=-1)
        assert client.get("/api/session").status_code == 200
        clock.advance(microseconds=1)  # exactly session_ttl_h after sign-in: ended
        ended = client.get("/api/session")
        assert ended.status_code == 401
        assert ended.json()["detail"] == "your session has expired: sign in again"
        old = {row.id for row in _rows(settings, SessionRow)}
        clock.advance(hours=1)
        assert _sign_in(client).status_code == 200  # a new session deletes expired ones
        rows = _rows(settings, SessionRow)
        assert len(rows) == 1 and rows[0].id not in old
        assert client.get("/api/session").status_code == 200


def test_an_ended_session_is_refused_in_those_words(settings, anonymous):
    user = _user(settings)
    _sign_in(anonymous)
    token = anonymous.cookies["dpflex_session"]
    db = Database.from_settings(settings)
    accounts.end_session(db, token, Actor(organisation_id=user.organisation_id,
                                          user_id=user.id, name="tests"))
    db.dispose()
    r = anonymous.get("/api/session")
    assert r.status_code == 401 and r.json()["detail"] == "your session has ended: sign in again"


def _settings_for_throttle(settings, failures=3, window_s=900.0):
    return settings.model_copy(update={"signin_max_failures": failures,
                                       "signin_window_s": window_s})


def _try(db, settings, email="op@example.org", password=PASSWORD, addr="10.0.0.1"):
    """sign_in's outcome: "ok", "wrong" (AuthenticationError) or the Retry-After [s]."""
    try:
        accounts.sign_in(db, settings, email=email, password=password, client_addr=addr)
    except TooManyAttemptsError as refused:
        return refused.retry_after_s
    except AuthenticationError as wrong:
        assert str(wrong) == "wrong e-mail or password"
        return "wrong"
    return "ok"


def test_retry_after_counts_down_to_when_the_oldest_failure_leaves_the_window(
        settings, clock):
    _user(settings)
    s = _settings_for_throttle(settings)  # 3 failures within 900 s
    db = Database.from_settings(s)
    try:
        start = clock.now
        for _ in range(3):
            assert _try(db, s, password="wrong password here") == "wrong"
            clock.advance(seconds=10)
        clock.now = start + timedelta(seconds=100)
        # the right password too: the first failure leaves the window at start + 900 s
        assert _try(db, s) == 900 - 100 + 1
        clock.now = start + timedelta(seconds=900)
        assert _try(db, s) == 1  # still in the window (counted from start, inclusive)
        clock.now = start + timedelta(seconds=901)
        assert _try(db, s) == "ok"  # 2 failures left in the window
        # failures are kept only while they count: the next failure deletes older ones
        # (the success cleared the account's 3, the address keeps its 3)
        assert len(_rows(s, SignInFailureRow)) == 3
        clock.now = start + timedelta(seconds=2000)
        assert _try(db, s, password="wrong password here") == "wrong"
        assert {row.bucket.split(":")[0] for row in _rows(s, SignInFailureRow)} == {
            "email", "addr"}
        assert len(_rows(s, SignInFailureRow)) == 2
    finally:
        db.dispose()


def test_a_successful_sign_in_clears_the_accounts_failures_not_the_addresss(settings):
    _user(settings)
    s = _settings_for_throttle(settings)
    db = Database.from_settings(s)
    wrong = "wrong password here"
    try:
        assert [_try(db, s, password=wrong) for _ in range(2)] == ["wrong", "wrong"]
        assert _try(db, s) == "ok"  # clears op@example.org's 2 failures, not 10.0.0.1's
        assert _try(db, s, email="guess@example.org", password=wrong) == "wrong"
        assert isinstance(_try(db, s), int)  # 10.0.0.1 has 3 failures: throttled
        assert _try(db, s, password=wrong, addr="10.0.0.2") == "wrong"  # the account: 1
        assert _try(db, s, addr="10.0.0.3") == "ok"
        # an account with failures from several addresses is throttled as one
        for addr in ("10.0.0.4", "10.0.0.5", "10.0.0.6"):
            assert _try(db, s, email="OP@example.org ", password=wrong, addr=addr) == "wrong"
        assert isinstance(_try(db, s, addr="10.0.0.7"), int)
    finally:
        db.dispose()


def test_a_new_password_needs_the_current_one_and_a_user_who_still_exists(settings):
    user = _user(settings)
    db = Database.from_settings(settings)
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name="tests")
    try:
        with pytest.raises(PermissionDeniedError) as wrong:
            accounts.change_password(db, user_id=user.id, current_password="not it at all",
                                     new_password="new password 1", revoke_api_keys=True,
                                     actor=actor)
        assert str(wrong.value) == "the current password is wrong"
        with pytest.raises(PermissionDeniedError):
            accounts.change_password(db, user_id=user.id, current_password=None,
                                     new_password="new password 1", revoke_api_keys=True,
                                     actor=actor)
        with pytest.raises(AuthenticationError) as gone:
            accounts.change_password(db, user_id=user.id + 1000, current_password=PASSWORD,
                                     new_password="new password 1", revoke_api_keys=True,
                                     actor=actor)
        assert str(gone.value) == "the user of this request no longer exists"
    finally:
        db.dispose()


def test_each_first_run_link_replaces_the_unused_one_and_none_comes_once_a_password_is_set(
        settings, anonymous, clock):
    db = Database.from_settings(settings)
    try:
        earlier = accounts.first_run_link_token(db, settings)
        start = clock.now
        token = accounts.first_run_link_token(db, settings)
        assert earlier is not None and token is not None and token != earlier
        refused = anonymous.get(f"/api/session/link/{earlier}", follow_redirects=False)
        assert refused.status_code == 401
        assert refused.json()["detail"] == (
            "this sign-in link is unknown, used or expired; restart `dpflex serve` for a "
            "new one, or sign in with a password")
        clock.now = start + timedelta(hours=settings.signin_link_ttl_h, microseconds=-1)
        signed = anonymous.get(f"/api/session/link/{token}", follow_redirects=False)
        assert signed.status_code == 303
        me = anonymous.get("/api/session").json()
        # the first-run admin has no password yet: the first one needs no current one
        first = anonymous.post("/api/users/me/password", headers=_csrf_headers(
            anonymous.get("/api/session")), json={"new_password": "the first password"})
        assert first.status_code == 200, first.text
        assert me["user"]["email"] == accounts.FIRST_ADMIN_EMAIL
        assert accounts.first_run_link_token(db, settings) is None
        assert _sign_in(anonymous, accounts.FIRST_ADMIN_EMAIL,
                        "the first password").status_code == 200
    finally:
        db.dispose()


def test_a_first_run_link_is_valid_signin_link_ttl_h(settings, anonymous, clock):
    db = Database.from_settings(settings)
    try:
        start = clock.now
        token = accounts.first_run_link_token(db, settings)
        clock.now = start + timedelta(hours=settings.signin_link_ttl_h)
        assert anonymous.get(f"/api/session/link/{token}",
                             follow_redirects=False).status_code == 401
    finally:
        db.dispose()


def test_cookie_writes_need_this_sessions_token_and_our_own_origin_key_writes_neither(
        settings, anonymous):
    _user(settings)
    _user(settings, "other@example.org")
    mine = _sign_in(anonymous).json()["csrf_token"]
    theirs = _sign_in(TestClient(anonymous.app), "other@example.org").json()["csrf_token"]
    needs_token = ("a write with a session cookie needs the session's CSRF token in the "
                   "X-CSRF-Token header (GET /api/session returns it)")
    own = "a write with a session cookie must come from http://testserver, not "

    def write(**headers):  # an operator's write that passes every check answers 404
        r = anonymous.delete("/api/fleets/999", headers=headers)
        return r.status_code, r.json().get("detail")

    assert write(origin=ORIGIN) == (403, needs_token)
    assert write(**{"x-csrf-token": theirs, "origin": ORIGIN}) == (403, needs_token)
    assert write(**{"x-csrf-token": mine[:-1], "origin": ORIGIN}) == (403, needs_token)
    assert write(**{"x-csrf-token": mine}) == (
        403, "a write with a session cookie needs an Origin or Referer header")
    for origin in ("http://evil.example", "https://testserver", "http://testserver:8080",
                   "null"):
        assert write(**{"x-csrf-token": mine, "origin": origin}) == (403, own + origin)
    # Origin: null is refused even with a Referer of our own
    assert write(**{"x-csrf-token": mine, "origin": "null", "referer": f"{ORIGIN}/x"}) == (
        403, own + "null")
    assert write(**{"x-csrf-token": mine, "referer": "http://evil.example/fleets"}) == (
        403, own + "http://evil.example")
    assert write(**{"x-csrf-token": mine, "referer": "/fleets"})[0] == 403
    assert write(**{"x-csrf-token": mine, "origin": ORIGIN})[0] == 404
    assert write(**{"x-csrf-token": mine, "referer": f"{ORIGIN}/fleets?x=1"})[0] == 404
    assert anonymous.get("/api/session").status_code == 200  # reads need neither
    # an API key is not a browser's ambient credential: no token, any origin
    key = TestClient(anonymous.app, headers=bearer(create_key(settings)))
    for headers in ({}, {"origin": "http://evil.example"}):
        assert key.delete("/api/fleets/999", headers=headers).status_code == 404
    # a sign-in form posted from another origin is refused too (no login CSRF)
    fresh = TestClient(anonymous.app)
    r = fresh.post("/api/session", json={"email": "op@example.org", "password": PASSWORD},
                   headers={"origin": "http://evil.example"})
    assert r.status_code == 403 and r.json()["error"] == "CsrfError"


def test_an_authorization_header_is_never_passed_over_for_the_session_cookie(
        settings, anonymous):
    _user(settings)
    csrf = _sign_in(anonymous).json()["csrf_token"]
    r = anonymous.get("/api/session", headers={"authorization": "Basic b3A6cGFzcw=="})
    assert r.status_code == 401
    assert r.json()["detail"] == "the Authorization header must be 'Bearer <API key>'"
    assert anonymous.get("/api/session", headers=bearer("dpf_x")).status_code == 401
    # sign-out and password change act on a browser session: a key has none
    key = TestClient(anonymous.app, headers=bearer(create_key(settings)))
    refused = key.delete("/api/session")
    assert refused.status_code == 403
    assert refused.json()["detail"] == "this acts on a browser session; an API key has none"
    assert anonymous.delete("/api/session", headers={"x-csrf-token": csrf,
                                                     "origin": ORIGIN}).status_code == 204
