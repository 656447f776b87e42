"""Audit log repository: every query on ``audit_log``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from dpflex.storage.models import AuditRow


def record(  # noqa: PLR0913  one keyword per column of audit_log
        *, session: Session, organisation_id: int | None, user_id: int | None, actor: str,
        action: str, now: datetime, target: str | None = None,
        detail: dict[str, Any] | None = None, client_addr: str | None = None) -> AuditRow:
    """Append one entry (in the caller's transaction, so it is kept exactly when what it
    records is)."""
    row = AuditRow(organisation_id=organisation_id, user_id=user_id, actor=actor[:400],
                   action=action, target=None if target is None else target[:200],
                   detail=detail, client_addr=client_addr, created_at=now)
    session.add(row)
    return row


def list_entries(*, session: Session, organisation_id: int, limit: int, offset: int,
                 action: str | None = None) -> list[AuditRow]:
    """The organisation's entries, newest first."""
    stmt = (select(AuditRow).where(AuditRow.organisation_id == organisation_id)
            .order_by(AuditRow.id.desc()).limit(limit).offset(offset))
    if action is not None:
        stmt = stmt.where(AuditRow.action == action)
    return list(session.scalars(stmt))
