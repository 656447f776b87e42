"""/api/audit: the organisation's audit log, newest first, for its admins: filtered by
action and by actor, paged (the ``X-Total-Count`` header holds how many entries match)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from dpflex.services.audit import ACTIONS
from dpflex.storage import audit as audit_repo
from dpflex.storage.clock import as_utc
from dpflex.storage.models import AuditRow

from ..account_schemas import AuditOut
from ..auth.dependencies import Admin
from ..deps import DbDep
from ..schemas import MAX_ID


def _entry_out(row: AuditRow) -> AuditOut:
    created = as_utc(row.created_at)
    assert created is not None
    return AuditOut(id=row.id, created_at=created, actor=row.actor, action=row.action,
                    target=row.target, detail=row.detail, client_addr=row.client_addr)


router = APIRouter(prefix="/api/audit", tags=["audit"])

Action = Literal[ACTIONS]  # type: ignore[valid-type]
TOTAL_HEADER = "X-Total-Count"


@router.get("", response_model=list[AuditOut],
            summary="Who did what, when: sign-ins, keys, uploads, runs, cancels, deletes",
            responses={200: {
                "description": f"the page of entries, newest first; the `{TOTAL_HEADER}` "
                               "header holds how many entries match the filters (all pages)",
                "headers": {TOTAL_HEADER: {"schema": {"type": "integer"},
                                           "description": "entries matching the filters"}}}})
def list_audit(
    principal: Admin,
    db: DbDep,
    response: Response,
    action: Annotated[Action | None, Query(description="only entries of this action")] = None,
    actor: Annotated[str | None, Query(
        min_length=1, max_length=400,
        description="only entries whose actor (an e-mail, with the key id when via a key) "
                    "contains this text, case-insensitive")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[AuditOut]:
    with db.read() as session:
        rows = audit_repo.list_entries(session=session, organisation_id=principal.organisation_id,
                                       limit=limit, offset=offset, action=action, actor=actor)
        total = audit_repo.count_entries(session=session,
                                         organisation_id=principal.organisation_id,
                                         action=action, actor=actor)
    response.headers[TOTAL_HEADER] = str(total)
    return [_entry_out(r) for r in rows]
