"""Credential repository: browser sessions, API keys, one-time sign-in links and failed
sign-ins. Only hashes of tokens and secrets are stored; creating and checking them is
``dpflex.api.auth``'s business."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from dpflex.storage.models import (
    ApiKeyRow,
    SessionRow,
    SignInFailureRow,
    SignInLinkRow,
    UserRow,
)

# -- sessions ---------------------------------------------------------------------------

def create_session(*, session: Session, user_id: int, token_hash: str, csrf_token: str,
                   now: datetime, expires_at: datetime) -> SessionRow:
    row = SessionRow(user_id=user_id, token_hash=token_hash, csrf_token=csrf_token,
                     created_at=now, expires_at=expires_at, last_seen_at=now)
    session.add(row)
    session.flush()
    return row


def session_with_user(*, session: Session, token_hash: str
                      ) -> tuple[SessionRow, UserRow] | None:
    """The session of ``token_hash`` and its user (expired ones included: the caller
    checks ``expires_at``)."""
    row = session.execute(
        select(SessionRow, UserRow).join(UserRow, UserRow.id == SessionRow.user_id)
        .where(SessionRow.token_hash == token_hash)).one_or_none()
    return None if row is None else (row[0], row[1])


def touch_session(*, session: Session, session_id: int, now: datetime) -> None:
    session.execute(update(SessionRow).where(SessionRow.id == session_id)
                    .values(last_seen_at=now).execution_options(synchronize_session=False))


def delete_session(*, session: Session, token_hash: str) -> None:
    session.execute(delete(SessionRow).where(SessionRow.token_hash == token_hash))


def delete_user_sessions(*, session: Session, user_id: int) -> int:
    result = session.execute(delete(SessionRow).where(SessionRow.user_id == user_id))
    return int(getattr(result, "rowcount", 0) or 0)


def delete_expired_sessions(*, session: Session, now: datetime) -> None:
    session.execute(delete(SessionRow).where(SessionRow.expires_at < now))


# -- API keys ---------------------------------------------------------------------------

def create_key(  # noqa: PLR0913  one keyword per column of api_keys
        *, session: Session, key_id: str, user_id: int, organisation_id: int, scope: str,
        secret_hash: str, now: datetime, expires_at: datetime | None,
        label: str | None = None) -> ApiKeyRow:
    row = ApiKeyRow(id=key_id, user_id=user_id, organisation_id=organisation_id, scope=scope,
                    secret_hash=secret_hash, label=label, created_at=now,
                    expires_at=expires_at)
    session.add(row)
    session.flush()
    return row


def key_with_user(*, session: Session, key_id: str) -> tuple[ApiKeyRow, UserRow] | None:
    row = session.execute(
        select(ApiKeyRow, UserRow).join(UserRow, UserRow.id == ApiKeyRow.user_id)
        .where(ApiKeyRow.id == key_id)).one_or_none()
    return None if row is None else (row[0], row[1])


def get_key(*, session: Session, key_id: str, organisation_id: int | None = None
            ) -> ApiKeyRow | None:
    stmt = select(ApiKeyRow).where(ApiKeyRow.id == key_id)
    if organisation_id is not None:
        stmt = stmt.where(ApiKeyRow.organisation_id == organisation_id)
    return session.scalars(stmt).one_or_none()


def list_keys(*, session: Session, organisation_id: int, user_id: int | None = None
              ) -> list[tuple[ApiKeyRow, str]]:
    """Keys of the organisation (or of one user), newest first, with their user's e-mail."""
    stmt = (select(ApiKeyRow, UserRow.email).join(UserRow, UserRow.id == ApiKeyRow.user_id)
            .where(ApiKeyRow.organisation_id == organisation_id)
            .order_by(ApiKeyRow.created_at.desc(), ApiKeyRow.id))
    if user_id is not None:
        stmt = stmt.where(ApiKeyRow.user_id == user_id)
    return [(r[0], r[1]) for r in session.execute(stmt).all()]


def mark_key_used(*, session: Session, key_id: str, now: datetime,
                  older_than: datetime) -> None:
    """Set ``last_used_at`` unless it is already more recent than ``older_than`` (one
    write per key per interval, not one per request)."""
    session.execute(
        update(ApiKeyRow)
        .where(ApiKeyRow.id == key_id,
               (ApiKeyRow.last_used_at.is_(None)) | (ApiKeyRow.last_used_at < older_than))
        .values(last_used_at=now).execution_options(synchronize_session=False))


def revoke_key(*, session: Session, key_id: str, now: datetime) -> bool:
    result = session.execute(
        update(ApiKeyRow).where(ApiKeyRow.id == key_id, ApiKeyRow.revoked_at.is_(None))
        .values(revoked_at=now).execution_options(synchronize_session=False))
    return int(getattr(result, "rowcount", 0) or 0) == 1


def revoke_user_keys(*, session: Session, user_id: int, now: datetime) -> int:
    """Revoke every live key of the user; returns how many were revoked."""
    result = session.execute(
        update(ApiKeyRow).where(ApiKeyRow.user_id == user_id, ApiKeyRow.revoked_at.is_(None))
        .values(revoked_at=now).execution_options(synchronize_session=False))
    return int(getattr(result, "rowcount", 0) or 0)


# -- one-time sign-in links -------------------------------------------------------------

def create_link(*, session: Session, user_id: int, token_hash: str, now: datetime,
                expires_at: datetime) -> SignInLinkRow:
    row = SignInLinkRow(token_hash=token_hash, user_id=user_id, created_at=now,
                        expires_at=expires_at)
    session.add(row)
    session.flush()
    return row


def delete_unused_links(*, session: Session, user_id: int) -> None:
    session.execute(delete(SignInLinkRow).where(SignInLinkRow.user_id == user_id,
                                                SignInLinkRow.used_at.is_(None)))


def use_link(*, session: Session, token_hash: str, now: datetime) -> int | None:
    """Spend the link: its user id, or None when unknown, used or expired. One
    conditional update, so two requests with the same link cannot both succeed."""
    user_id = session.scalar(select(SignInLinkRow.user_id)
                             .where(SignInLinkRow.token_hash == token_hash))
    if user_id is None:
        return None
    result = session.execute(
        update(SignInLinkRow)
        .where(SignInLinkRow.token_hash == token_hash, SignInLinkRow.used_at.is_(None),
               SignInLinkRow.expires_at > now)
        .values(used_at=now).execution_options(synchronize_session=False))
    return int(user_id) if int(getattr(result, "rowcount", 0) or 0) == 1 else None


# -- failed sign-ins --------------------------------------------------------------------

def record_failure(*, session: Session, buckets: list[str], now: datetime) -> None:
    for bucket in buckets:
        session.add(SignInFailureRow(bucket=bucket, created_at=now))


def failures_since(*, session: Session, bucket: str, since: datetime
                   ) -> tuple[int, datetime | None]:
    """How many failures ``bucket`` has since ``since``, and the oldest of them."""
    count, oldest = session.execute(
        select(func.count(), func.min(SignInFailureRow.created_at))
        .where(SignInFailureRow.bucket == bucket, SignInFailureRow.created_at >= since)).one()
    return int(count or 0), oldest


def clear_failures(*, session: Session, bucket: str) -> None:
    session.execute(delete(SignInFailureRow).where(SignInFailureRow.bucket == bucket))


def prune_failures(*, session: Session, before: datetime) -> None:
    session.execute(delete(SignInFailureRow).where(SignInFailureRow.created_at < before))


