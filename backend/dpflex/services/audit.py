"""The audit log as the services write it: who (an :class:`Actor`), what (action and
target), in the transaction of the change it records."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeAlias

from sqlalchemy.orm import Session

from dpflex.core.audit_actions import ACTIONS as ACTIONS  # what the log records
from dpflex.storage import audit as audit_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import AuditRow

AuditRecord: TypeAlias = AuditRow
"""An audit entry as the service answers it."""


@dataclass(frozen=True)
class Actor:
    """Who does something, as the audit log records it.

    Attributes
    ----------
    organisation_id : the organisation acted for
    user_id : the user, or None (e.g. a command without a user)
    name : how the log names the actor (an e-mail, with the key id when via a key)
    client_addr : the client address, when there is one
    """

    organisation_id: int
    user_id: int | None
    name: str
    client_addr: str | None = None


def record(
    session: Session,
    actor: Actor,
    action: str,
    target: str | None = None,
    detail: dict[str, Any] | None = None,
) -> None:
    """Append one entry in the caller's transaction."""
    assert action in ACTIONS, action
    audit_repo.record(
        session=session,
        organisation_id=actor.organisation_id,
        user_id=actor.user_id,
        actor=actor.name,
        action=action,
        target=target,
        detail=detail,
        client_addr=actor.client_addr,
        now=utcnow(),
    )


def record_sign_in_failure(session: Session, email: str, user_id: int | None,
                           organisation_id: int | None, client_addr: str | None) -> None:
    """A failed sign-in as ``email`` in the caller's transaction: in the log of the
    account's organisation when the e-mail is a user's (``user_id``), else in no
    organisation's."""
    audit_repo.record(session=session, organisation_id=organisation_id, user_id=user_id,
                      actor=email[:320], action="sign_in_failed", client_addr=client_addr,
                      now=utcnow())


def list_entries(db: Database, *, organisation_id: int, limit: int, offset: int,
                 action: str | None = None, actor: str | None = None
                 ) -> tuple[list[AuditRow], int]:
    """One page of the organisation's log, newest first, filtered by ``action`` and by
    ``actor`` (contained, case-insensitive), and how many entries match (all pages), read
    in one transaction."""
    with db.read() as session:
        rows = audit_repo.list_entries(session=session, organisation_id=organisation_id,
                                       limit=limit, offset=offset, action=action, actor=actor)
        total = audit_repo.count_entries(session=session, organisation_id=organisation_id,
                                         action=action, actor=actor)
    return list(rows), total
