"""/api/audit: the organisation's audit log, newest first, for its admins: filtered by
action and by actor, paged (the ``X-Total-Count`` header holds how many entries match)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from dpflex.services import audit as audit_service
from dpflex.services.audit import ACTIONS

from ..account_presenters import audit_entry_out
from ..account_schemas import AuditOut
from ..auth.dependencies import Admin
from ..deps import DbDep
from ..schemas import MAX_ID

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
    rows, total = audit_service.list_entries(db, organisation_id=principal.organisation_id,
                                             limit=limit, offset=offset, action=action,
                                             actor=actor)
    response.headers[TOTAL_HEADER] = str(total)
    return [audit_entry_out(r) for r in rows]
