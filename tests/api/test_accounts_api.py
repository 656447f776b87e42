"""Stage two of accounts: throttled sign-in (shared storage, 429 + Retry-After, same
work for unknown e-mail and wrong password), session expiry, password change, the admins'
user management, per-organisation quotas and the audit log."""

from __future__ import annotations

import contextlib
import os
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from dpflex.api.app import create_app
from dpflex.api.auth.errors import AuthenticationError
from dpflex.core.errors import ConflictError, InvalidParameterError
from dpflex.services import accounts
from dpflex.services import credentials as secrets
from dpflex.services.audit import Actor
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow, SessionRow
from service_support import bearer, create_key, fleet_csv, profile_csv, run_body, upload_fleet

PASSWORD = "a long enough password"
ORIGIN = "http://testserver"


@pytest.fixture
def clients(settings):
    """``clients(client=..., headers=..., **settings overrides)``: started TestClients of
    fresh apps on the test's database (stopped at the end)."""
    with contextlib.ExitStack() as stack:
        def make(*, client=("testclient", 50000), headers=None, **overrides):
            app = create_app(settings.model_copy(update={"embedded_worker": False,
                                                          **overrides}))
            return stack.enter_context(TestClient(app, client=client, headers=headers))
        yield make


def _user(settings, email="op@example.org", role="operator", org="Local"):
    db = Database.from_settings(settings)
    try:
        return accounts.create_user(db, organisation=org, email=email, role=role,
                                    password=PASSWORD, actor_name="tests")[0]
    finally:
        db.dispose()


def _sign_in(client, email="op@example.org", password=PASSWORD):
    return client.post("/api/session", json={"email": email, "password": password})


def _csrf(response):
    return {"x-csrf-token": response.json()["csrf_token"], "origin": ORIGIN}


def test_failed_sign_ins_are_throttled_per_account_across_processes(settings, clients):
    _user(settings)
    first = clients(signin_max_failures=3, client=("10.0.0.1", 1000))
    other = clients(signin_max_failures=3, client=("10.0.0.2", 1000))
    for _ in range(3):
        assert _sign_in(first, password="wrong password here").status_code == 401
    # a second app (another process would be the same: the failures are in the database),
    # from another address, with the right password
    r = _sign_in(other)
    assert r.status_code == 429, r.text
    assert 1 <= int(r.headers["retry-after"]) <= 900
    assert r.json()["error"] == "TooManyAttemptsError"
    third = clients(signin_max_failures=3, client=("10.0.0.3", 1000))
    assert _sign_in(third, "someone.else@example.org").status_code == 401  # not throttled


def test_failed_sign_ins_are_throttled_per_client_address(settings, clients):
    _user(settings)
    guesser = clients(signin_max_failures=3, client=("10.0.0.9", 1000))
    for n in range(3):
        assert _sign_in(guesser, f"guess{n}@example.org").status_code == 401
    assert _sign_in(guesser).status_code == 429  # a real account, from the same address
    elsewhere = clients(signin_max_failures=3, client=("10.0.0.8", 1000))
    assert _sign_in(elsewhere).status_code == 200


def test_throttling_ends_when_the_failures_leave_the_window(settings, clients):
    _user(settings)
    client = clients(signin_max_failures=2, signin_window_s=1e-6)
    for _ in range(4):
        assert _sign_in(client, password="wrong password here").status_code == 401
    assert _sign_in(client).status_code == 200


def test_unknown_email_and_wrong_password_do_the_same_argon2_work(settings, clients,
                                                                  monkeypatch):
    _user(settings)
    client = clients()
    hasher = secrets._hasher()
    calls: list[str] = []
    real = hasher.verify

    def spy(password, hash_):
        calls.append(hash_.split("$")[1])
        return real(password, hash_)

    monkeypatch.setattr(hasher, "verify", spy)
    wrong = _sign_in(client, password="wrong password here")
    assert calls == ["argon2id"]
    unknown = _sign_in(client, email="nobody@example.org")
    assert calls == ["argon2id", "argon2id"]
    assert wrong.status_code == unknown.status_code == 401 and wrong.json() == unknown.json()


def test_a_session_expires(settings, clients):
    _user(settings)
    client = clients()
    assert _sign_in(client).status_code == 200
    assert client.get("/api/session").status_code == 200
    db = Database.from_settings(settings)
    with db.write() as s:
        s.execute(update(SessionRow).values(expires_at=utcnow() - timedelta(seconds=1)))
    db.dispose()
    r = client.get("/api/session")
    assert r.status_code == 401 and "expired" in r.json()["detail"]


def test_a_password_change_ends_every_session_and_the_old_password(settings, clients):
    _user(settings)
    a = clients()
    b = TestClient(a.app)
    ra, _ = _sign_in(a), _sign_in(b)
    wrong = a.post("/api/users/me/password", headers=_csrf(ra),
                   json={"current_password": "not it at all", "new_password": "new password 1"})
    assert wrong.status_code == 403
    short = a.post("/api/users/me/password", headers=_csrf(ra),
                   json={"current_password": PASSWORD, "new_password": "short"})
    assert short.status_code == 422 and short.json()["field"] == "new_password"
    ok = a.post("/api/users/me/password", headers=_csrf(ra),
                json={"current_password": PASSWORD, "new_password": "new password 1"})
    assert ok.status_code == 200 and ok.json() == {"sessions_ended": 2, "api_keys_revoked": 0}
    assert a.get("/api/session").status_code == 401
    assert b.get("/api/session").status_code == 401
    fresh = TestClient(a.app)
    assert _sign_in(fresh).status_code == 401
    assert _sign_in(fresh, password="new password 1").status_code == 200


@pytest.mark.parametrize("revoke", [None, True, False])
def test_a_password_change_revokes_the_users_api_keys_unless_told_not_to(
        settings, clients, revoke):
    _user(settings)
    mine = create_key(settings, email="op@example.org", role="operator")
    theirs = create_key(settings, email="other@example.org", role="operator")
    a = clients()
    signed = _sign_in(a)
    body = {"current_password": PASSWORD, "new_password": "new password 1"}
    if revoke is not None:
        body["revoke_api_keys"] = revoke
    changed = a.post("/api/users/me/password", headers=_csrf(signed), json=body)
    assert changed.status_code == 200
    assert changed.json()["api_keys_revoked"] == (0 if revoke is False else 1)
    with_mine, with_theirs = (TestClient(a.app, headers=bearer(k)) for k in (mine, theirs))
    assert with_mine.get("/api/runs").status_code == (200 if revoke is False else 401)
    assert with_theirs.get("/api/runs").status_code == 200  # only the user's own keys
    admin = TestClient(a.app, headers=bearer(create_key(settings)))
    entry = next(e for e in admin.get("/api/audit").json() if e["action"] == "password_changed")
    assert entry["detail"]["api_keys_revoked"] == (0 if revoke is False else 1)


@pytest.mark.parametrize("revoke", [None, True, False])
def test_a_first_password_revokes_no_key_unless_asked(settings, clients, revoke):
    """The first-run admin signs in with the one-time link, makes a key, then sets a first
    password: by default the key survives (nobody else knew an old password), and the
    answer says how many keys went."""
    db = Database.from_settings(settings)
    try:
        token = accounts.first_run_link_token(db, settings)
    finally:
        db.dispose()
    browser = clients()
    landed = browser.get(f"/api/session/link/{token}", follow_redirects=False)
    assert landed.status_code == 303 and landed.headers["location"] == "/account?welcome=1"
    csrf = _csrf(browser.get("/api/session"))
    made = browser.post("/api/keys", headers=csrf, json={"scope": "admin"})
    assert made.status_code == 201, made.text
    script = TestClient(browser.app, headers=bearer(made.json()["key"]))
    assert script.get("/api/runs").status_code == 200
    body: dict[str, object] = {"new_password": "the first password"}
    if revoke is not None:
        body["revoke_api_keys"] = revoke
    r = browser.post("/api/users/me/password", headers=csrf, json=body)
    assert r.status_code == 200, r.text
    assert r.json() == {"sessions_ended": 1, "api_keys_revoked": 1 if revoke is True else 0}
    assert script.get("/api/runs").status_code == (401 if revoke is True else 200)


def test_admins_manage_the_users_of_their_organisation_only(settings, client):
    made = client.post("/api/users", json={"email": "New@Example.org", "role": "operator",
                                           "password": PASSWORD})
    assert made.status_code == 201, made.text
    user = made.json()
    assert user["email"] == "new@example.org" and user["has_password"]
    assert client.post("/api/users", json={"email": "new@example.org", "role": "viewer",
                                           "password": PASSWORD}).status_code == 409
    key = create_key(settings, email="new@example.org", scope="operate")
    as_new = TestClient(client.app, headers=bearer(key))
    assert upload_fleet(as_new, fleet_csv()).status_code == 201
    lowered = client.patch(f"/api/users/{user['id']}", json={"role": "viewer"})
    assert lowered.status_code == 200 and lowered.json()["role"] == "viewer"
    # the operate key is capped by the lowered role at once
    assert upload_fleet(as_new, fleet_csv()).status_code == 403
    other = TestClient(client.app, headers=bearer(create_key(
        settings, email="boss@other.example", org="Other")))
    assert other.patch(f"/api/users/{user['id']}", json={"role": "admin"}).status_code == 404
    assert other.delete(f"/api/users/{user['id']}").status_code == 404
    assert "new@example.org" not in other.get("/api/users").text
    assert client.delete(f"/api/users/{user['id']}").status_code == 204
    assert as_new.get("/api/runs").status_code == 401  # the user's keys went with them
    me = client.get("/api/session").json()["user"]
    assert client.patch(f"/api/users/{me['id']}", json={"role": "viewer"}).status_code == 409
    assert client.delete(f"/api/users/{me['id']}").status_code == 409


def test_creating_a_user_reveals_no_account_of_another_organisation(settings, client):
    """A taken e-mail gets one answer whichever organisation holds it: the same status and
    the same body (the organisation is never named, nor whether it is the caller's)."""
    create_key(settings, email="theirs@other.example", org="Other Co")
    body = {"role": "viewer", "password": PASSWORD}
    assert client.post("/api/users", json={**body, "email": "mine@example.org"}).status_code == 201
    own = client.post("/api/users", json={**body, "email": "MINE@example.org"})
    other = client.post("/api/users", json={**body, "email": "THEIRS@other.example"})
    assert own.status_code == other.status_code == 409
    assert own.json() == {**other.json(), "detail": other.json()["detail"].replace(
        "theirs@other.example", "mine@example.org")}
    assert "Other Co" not in other.text and "exists" not in other.text
    assert other.json()["field"] == "email"
    assert "theirs@other.example" not in client.get("/api/users").text


def test_the_active_runs_quota_answers_429_and_stores_nothing(settings, admin_key, clients):
    client = clients(quota_active_runs=1, headers=bearer(admin_key))
    app = client.app
    fleet = upload_fleet(client, fleet_csv()).json()["id"]
    profile = client.post("/api/profiles", files={
        "file": ("p.csv", profile_csv(), "text/csv")}).json()["id"]
    assert client.post("/api/runs", json=run_body(fleet, profile)).status_code == 202
    r = client.post("/api/runs", json=run_body(fleet, profile))
    assert r.status_code == 429 and r.json()["field"] == "quota_active_runs"
    assert "DPFLEX_QUOTA_ACTIVE_RUNS" in r.json()["detail"]
    assert len(client.get("/api/runs").json()) == 1
    # another organisation has its own quota
    other = TestClient(app, headers=bearer(create_key(settings, email="a@other.example",
                                                      org="Other")))
    f2 = upload_fleet(other, fleet_csv()).json()["id"]
    p2 = other.post("/api/profiles", files={"file": ("p.csv", profile_csv(),
                                                     "text/csv")}).json()["id"]
    assert other.post("/api/runs", json=run_body(f2, p2)).status_code == 202


def test_the_stored_bytes_and_buildings_quotas_answer_413_and_store_nothing(
        settings, admin_key, clients):
    text = fleet_csv(6)
    small = clients(quota_stored_mb=1.5 * len(text) / 2**20, headers=bearer(admin_key))
    assert upload_fleet(small, text).status_code == 201
    r = upload_fleet(small, text)
    assert r.status_code == 413 and r.json()["field"] == "quota_stored_mb"
    assert len(small.get("/api/fleets").json()) == 1
    few = clients(quota_buildings_per_fleet=5, headers=bearer(admin_key))
    r = upload_fleet(few, fleet_csv(6))
    assert r.status_code == 413 and r.json()["field"] == "quota_buildings_per_fleet"
    assert len(few.get("/api/fleets").json()) == 1


def test_stored_bytes_count_uploads_and_run_results(settings, client):
    text = fleet_csv(6)
    upload_fleet(client, text)
    db = Database.from_settings(settings)
    with db.read() as s:
        assert run_repo.stored_bytes(session=s, organisation_id=1) == len(text.encode())
    db.dispose()


def test_the_audit_log_records_who_did_what_for_the_organisations_admins(settings, client):
    _user(settings)
    anonymous = TestClient(client.app)
    assert _sign_in(anonymous, password="wrong password here").status_code == 401
    signed = _sign_in(anonymous)
    fleet = upload_fleet(client, fleet_csv()).json()["id"]
    profile = client.post("/api/profiles", files={
        "file": ("p.csv", profile_csv(), "text/csv")}).json()["id"]
    run = client.post("/api/runs", json=run_body(fleet, profile)).json()["id"]
    from service_support import wait_for_status

    wait_for_status(client, run)
    assert client.post(f"/api/runs/{run}/cancel").status_code in (200, 409)
    assert client.delete(f"/api/runs/{run}").status_code == 204
    key = client.post("/api/keys", json={"scope": "read"}).json()
    assert client.delete(f"/api/keys/{key['id']}").status_code == 204
    entries = client.get("/api/audit").json()
    actions = [e["action"] for e in entries]
    for action in ("sign_in_failed", "sign_in", "upload", "run", "delete", "key_created",
                   "key_revoked"):
        assert action in actions, (action, actions)
    by_action = {e["action"]: e for e in reversed(entries)}
    assert by_action["sign_in"]["actor"] == "op@example.org"
    assert by_action["run"]["target"] == f"run {run}"
    assert by_action["upload"]["actor"].startswith("admin@example.org (key ")
    assert by_action["sign_in"]["client_addr"] == "testclient"
    assert entries == sorted(entries, key=lambda e: -e["id"])
    only_runs = client.get("/api/audit", params={"action": "run"}).json()
    assert {e["action"] for e in only_runs} == {"run"}
    assert anonymous.get("/api/audit", headers=_csrf(signed)).status_code == 403  # operator
    other = TestClient(client.app, headers=bearer(create_key(
        settings, email="boss@other.example", org="Other")))
    # the other organisation's log holds its own admin and key (made by the tests), and
    # nothing of the first organisation's
    theirs = other.get("/api/audit").json()
    assert sorted((e["action"], e["actor"]) for e in theirs) == [
        ("key_created", "tests"), ("user_created", "tests")]
    assert not {e["id"] for e in theirs} & {e["id"] for e in entries}


def test_an_uploaded_forecast_counts_in_the_stored_bytes_quota(settings, admin_key, clients):
    from test_forecasts_api import vendor_csv

    fleet, forecast = fleet_csv(6), vendor_csv().encode()
    profile = profile_csv()
    room = len(fleet.encode()) + len(profile.encode()) + len(forecast) // 2
    small = clients(quota_stored_mb=room / 2**20, headers=bearer(admin_key))
    assert upload_fleet(small, fleet).status_code == 201
    profile_id = small.post("/api/profiles", files={
        "file": ("p.csv", profile, "text/csv")}).json()["id"]
    r = small.post(f"/api/profiles/{profile_id}/forecast",
                   files={"file": ("f.csv", forecast, "text/csv")})
    assert r.status_code == 413 and r.json()["field"] == "quota_stored_mb", r.text
    assert small.get(f"/api/profiles/{profile_id}/forecast").status_code == 404

    roomy = clients(headers=bearer(admin_key))
    assert roomy.post(f"/api/profiles/{profile_id}/forecast",
                      files={"file": ("f.csv", forecast, "text/csv")}).status_code == 201
    db = Database.from_settings(settings)
    with db.read() as s:
        used = run_repo.stored_bytes(session=s, organisation_id=1)
    db.dispose()
    # the fleet, the profile and the stored (compressed) forecast arrays
    assert len(fleet.encode()) + len(profile.encode()) < used
    assert used < len(fleet.encode()) + len(profile.encode()) + len(forecast)


def _cli(settings, monkeypatch, capsys, *args):
    """``dpflex ARGS`` in this process (so mutation testing reaches it): exit code, out, err."""
    from dpflex.cli import main
    from dpflex.config import get_settings
    from service_support import settings_env

    for name in [k for k in os.environ if k.startswith("DPFLEX_")]:
        monkeypatch.delenv(name)
    for name, value in settings_env(settings).items():
        if name.startswith("DPFLEX_"):
            monkeypatch.setenv(name, value)
    get_settings.cache_clear()
    capsys.readouterr()
    try:
        code = main(list(args))
    finally:
        get_settings.cache_clear()
    out, err = capsys.readouterr()
    return code, out, err


def test_a_key_expires_after_1_to_3650_days_from_the_command_line_and_the_api(
        settings, client, monkeypatch, capsys):
    _user(settings)
    for days in (1, 3650):
        before = utcnow()
        code, out, err = _cli(settings, monkeypatch, capsys, "keys", "create", "--email",
                              "op@example.org", "--scope", "read", "--expires-days", str(days))
        assert code == 0, err
        key = out.strip().splitlines()[-1]
        assert key.startswith("dpf_")
        db = Database.from_settings(settings)
        try:
            with db.read() as session:
                row = session.get(ApiKeyRow, key.split("_")[1])
                expires = row.expires_at
        finally:
            db.dispose()
        assert before + timedelta(days=days) <= expires <= utcnow() + timedelta(days=days)
        assert expires.isoformat() in err
        made = client.post("/api/keys", json={"scope": "read", "expires_days": days})
        assert made.status_code == 201, made.text
    for days in (0, 3651):
        code, out, err = _cli(settings, monkeypatch, capsys, "keys", "create", "--email",
                              "op@example.org", "--scope", "read", "--expires-days", str(days))
        assert code == 2 and "dpf_" not in out
        assert f"expires_days: must be in [1, 3650], got {days}" in err
        refused = client.post("/api/keys", json={"scope": "read", "expires_days": days})
        assert refused.status_code == 422 and refused.json()["field"] == "expires_days"


def test_a_keys_scope_and_expiry_are_checked_and_a_refusal_names_its_field(settings):
    user = _user(settings)
    db = Database.from_settings(settings)
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name="tests")
    try:
        for kwargs, field, says in (
                ({"scope": "root"}, "scope", "must be one of read, operate, admin, got 'root'"),
                ({"scope": "read", "expires_days": 0}, "expires_days",
                 "must be in [1, 3650], got 0"),
                ({"scope": "read", "expires_days": 3651}, "expires_days",
                 "must be in [1, 3650], got 3651")):
            with pytest.raises(InvalidParameterError) as refused:
                accounts.create_key(db, user_id=user.id, actor=actor, **kwargs)
            assert refused.value.parameter == field and refused.value.detail == says
        row, _ = accounts.create_key(db, user_id=user.id, scope="read", label="nightly export",
                                     actor=actor)
        assert row.label == "nightly export" and row.expires_at is None
        with pytest.raises(AuthenticationError, match="^the user of this request no longer "
                           "exists$"):
            accounts.create_key(db, user_id=user.id + 1000, scope="read", actor=actor)
    finally:
        db.dispose()


def test_a_new_users_role_email_organisation_and_password_are_checked_by_field(settings):
    db = Database.from_settings(settings)
    try:
        good = {"organisation": "Local", "email": "a@example.org", "role": "viewer",
                "password": PASSWORD, "actor_name": "tests"}
        for change, field in (({"role": "root"}, "role"), ({"email": "no-at-sign"}, "email"),
                              ({"email": "a@b@c"}, "email"), ({"organisation": "  "}, "org"),
                              ({"organisation": "x" * 201}, "org"),
                              ({"password": "too short"}, "password")):
            with pytest.raises(InvalidParameterError) as refused:
                accounts.create_user(db, **(good | change))
            assert refused.value.parameter == field, change
            if field == "role":
                assert refused.value.detail == ("must be one of viewer, operator, admin, "
                                                "got 'root'")
            if field == "org":
                assert refused.value.detail == "an organisation name has 1 to 200 characters"
        user, created = accounts.create_user(db, **(good | {"organisation": "x" * 200,
                                                            "email": " A@Example.ORG "}))
        assert created and user.email == "a@example.org" and user.role == "viewer"
        assert secrets.verify_password(PASSWORD, user.password_hash)
        with pytest.raises(ConflictError) as taken:  # e-mails are unique, in any case
            accounts.create_user(db, **(good | {"email": "a@EXAMPLE.org"}))
        assert taken.value.field == "email"
        assert taken.value.detail == "a user with e-mail a@example.org already exists"
        keyless, created = accounts.create_user(db, **(good | {"organisation": "x" * 200,
                                                               "email": "b@example.org",
                                                               "password": None}))
        assert not created and keyless.password_hash is None
        assert keyless.organisation_id == user.organisation_id
        # an admin's API call: into the admin's organisation, the same checks and words
        actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name="tests")
        for change, field, says in (
                ({"role": "root"}, "role", "must be one of viewer, operator, admin, got 'root'"),
                ({"email": "nope"}, "email", "'nope' is not an e-mail address"),
                ({"password": "too short"}, "password", "must have at least 10 characters")):
            args = {"email": "c@example.org", "role": "operator", "password": PASSWORD,
                    "actor": actor}
            with pytest.raises(InvalidParameterError) as refused:
                accounts.create_user_in(db, organisation_id=user.organisation_id,
                                        **(args | change))
            assert (refused.value.parameter, refused.value.detail) == (field, says), change
        with pytest.raises(ConflictError) as taken:
            accounts.create_user_in(db, organisation_id=user.organisation_id,
                                    email="B@example.org", role="viewer", password=PASSWORD,
                                    actor=actor)
        assert taken.value.field == "email"
        assert taken.value.detail == ("e-mail b@example.org cannot be given to a new user: an "
                                      "e-mail address signs in to one account of this "
                                      "installation and this one is taken")
        made = accounts.create_user_in(db, organisation_id=user.organisation_id,
                                       email="C@example.org", role="operator", password=PASSWORD,
                                       actor=actor)
        assert (made.email, made.role, made.organisation_id) == (
            "c@example.org", "operator", user.organisation_id)
        assert secrets.verify_password(PASSWORD, made.password_hash)
    finally:
        db.dispose()


def test_a_key_revoked_from_the_command_line_is_refused_and_an_unknown_one_named(
        settings, monkeypatch, capsys):
    key = create_key(settings)
    key_id = key.split("_")[1]
    app = create_app(settings.model_copy(update={"embedded_worker": False}))
    with TestClient(app, headers=bearer(key)) as client:
        assert client.get("/api/runs").status_code == 200
        code, out, _ = _cli(settings, monkeypatch, capsys, "keys", "revoke", key_id)
        assert code == 0 and key_id in out
        assert client.get("/api/runs").status_code == 401
    code, _, err = _cli(settings, monkeypatch, capsys, "keys", "revoke", "0123456789ab")
    assert code == 2 and "KEY_ID: no API key with id 0123456789ab" in err
    db = Database.from_settings(settings)
    try:
        with pytest.raises(InvalidParameterError) as unknown:
            accounts.user_by_email(db, " Nobody@Example.org ")
        assert unknown.value.parameter == "email"
        assert unknown.value.detail == "no user with e-mail nobody@example.org"
    finally:
        db.dispose()
