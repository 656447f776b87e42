"""Writing the audit log from the API: who (the principal, or the e-mail of a sign-in),
from where (the client address), what (action and target), in the transaction of the
change it records."""

from __future__ import annotations

from typing import Any

from fastapi import Request
from sqlalchemy.orm import Session

from dpflex.storage import audit as audit_repo
from dpflex.storage.clock import utcnow

from .auth.principal import Principal

#: The actions the log records.
ACTIONS = ("sign_in", "sign_in_failed", "sign_in_link", "sign_out", "password_changed",
           "key_created", "key_revoked", "user_created", "user_role_changed", "user_deleted",
           "upload", "run", "cancel", "delete", "demo_loaded", "release", "release_revoked",
           "budget_changed")


def client_addr(request: Request | None) -> str | None:
    if request is None or request.client is None:
        return None
    return request.client.host[:64]


def audit(session: Session, principal: Principal, request: Request | None, action: str,
          target: str | None = None, detail: dict[str, Any] | None = None) -> None:
    assert action in ACTIONS, action
    audit_repo.record(session=session, organisation_id=principal.organisation_id,
                      user_id=principal.user_id, actor=principal.actor, action=action,
                      target=target, detail=detail, client_addr=client_addr(request),
                      now=utcnow())
