"""Audit log repository: every query on ``audit_log``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import Select, func, select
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


def _filtered(stmt: Select[Any], organisation_id: int, action: str | None,
              actor: str | None) -> Select[Any]:
    stmt = stmt.where(AuditRow.organisation_id == organisation_id)
    if action is not None:
        stmt = stmt.where(AuditRow.action == action)
    if actor is not None:
        # case-insensitive; the text's own % and _ are taken literally
        stmt = stmt.where(func.lower(AuditRow.actor).contains(actor.lower(), autoescape=True))
    return stmt


def list_entries(*, session: Session, organisation_id: int, limit: int, offset: int,
                 action: str | None = None, actor: str | None = None) -> list[AuditRow]:
    """The organisation's entries, newest first; ``action``: only that action; ``actor``:
    only entries whose actor contains it (case-insensitive)."""
    stmt = _filtered(select(AuditRow), organisation_id, action, actor)
    return list(session.scalars(stmt.order_by(AuditRow.id.desc()).limit(limit).offset(offset)))


def count_entries(*, session: Session, organisation_id: int, action: str | None = None,
                  actor: str | None = None) -> int:
    """How many entries :func:`list_entries` pages through."""
    stmt = _filtered(select(func.count()).select_from(AuditRow), organisation_id, action, actor)
    return int(session.scalar(stmt) or 0)


def last_sign_ins(*, session: Session, organisation_id: int) -> dict[int, datetime]:
    """The newest sign-in (password or one-time link) of each user of the organisation
    that has one, by user id."""
    stmt = (select(AuditRow.user_id, func.max(AuditRow.created_at))
            .where(AuditRow.organisation_id == organisation_id,
                   AuditRow.action.in_(("sign_in", "sign_in_link")),
                   AuditRow.user_id.is_not(None))
            .group_by(AuditRow.user_id))
    return {int(uid): at for uid, at in session.execute(stmt).all() if uid is not None}
