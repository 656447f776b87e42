"""The audit log as the services write it: who (an :class:`Actor`), what (action and
target), in the transaction of the change it records."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from dpflex.storage import audit as audit_repo
from dpflex.storage.clock import utcnow

#: The actions the log records.
ACTIONS = (
    "sign_in",
    "sign_in_failed",
    "sign_in_link",
    "sign_out",
    "password_changed",
    "key_created",
    "key_revoked",
    "user_created",
    "user_role_changed",
    "user_deleted",
    "upload",
    "run",
    "cancel",
    "delete",
    "demo_loaded",
    "release",
    "release_revoked",
    "budget_changed",
    "pv_source_created",
    "pv_source_changed",
    "live_session_created",
    "live_session_changed",
    "live_session_deleted",
)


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
