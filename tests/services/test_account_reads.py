"""The account services' reads and changes the API's account routers call: the audit
log's pages (filtered, newest first, with how many match), an organisation's keys and
users, revoking a key, changing a role, deleting a user. Each reads or changes only the
caller's organisation, and each change writes its audit entry in its own transaction."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.services import accounts
from dpflex.services import audit as audit_service
from dpflex.services.audit import Actor
from dpflex.storage import migrate
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow, AuditRow
from service_support import sqlite_settings

PASSWORD = "a long enough password"


@pytest.fixture
def db(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    database = Database.from_settings(settings)
    yield database
    database.dispose()


def _admin(db: Database, org: str = "Acme") -> Actor:
    user, _ = accounts.create_user(db, organisation=org, email=f"admin@{org.lower()}.example",
                                   role="admin", password=PASSWORD, actor_name="setup")
    return Actor(organisation_id=user.organisation_id, user_id=user.id, name=user.email)


def test_the_audit_log_is_paged_newest_first_filtered_and_counted(db):
    acme, other = _admin(db), _admin(db, "Other")
    for i in range(3):
        accounts.create_user_in(db, organisation_id=acme.organisation_id,
                                email=f"u{i}@acme.example", role="viewer", password=PASSWORD,
                                actor=acme)
    accounts.create_key(db, user_id=acme.user_id, scope="read", actor=acme)
    rows, total = audit_service.list_entries(db, organisation_id=acme.organisation_id,
                                             limit=2, offset=0)
    assert total == 5  # its own creation, three users, one key; not the other's
    assert [r.action for r in rows] == ["key_created", "user_created"]
    assert rows[0].id > rows[1].id
    rows, total = audit_service.list_entries(db, organisation_id=acme.organisation_id,
                                             limit=10, offset=1, action="user_created")
    assert total == 4 and len(rows) == 3
    rows, total = audit_service.list_entries(db, organisation_id=acme.organisation_id,
                                             limit=10, offset=0, actor="SETUP")
    assert total == 1 and rows[0].actor == "setup"
    rows, total = audit_service.list_entries(db, organisation_id=other.organisation_id,
                                             limit=10, offset=0)
    assert total == 1 and rows[0].organisation_id == other.organisation_id


def _member(db: Database, admin: Actor, email: str, role: str = "operator") -> Actor:
    user = accounts.create_user_in(db, organisation_id=admin.organisation_id, email=email,
                                   role=role, password=PASSWORD, actor=admin)
    return Actor(organisation_id=user.organisation_id, user_id=user.id, name=user.email)


def _revoked(db: Database, key_id: str) -> bool:
    with db.read() as session:
        return session.get(ApiKeyRow, key_id).revoked_at is not None


def _revocations(db: Database) -> list[tuple[str, str | None]]:
    with db.read() as session:
        return [(r.actor, r.target) for r in session.scalars(
            select(AuditRow).where(AuditRow.action == "key_revoked").order_by(AuditRow.id))]


def test_keys_are_listed_and_revoked_within_the_organisation_and_by_their_owner(db):
    admin, other = _admin(db), _admin(db, "Other")
    op = _member(db, admin, "op@acme.example")
    mine, _ = accounts.create_key(db, user_id=op.user_id, scope="read", actor=op)
    theirs, _ = accounts.create_key(db, user_id=admin.user_id, scope="read", actor=admin)
    foreign, _ = accounts.create_key(db, user_id=other.user_id, scope="read", actor=other)
    listed = accounts.list_keys(db, organisation_id=admin.organisation_id)
    assert [(r.id, e) for r, e in listed] == [(theirs.id, "admin@acme.example"),
                                              (mine.id, "op@acme.example")]
    assert [r.id for r, _ in accounts.list_keys(db, organisation_id=op.organisation_id,
                                                user_id=op.user_id)] == [mine.id]
    for key_id, actor in ((theirs.id, op), (foreign.id, admin)):  # another's, or elsewhere
        with pytest.raises(NotFoundError):
            accounts.revoke_key_in(db, key_id, actor=actor, any_user=actor is admin)
        assert not _revoked(db, key_id)
    accounts.revoke_key_in(db, mine.id, actor=op, any_user=False)
    accounts.revoke_key_in(db, theirs.id, actor=admin, any_user=True)
    accounts.revoke_key_in(db, theirs.id, actor=admin, any_user=True)  # again: no entry
    assert _revoked(db, mine.id) and _revoked(db, theirs.id)
    assert _revocations(db) == [("op@acme.example", f"key {mine.id}"),
                                ("admin@acme.example", f"key {theirs.id}")]


def _entries(db: Database, action: str) -> list[tuple[str, str | None, dict | None]]:
    with db.read() as session:
        return [(r.actor, r.target, r.detail) for r in session.scalars(
            select(AuditRow).where(AuditRow.action == action).order_by(AuditRow.id))]


def test_users_are_listed_with_their_newest_sign_in(db, tmp_path):
    admin, other = _admin(db), _admin(db, "Other")
    op = _member(db, admin, "op@acme.example")
    accounts.sign_in(db, sqlite_settings(tmp_path), email="op@acme.example",
                     password=PASSWORD, client_addr=None)
    users, last = accounts.list_users(db, admin.organisation_id)
    assert [u.email for u in users] == ["admin@acme.example", "op@acme.example"]
    assert set(last) == {op.user_id}
    assert [u.email for u in accounts.list_users(db, other.organisation_id)[0]] == [
        "admin@other.example"]


def test_a_role_change_is_audited_and_never_demotes_the_last_admin(db):
    admin, other = _admin(db), _admin(db, "Other")
    op = _member(db, admin, "op@acme.example")
    with pytest.raises(ConflictError):
        accounts.set_role(db, admin.user_id, "operator", actor=admin)
    with pytest.raises(NotFoundError):  # another organisation's user
        accounts.set_role(db, other.user_id, "viewer", actor=admin)
    user, last = accounts.set_role(db, op.user_id, "admin", actor=admin)
    assert (user.id, user.role, last) == (op.user_id, "admin", None)
    user, _ = accounts.set_role(db, admin.user_id, "viewer", actor=admin)  # two admins now
    assert user.role == "viewer"
    assert _entries(db, "user_role_changed") == [
        ("admin@acme.example", f"user {op.user_id}",
         {"email": "op@acme.example", "from": "operator", "to": "admin"}),
        ("admin@acme.example", f"user {admin.user_id}",
         {"email": "admin@acme.example", "from": "admin", "to": "viewer"})]


def test_a_deleted_user_takes_their_keys_and_is_audited_but_never_the_last_admin(db):
    admin, other = _admin(db), _admin(db, "Other")
    op = _member(db, admin, "op@acme.example")
    key, _ = accounts.create_key(db, user_id=op.user_id, scope="read", actor=op)
    with pytest.raises(ConflictError):
        accounts.delete_user(db, admin.user_id, actor=admin)
    with pytest.raises(NotFoundError):
        accounts.delete_user(db, other.user_id, actor=admin)
    accounts.delete_user(db, op.user_id, actor=admin)
    assert [u.id for u in accounts.list_users(db, admin.organisation_id)[0]] == [admin.user_id]
    with db.read() as session:
        assert session.get(ApiKeyRow, key.id) is None
    assert _entries(db, "user_deleted") == [
        ("admin@acme.example", f"user {op.user_id}", {"email": "op@acme.example"})]


def test_a_user_is_read_with_their_organisation(db):
    admin = _admin(db)
    user, org = accounts.user_and_organisation(db, admin.user_id)
    assert (user.email, org.id, org.name) == ("admin@acme.example", admin.organisation_id,
                                              "Acme")
