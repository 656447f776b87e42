"""Writing the audit log from the API: who (the principal, or the e-mail of a sign-in),
from where (the client address), what (action and target), in the transaction of the
change it records."""

from __future__ import annotations

from typing import Any

from fastapi import Request
from sqlalchemy.orm import Session

from dpflex.services.audit import Actor, record

from .auth.principal import Principal


def client_addr(request: Request | None) -> str | None:
    if request is None or request.client is None:
        return None
    return request.client.host[:64]


def actor_of(principal: Principal, request: Request | None) -> Actor:
    """The principal of a request as the services name who acts."""
    return Actor(organisation_id=principal.organisation_id, user_id=principal.user_id,
                 name=principal.actor, client_addr=client_addr(request))


def audit(session: Session, principal: Principal, request: Request | None, action: str,
          target: str | None = None, detail: dict[str, Any] | None = None) -> None:
    record(session, actor_of(principal, request), action, target, detail)
