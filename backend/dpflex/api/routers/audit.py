"""/api/audit: the organisation's audit log, newest first, for its admins."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query

from dpflex.services.audit import ACTIONS
from dpflex.storage import audit as audit_repo

from ..account_schemas import AuditOut
from ..auth.dependencies import Admin
from ..deps import DbDep
from ..schemas import MAX_ID

router = APIRouter(prefix="/api/audit", tags=["audit"])

Action = Literal[ACTIONS]  # type: ignore[valid-type]


@router.get("", response_model=list[AuditOut],
            summary="Who did what, when: sign-ins, keys, uploads, runs, cancels, deletes")
def list_audit(
    principal: Admin,
    db: DbDep,
    action: Annotated[Action | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[AuditOut]:
    with db.read() as session:
        rows = audit_repo.list_entries(session=session, organisation_id=principal.organisation_id,
                                       limit=limit, offset=offset, action=action)
    return [AuditOut(id=r.id, created_at=r.created_at, actor=r.actor, action=r.action,
                     target=r.target, detail=r.detail, client_addr=r.client_addr)
            for r in rows]
