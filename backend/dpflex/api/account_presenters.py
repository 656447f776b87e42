"""Account rows -> response bodies: users, API keys, audit entries."""

from __future__ import annotations

from datetime import UTC, datetime

from dpflex.services.accounts import KeyRecord, UserRecord
from dpflex.services.audit import AuditRecord

from .account_schemas import AuditOut, KeyOut, UserListOut, UserOut


def user_out(user: UserRecord) -> UserOut:
    return UserOut(id=user.id, email=user.email, role=user.role,
                   has_password=user.password_hash is not None, created_at=user.created_at)


def user_list_out(user: UserRecord, last_sign_in_at: datetime | None) -> UserListOut:
    """A user as the organisation's list shows them, with their newest sign-in."""
    return UserListOut(**user_out(user).model_dump(), last_sign_in_at=last_sign_in_at)


def key_out(row: KeyRecord, email: str) -> KeyOut:
    now = datetime.now(UTC)
    expires = row.expires_at
    active = row.revoked_at is None and (expires is None or expires > now)
    return KeyOut(id=row.id, scope=row.scope, label=row.label,
                  user_email=email, created_at=row.created_at, expires_at=row.expires_at,
                  last_used_at=row.last_used_at, revoked_at=row.revoked_at, active=active)


def audit_entry_out(row: AuditRecord) -> AuditOut:
    return AuditOut(id=row.id, created_at=row.created_at, actor=row.actor, action=row.action,
                    target=row.target, detail=row.detail, client_addr=row.client_addr)
