"""Every change of the accounts service writes its audit entry in the change's own
transaction: the entry is stored with the change, and when the entry cannot be written
the change is not stored either. The command line's changes (``dpflex users create``,
``keys create``, ``keys revoke``) are audited too, under the command's name."""

from __future__ import annotations

import os

import pytest
from sqlalchemy import func, select

from dpflex.services import accounts
from dpflex.services.audit import Actor
from dpflex.storage import migrate
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow, AuditRow, UserRow
from service_support import settings_env, sqlite_settings

PASSWORD = "a long enough password"


@pytest.fixture
def db(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    database = Database.from_settings(settings)
    yield database
    database.dispose()


def _entries(db: Database) -> list[tuple[str, str, str | None, dict | None]]:
    with db.read() as session:
        return [(r.action, r.actor, r.target, r.detail)
                for r in session.scalars(select(AuditRow).order_by(AuditRow.id))]


def _count(db: Database, row: type) -> int:
    with db.read() as session:
        return int(session.scalar(select(func.count()).select_from(row)) or 0)


class _AuditDown(RuntimeError):
    pass


def _failing_record(*_args, **_kwargs):
    raise _AuditDown("the audit log cannot be written")


def test_each_account_change_is_audited_with_what_it_did(db, tmp_path):
    user, _ = accounts.create_user(db, organisation="Acme", email="Admin@acme.example",
                                   role="admin", password=PASSWORD, actor_name="setup")
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id,
                  name="admin@acme.example", client_addr="10.0.0.1")
    made = accounts.create_user_in(db, organisation_id=user.organisation_id,
                                   email="op@acme.example", role="operator",
                                   password=PASSWORD, actor=actor)
    row, _ = accounts.create_key(db, user_id=user.id, scope="read", actor=actor,
                                 expires_days=2)
    new = accounts.start_session(db, sqlite_settings(tmp_path), user)
    accounts.end_session(db, new.token, actor)
    ended, revoked = accounts.change_password(db, user_id=user.id, current_password=PASSWORD,
                                              new_password="another long password",
                                              revoke_api_keys=True, actor=actor)
    accounts.revoke_key(db, row.id, actor_name="dpflex keys revoke (command line)")
    assert _entries(db) == [
        ("user_created", "setup", f"user {user.id}",
         {"email": "admin@acme.example", "role": "admin"}),
        ("user_created", "admin@acme.example", f"user {made.id}",
         {"email": "op@acme.example", "role": "operator"}),
        ("key_created", "admin@acme.example", f"key {row.id}",
         {"scope": "read", "expires_at": row.expires_at.isoformat()}),
        ("sign_out", "admin@acme.example", None, None),
        ("password_changed", "admin@acme.example", None,
         {"sessions_ended": ended, "api_keys_revoked": revoked}),
    ]  # the key was revoked with the password: revoking it again changes (and logs) nothing
    assert revoked == 1


@pytest.mark.parametrize("change", ["create_user", "create_user_in", "create_key",
                                    "revoke_key", "change_password"])
def test_a_change_whose_audit_entry_fails_is_not_stored(db, monkeypatch, change):
    user, _ = accounts.create_user(db, organisation="Acme", email="admin@acme.example",
                                   role="admin", password=PASSWORD, actor_name="setup")
    actor = Actor(organisation_id=user.organisation_id, user_id=user.id, name="admin")
    key, _ = accounts.create_key(db, user_id=user.id, scope="read", actor=actor)
    with db.read() as session:
        before_hash = session.get(UserRow, user.id).password_hash
    users, keys, entries = _count(db, UserRow), _count(db, ApiKeyRow), _count(db, AuditRow)
    monkeypatch.setattr(accounts, "record", _failing_record)
    calls = {
        "create_user": lambda: accounts.create_user(
            db, organisation="New", email="n@new.example", role="viewer", password=None,
            actor_name="cli"),
        "create_user_in": lambda: accounts.create_user_in(
            db, organisation_id=user.organisation_id, email="o@acme.example", role="viewer",
            password=PASSWORD, actor=actor),
        "create_key": lambda: accounts.create_key(db, user_id=user.id, scope="read",
                                                  actor=actor),
        "revoke_key": lambda: accounts.revoke_key(db, key.id, actor_name="cli"),
        "change_password": lambda: accounts.change_password(
            db, user_id=user.id, current_password=PASSWORD,
            new_password="another long password", revoke_api_keys=True, actor=actor),
    }
    with pytest.raises(_AuditDown):
        calls[change]()
    assert (_count(db, UserRow), _count(db, ApiKeyRow), _count(db, AuditRow)) == (
        users, keys, entries)
    with db.read() as session:
        assert session.get(ApiKeyRow, key.id).revoked_at is None
        assert session.get(UserRow, user.id).password_hash == before_hash


def test_the_account_commands_are_audited_under_their_names(db, tmp_path, monkeypatch,
                                                              capsys):
    from dpflex.cli import main
    from dpflex.config import get_settings

    settings = sqlite_settings(tmp_path)
    for name in [k for k in os.environ if k.startswith("DPFLEX_")]:
        monkeypatch.delenv(name)
    for name, value in settings_env(settings).items():
        if name.startswith("DPFLEX_"):
            monkeypatch.setenv(name, value)
    get_settings.cache_clear()
    try:
        assert main(["users", "create", "--org", "Acme", "--email", "ops@acme.example",
                     "--role", "operator"]) == 0
        assert main(["keys", "create", "--email", "ops@acme.example", "--scope", "read"]) == 0
        key_id = capsys.readouterr().out.strip().splitlines()[-1].split("_")[1]
        assert main(["keys", "revoke", key_id]) == 0
    finally:
        get_settings.cache_clear()
    with db.read() as session:
        user = session.scalars(select(UserRow)).one()
        orgs = set(session.scalars(select(AuditRow.organisation_id)))
    assert orgs == {user.organisation_id}
    logged = _entries(db)
    assert [e[:3] for e in logged] == [
        ("user_created", "dpflex users create (command line)", f"user {user.id}"),
        ("key_created", "dpflex keys create (command line)", f"key {key_id}"),
        ("key_revoked", "dpflex keys revoke (command line)", f"key {key_id}"),
    ]
    assert logged[0][3] == {"email": "ops@acme.example", "role": "operator"}
    assert logged[1][3] == {"scope": "read", "expires_at": None}


def test_a_sign_in_is_audited_with_its_session_in_one_transaction(db, tmp_path, monkeypatch):
    from dpflex.services.errors import AuthenticationError
    from dpflex.storage.models import SessionRow, SignInFailureRow

    settings = sqlite_settings(tmp_path)
    user, _ = accounts.create_user(db, organisation="Acme", email="admin@acme.example",
                                   role="admin", password=PASSWORD, actor_name="setup")
    accounts.sign_in(db, settings, email="admin@acme.example", password=PASSWORD,
                     client_addr="10.0.0.7")
    for email in ("admin@acme.example", "nobody@acme.example"):
        with pytest.raises(AuthenticationError):
            accounts.sign_in(db, settings, email=email, password="wrong password!",
                             client_addr="10.0.0.8")
    with db.read() as session:
        logged = [(r.action, r.organisation_id, r.user_id, r.actor, r.client_addr)
                  for r in session.scalars(select(AuditRow).where(
                      AuditRow.action != "user_created").order_by(AuditRow.id))]
    assert logged == [
        ("sign_in", user.organisation_id, user.id, "admin@acme.example", "10.0.0.7"),
        ("sign_in_failed", user.organisation_id, user.id, "admin@acme.example", "10.0.0.8"),
        ("sign_in_failed", None, None, "nobody@acme.example", "10.0.0.8"),
    ]
    # the entry cannot be written: no session starts, no failure is counted
    sessions, failures = _count(db, SessionRow), _count(db, SignInFailureRow)
    monkeypatch.setattr(accounts, "record", _failing_record)
    monkeypatch.setattr(accounts, "record_sign_in_failure", _failing_record)
    with pytest.raises(_AuditDown):
        accounts.sign_in(db, settings, email="admin@acme.example", password=PASSWORD,
                         client_addr=None)
    with pytest.raises(_AuditDown):
        accounts.sign_in(db, settings, email="admin@acme.example", password="wrong password!",
                         client_addr=None)
    assert (_count(db, SessionRow), _count(db, SignInFailureRow)) == (sessions, failures)


def test_the_first_run_link_is_spent_with_its_session_and_audit_entry(db, tmp_path,
                                                                     monkeypatch):
    from dpflex.storage.models import SessionRow

    settings = sqlite_settings(tmp_path)
    token = accounts.first_run_link_token(db, settings)
    assert token is not None
    with monkeypatch.context() as patched:
        patched.setattr(accounts, "record", _failing_record)
        with pytest.raises(_AuditDown):
            accounts.sign_in_with_link(db, settings, token, "10.0.0.9")
    assert _count(db, SessionRow) == 0
    new = accounts.sign_in_with_link(db, settings, token, "10.0.0.9")  # not spent before
    assert new.user.email == accounts.FIRST_ADMIN_EMAIL and _count(db, SessionRow) == 1
    with db.read() as session:
        entry = session.scalars(select(AuditRow)).one()
    assert (entry.action, entry.actor, entry.client_addr, entry.organisation_id) == (
        "sign_in_link", accounts.FIRST_ADMIN_EMAIL, "10.0.0.9", new.user.organisation_id)
