"""The accounts service, shared by the API and the command line: users, API keys,
sign-in (with throttling), sessions, the first-run one-time link, password change.

Each change that the audit log records (a user or a key created, a key revoked, a
password changed, a sign-in, a failed one, a sign-out) writes its entry in the change's
own transaction: both are stored or neither. The caller says who acts (an
:class:`~dpflex.services.audit.Actor`, or the name of a command when the organisation is
only known here)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import TypeAlias

from sqlalchemy.orm import Session

from dpflex.config import Settings
from dpflex.core.errors import ConflictError, InvalidParameterError, NotFoundError
from dpflex.storage import accounts as account_repo
from dpflex.storage import audit as audit_repo
from dpflex.storage import credentials as cred_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import (
    LOCAL_ORGANISATION,
    ApiKeyRow,
    OrganisationRow,
    Role,
    Scope,
    UserRow,
)

from .audit import Actor, record, record_sign_in_failure
from .credentials import (
    ROLE_SCOPE,
    hash_password,
    hashes_match,
    new_api_key,
    new_token,
    password_problem,
    scope_allows,
    split_api_key,
    token_hash,
    verify_password,
)
from .errors import AuthenticationError, PermissionDeniedError, TooManyAttemptsError

ROLES = tuple(r.value for r in Role)
SCOPES = tuple(s.value for s in Scope)
UserRecord: TypeAlias = UserRow
"""A user as the service answers them."""
KeyRecord: TypeAlias = ApiKeyRow
"""An API key as the service answers it (its secret's hash, never the secret)."""
FIRST_ADMIN_EMAIL = "admin@localhost"
MAX_KEY_DAYS = 3650
_EMAIL = re.compile(r"^[^@\s]{1,200}@[^@\s]{1,100}$")
TOUCH_INTERVAL = timedelta(seconds=60)
"""last_used_at of a key and last_seen_at of a session are written at most this often."""


def check_email(email: str, *, field: str = "email") -> str:
    value = email.strip().lower()
    if not _EMAIL.match(value):
        raise InvalidParameterError(field, f"'{email}' is not an e-mail address")
    return value


def check_password(password: str, *, field: str = "password") -> None:
    problem = password_problem(password)
    if problem is not None:
        raise InvalidParameterError(field, problem)


def create_user(db: Database, *, organisation: str, email: str, role: str,
                password: str | None, actor_name: str) -> tuple[UserRow, bool]:
    """A new user of ``organisation`` (created when new; returns the user and whether
    the organisation was created), recorded as done by ``actor_name`` in that
    organisation's log. ConflictError when the e-mail is taken."""
    if role not in ROLES:
        raise InvalidParameterError("role", f"must be one of {', '.join(ROLES)}, got {role!r}")
    address = check_email(email)
    name = organisation.strip()
    if not name or len(name) > 200:
        raise InvalidParameterError("org", "an organisation name has 1 to 200 characters")
    if password is not None:
        check_password(password)
    hashed = None if password is None else hash_password(password)
    now = utcnow()
    with db.write() as session:
        if account_repo.get_user_by_email(session=session, email=address) is not None:
            raise ConflictError(f"a user with e-mail {address} already exists", field="email")
        org, created = account_repo.get_or_create_organisation(session=session, name=name,
                                                               now=now)
        user = account_repo.create_user(session=session, organisation_id=org.id,
                                        email=address, role=role, password_hash=hashed,
                                        now=now)
        record(session, Actor(organisation_id=org.id, user_id=None, name=actor_name),
               "user_created", f"user {user.id}", {"email": user.email, "role": user.role})
    return user, created


def create_user_in(db: Database, *, organisation_id: int, email: str, role: str,
                   password: str, actor: Actor) -> UserRow:
    """A new user of the organisation ``organisation_id`` (an admin's API call).

    E-mail addresses are unique in the installation (they sign in); a taken address gets
    one ConflictError whether the admin's organisation or another holds it."""
    if role not in ROLES:
        raise InvalidParameterError("role", f"must be one of {', '.join(ROLES)}, got {role!r}")
    address = check_email(email)
    check_password(password)
    hashed = hash_password(password)
    with db.write() as session:
        if account_repo.get_user_by_email(session=session, email=address) is not None:
            # the same answer whichever organisation holds the address: it tells an admin
            # nothing about another organisation's accounts beyond "in use"
            raise ConflictError(f"e-mail {address} cannot be given to a new user: an e-mail "
                                "address signs in to one account of this installation and "
                                "this one is taken", field="email")
        user = account_repo.create_user(session=session, organisation_id=organisation_id,
                                        email=address, role=role, password_hash=hashed,
                                        now=utcnow())
        record(session, actor, "user_created", f"user {user.id}",
               {"email": user.email, "role": user.role})
        return user


def create_key(db: Database, *, user_id: int, scope: str, actor: Actor,
               expires_days: int | None = None, label: str | None = None
               ) -> tuple[ApiKeyRow, str]:
    """A new API key of the user (scope at most the user's role): (row, the key, shown
    once)."""
    if scope not in SCOPES:
        raise InvalidParameterError("scope", f"must be one of {', '.join(SCOPES)}, "
                                    f"got {scope!r}")
    if expires_days is not None and not 1 <= expires_days <= MAX_KEY_DAYS:
        raise InvalidParameterError("expires_days", f"must be in [1, {MAX_KEY_DAYS}], got "
                                    f"{expires_days}")
    now = utcnow()
    key_id, key = new_api_key()
    secret = key.split("_", 2)[2]
    with db.write() as session:
        user = account_repo.get_user(session=session, user_id=user_id)
        if user is None:
            raise AuthenticationError("the user of this request no longer exists")
        if not scope_allows(ROLE_SCOPE[user.role], scope):
            raise PermissionDeniedError(f"a key's scope cannot be above its user's role: "
                                        f"role '{user.role}' allows at most "
                                        f"'{ROLE_SCOPE[user.role]}', not '{scope}'")
        row = cred_repo.create_key(
            session=session, key_id=key_id, user_id=user.id,
            organisation_id=user.organisation_id, scope=scope, secret_hash=token_hash(secret),
            now=now, label=label,
            expires_at=None if expires_days is None else now + timedelta(days=expires_days))
        record(session, actor, "key_created", f"key {row.id}",
               {"scope": row.scope, "expires_at": None if row.expires_at is None
                else row.expires_at.isoformat()})
    return row, key


@dataclass(frozen=True)
class NewSession:
    """A session just started: the cookie value (shown once) and its row's fields."""

    token: str
    csrf_token: str
    expires_at: datetime
    user: UserRow


def start_session(db: Database, settings: Settings, user: UserRow, *,
                  audit_action: str | None = None, client_addr: str | None = None
                  ) -> NewSession:
    """A new browser session of ``user``; with ``audit_action`` (``sign_in``,
    ``sign_in_link``) its audit entry, from ``client_addr``, in the same transaction."""
    with db.write() as session:
        return _new_session(session, settings, user, audit_action, client_addr)


def _new_session(session: Session, settings: Settings, user: UserRow,
                 audit_action: str | None, client_addr: str | None) -> NewSession:
    token, csrf = new_token(), new_token()
    now = utcnow()
    expires = now + timedelta(hours=settings.session_ttl_h)
    cred_repo.delete_expired_sessions(session=session, now=now)
    cred_repo.create_session(session=session, user_id=user.id, token_hash=token_hash(token),
                             csrf_token=csrf, now=now, expires_at=expires)
    if audit_action is not None:
        record(session, Actor(organisation_id=user.organisation_id, user_id=user.id,
                              name=user.email, client_addr=client_addr), audit_action)
    return NewSession(token=token, csrf_token=csrf, expires_at=expires, user=user)


def _buckets(email: str, client_addr: str | None) -> list[str]:
    buckets = [f"email:{token_hash(email.strip().lower())}"]
    if client_addr:
        buckets.append(f"addr:{client_addr}")
    return buckets


def _check_throttle(db: Database, settings: Settings, buckets: list[str]) -> None:
    now = utcnow()
    since = now - timedelta(seconds=settings.signin_window_s)
    with db.read() as session:
        for bucket in buckets:
            count, oldest = cred_repo.failures_since(session=session, bucket=bucket,
                                                     since=since)
            if count >= settings.signin_max_failures:
                first = oldest or now
                wait = (first + timedelta(seconds=settings.signin_window_s) - now)
                raise TooManyAttemptsError(int(wait.total_seconds()) + 1)


def sign_in(db: Database, settings: Settings, *, email: str, password: str,
            client_addr: str | None) -> NewSession:
    """Check e-mail and password and start a session.

    Unknown e-mail and wrong password give the same AuthenticationError after the same
    work (a dummy Argon2 verify). Failures are counted per account and per client address
    in the database; at ``signin_max_failures`` within ``signin_window_s`` the next
    attempts get TooManyAttemptsError (429) until the oldest failure leaves the window.
    The failure's count and its audit entry (``sign_in_failed``, in the account's
    organisation when the e-mail is a user's) are one transaction; so are the session
    and its ``sign_in`` entry.
    """
    buckets = _buckets(email, client_addr)
    _check_throttle(db, settings, buckets)
    with db.read() as session:
        user = account_repo.get_user_by_email(session=session, email=email)
    ok = verify_password(password, None if user is None else user.password_hash)
    if user is None or not ok:
        now = utcnow()
        with db.write() as session:
            cred_repo.prune_failures(session=session,
                                     before=now - timedelta(seconds=settings.signin_window_s))
            cred_repo.record_failure(session=session, buckets=buckets, now=now)
            record_sign_in_failure(session, email, None if user is None else user.id,
                                   None if user is None else user.organisation_id,
                                   client_addr)
        raise AuthenticationError("wrong e-mail or password")
    with db.write() as session:
        cred_repo.clear_failures(session=session, bucket=buckets[0])
        return _new_session(session, settings, user, "sign_in", client_addr)


def end_session(db: Database, token: str, actor: Actor) -> None:
    with db.write() as session:
        cred_repo.delete_session(session=session, token_hash=token_hash(token))
        record(session, actor, "sign_out")


def change_password(db: Database, *, user_id: int, current_password: str | None,
                    new_password: str, revoke_api_keys: bool | None, actor: Actor
                    ) -> tuple[int, int]:
    """Set a new password (the current one must match, unless none was ever set), end
    every session of the user and, with ``revoke_api_keys``, revoke every key of theirs;
    ``None`` revokes them when a password is replaced and not for a first password (no
    one else knew an old one). Returns the numbers of sessions ended and of keys revoked."""
    check_password(new_password, field="new_password")
    with db.read() as session:
        user = account_repo.get_user(session=session, user_id=user_id)
    if user is None:
        raise AuthenticationError("the user of this request no longer exists")
    if user.password_hash is not None and not verify_password(current_password or "",
                                                              user.password_hash):
        raise PermissionDeniedError("the current password is wrong")
    if revoke_api_keys is None:
        revoke_api_keys = user.password_hash is not None
    hashed = hash_password(new_password)
    now = utcnow()
    with db.write() as session:
        account_repo.set_password_hash(session=session, user_id=user_id, password_hash=hashed,
                                       now=now)
        keys = (cred_repo.revoke_user_keys(session=session, user_id=user_id, now=now)
                if revoke_api_keys else 0)
        ended = cred_repo.delete_user_sessions(session=session, user_id=user_id)
        record(session, actor, "password_changed", None,
               {"sessions_ended": ended, "api_keys_revoked": keys})
        return ended, keys


def first_run_link_token(db: Database, settings: Settings) -> str | None:
    """On a database without users: create the admin of ``Local`` (no password) and a
    one-time sign-in link token valid ``signin_link_ttl_h``. While that admin still has
    no password, every call issues a fresh token (earlier unused ones stop working).
    None when there are other users."""
    now = utcnow()
    with db.write() as session:
        first = account_repo.get_user_by_email(session=session, email=FIRST_ADMIN_EMAIL)
        if first is None:
            if account_repo.count_users(session=session) > 0:
                return None
            org, _ = account_repo.get_or_create_organisation(
                session=session, name=LOCAL_ORGANISATION, now=now)
            first = account_repo.create_user(session=session, organisation_id=org.id,
                                             email=FIRST_ADMIN_EMAIL, role=Role.ADMIN.value,
                                             password_hash=None, now=now)
        elif first.password_hash is not None:
            return None
        cred_repo.delete_unused_links(session=session, user_id=first.id)
        token = new_token()
        cred_repo.create_link(session=session, user_id=first.id, token_hash=token_hash(token),
                              now=now, expires_at=now + timedelta(hours=settings.signin_link_ttl_h))
    return token


def sign_in_with_link(db: Database, settings: Settings, token: str,
                      client_addr: str | None = None) -> NewSession:
    """Use the one-time link: the link is spent, the session started and its
    ``sign_in_link`` audit entry written in one transaction."""
    now = utcnow()
    with db.write() as session:
        user_id = cred_repo.use_link(session=session, token_hash=token_hash(token), now=now)
        user = None if user_id is None else account_repo.get_user(session=session,
                                                                  user_id=user_id)
        if user is not None:
            return _new_session(session, settings, user, "sign_in_link", client_addr)
    raise AuthenticationError("this sign-in link is unknown, used or expired; restart "
                              "`dpflex serve` for a new one, or sign in with a password")


def user_by_email(db: Database, email: str) -> UserRow:
    with db.read() as session:
        user = account_repo.get_user_by_email(session=session, email=email)
    if user is None:
        raise InvalidParameterError("email", f"no user with e-mail {email.strip().lower()}")
    return user


def revoke_key(db: Database, key_id: str, actor_name: str) -> None:
    """Revoke a key by id (the command line: any organisation), recorded as done by
    ``actor_name`` in the key's organisation's log."""
    with db.write() as session:
        row = cred_repo.get_key(session=session, key_id=key_id)
        if row is None:
            raise InvalidParameterError("KEY_ID", f"no API key with id {key_id}")
        if cred_repo.revoke_key(session=session, key_id=key_id, now=utcnow()):
            record(session, Actor(organisation_id=row.organisation_id, user_id=None,
                                  name=actor_name), "key_revoked", f"key {key_id}")


def list_keys(db: Database, *, organisation_id: int, user_id: int | None = None
              ) -> list[tuple[ApiKeyRow, str]]:
    """The organisation's keys (``user_id``: only that user's), newest first, each with
    its user's e-mail."""
    with db.read() as session:
        return cred_repo.list_keys(session=session, organisation_id=organisation_id,
                                   user_id=user_id)


def revoke_key_in(db: Database, key_id: str, *, actor: Actor, any_user: bool) -> None:
    """Revoke a key of the actor's organisation: the actor's own key, or (``any_user``:
    an admin) any user's; another's key, or another organisation's, is not found. Revoking
    a key already revoked changes (and logs) nothing."""
    with db.write() as session:
        row = cred_repo.get_key(session=session, key_id=key_id,
                                organisation_id=actor.organisation_id)
        if row is None or (not any_user and row.user_id != actor.user_id):
            raise NotFoundError("key", key_id)
        if cred_repo.revoke_key(session=session, key_id=key_id, now=utcnow()):
            record(session, actor, "key_revoked", f"key {key_id}")


def list_users(db: Database, organisation_id: int
               ) -> tuple[list[UserRow], dict[int, datetime]]:
    """The organisation's users by id, and the newest sign-in of each that has one (by
    user id, from the audit log), read in one transaction."""
    with db.read() as session:
        last = audit_repo.last_sign_ins(session=session, organisation_id=organisation_id)
        return account_repo.list_users(session=session, organisation_id=organisation_id), last


def _user_in(session: Session, user_id: int, organisation_id: int) -> UserRow:
    user = account_repo.get_user(session=session, user_id=user_id,
                                 organisation_id=organisation_id)
    if user is None:
        raise NotFoundError("user", user_id)
    return user


def set_role(db: Database, user_id: int, role: str, *, actor: Actor
             ) -> tuple[UserRow, datetime | None]:
    """Change the role of a user of the actor's organisation (their keys are capped by it at
    once), audited with the role before and after: (the user, their newest sign-in). The
    organisation's last admin cannot be demoted (a conflict); another organisation's user is not
    found."""
    if role not in ROLES:
        raise InvalidParameterError("role", f"must be one of {', '.join(ROLES)}, got {role!r}")
    with db.write() as session:
        user = _user_in(session, user_id, actor.organisation_id)
        if user.role == "admin" and role != "admin" and account_repo.count_admins(
                session=session, organisation_id=actor.organisation_id) <= 1:
            raise ConflictError("the organisation's last admin cannot be demoted",
                                field="role")
        before = user.role
        account_repo.set_role(session=session, user_id=user_id, role=role)
        record(session, actor, "user_role_changed", f"user {user_id}",
               {"email": user.email, "from": before, "to": role})
        user = _user_in(session, user_id, actor.organisation_id)
        session.refresh(user)
        last = audit_repo.last_sign_ins(session=session, organisation_id=user.organisation_id)
    return user, last.get(user.id)


def delete_user(db: Database, user_id: int, *, actor: Actor) -> None:
    """Delete a user of the actor's organisation (their sessions and keys end with them),
    audited with their e-mail. The organisation's last admin cannot be deleted (a conflict);
    another organisation's user is not found."""
    with db.write() as session:
        user = _user_in(session, user_id, actor.organisation_id)
        if user.role == "admin" and account_repo.count_admins(
                session=session, organisation_id=actor.organisation_id) <= 1:
            raise ConflictError("the organisation's last admin cannot be deleted")
        email = user.email
        cred_repo.delete_user_sessions(session=session, user_id=user_id)
        account_repo.delete_user(session=session, user_id=user_id)
        record(session, actor, "user_deleted", f"user {user_id}", {"email": email})


def user_and_organisation(db: Database, user_id: int) -> tuple[UserRow, OrganisationRow]:
    """The user (of a request already authenticated) and their organisation, read in one
    transaction."""
    with db.read() as session:
        user = account_repo.get_user(session=session, user_id=user_id)
        assert user is not None
        org = account_repo.get_organisation(session=session,
                                            organisation_id=user.organisation_id)
        assert org is not None
    return user, org


@dataclass(frozen=True)
class Credential:
    """Whose a request's credential is: the user, and the API key (its id and scope) or
    the browser session (its id and CSRF token) it came with."""

    user_id: int
    email: str
    role: str
    organisation_id: int
    key_id: str | None = None
    key_scope: str | None = None
    session_id: int | None = None
    csrf_token: str | None = None


def authenticate_key(db: Database, key: str) -> Credential:
    """The user of API key ``key`` (AuthenticationError when it is not a key, unknown,
    revoked or expired); its last use is written at most every :data:`TOUCH_INTERVAL`."""
    parts = split_api_key(key)
    if parts is None:
        raise AuthenticationError("the Bearer credential is not a dpflex API key (dpf_...)")
    key_id, secret = parts
    with db.read() as session:
        found = cred_repo.key_with_user(session=session, key_id=key_id)
    if found is None or not hashes_match(secret, found[0].secret_hash):
        raise AuthenticationError("unknown API key")
    row, user = found
    now = utcnow()
    if row.revoked_at is not None:
        raise AuthenticationError(f"API key {key_id} has been revoked")
    expires = row.expires_at
    if expires is not None and expires <= now:
        raise AuthenticationError(f"API key {key_id} expired at {expires.isoformat()}")
    last = row.last_used_at
    if last is None or now - last > TOUCH_INTERVAL:
        with db.write() as session:
            cred_repo.mark_key_used(session=session, key_id=key_id, now=now,
                                    older_than=now - TOUCH_INTERVAL)
    return Credential(user_id=user.id, email=user.email, role=user.role,
                      organisation_id=user.organisation_id, key_id=key_id,
                      key_scope=row.scope)


def authenticate_session(db: Database, token: str) -> Credential:
    """The user of the browser session ``token`` (AuthenticationError when it ended or
    expired); its last use is written at most every :data:`TOUCH_INTERVAL`."""
    with db.read() as session:
        found = cred_repo.session_with_user(session=session, token_hash=token_hash(token))
    if found is None:
        raise AuthenticationError("your session has ended: sign in again")
    row, user = found
    now = utcnow()
    expires = row.expires_at
    if expires <= now:
        raise AuthenticationError("your session has expired: sign in again")
    last = row.last_seen_at
    if last is None or now - last > TOUCH_INTERVAL:
        with db.write() as session:
            cred_repo.touch_session(session=session, session_id=row.id, now=now)
    return Credential(user_id=user.id, email=user.email, role=user.role,
                      organisation_id=user.organisation_id, session_id=row.id,
                      csrf_token=row.csrf_token)
