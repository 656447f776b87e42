"""/api/keys: create (the key is shown once), list, revoke API keys.

Everyone signed in manages their own keys (scope at most their role); an admin sees and
revokes every key of the organisation. A key can manage keys only if its scope is admin.
Another organisation's keys, and for non-admins other users' keys, answer 404.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request, Response

from dpflex.services import accounts

from ..account_presenters import key_out
from ..account_schemas import KeyCreatedOut, KeyIn, KeyOut
from ..audit import actor_of
from ..auth.dependencies import AccountHolder, Reader
from ..auth.principal import Principal
from ..deps import DbDep
from ..schemas import ERROR_RESPONSES

router = APIRouter(prefix="/api/keys", tags=["keys"])

KeyId = Annotated[str, Path(pattern=r"^[0-9a-f]{12}$", description="key id")]


def _sees_all(principal: Principal) -> bool:
    return principal.allows("admin")


@router.post("", status_code=201, response_model=KeyCreatedOut, responses=ERROR_RESPONSES,
             summary="Create an API key for yourself (the key is in this answer only)")
def create_key(body: KeyIn, principal: AccountHolder, request: Request, db: DbDep
               ) -> KeyCreatedOut:
    row, key = accounts.create_key(db, user_id=principal.user_id, scope=body.scope,
                                   expires_days=body.expires_days, label=body.label,
                                   actor=actor_of(principal, request))
    return KeyCreatedOut(**key_out(row, principal.email).model_dump(), key=key)


@router.get("", response_model=list[KeyOut], summary="Your keys (admins: the organisation's)")
def list_keys(principal: Reader, db: DbDep) -> list[KeyOut]:
    rows = accounts.list_keys(db, organisation_id=principal.organisation_id,
                              user_id=None if _sees_all(principal) else principal.user_id)
    return [key_out(row, email) for row, email in rows]


@router.delete("/{key_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Revoke a key (refused from the next request on)")
def revoke_key(key_id: KeyId, principal: AccountHolder, request: Request, db: DbDep
               ) -> Response:
    accounts.revoke_key_in(db, key_id, actor=actor_of(principal, request),
                           any_user=_sees_all(principal))
    return Response(status_code=204)
