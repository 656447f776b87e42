"""/api/users: the organisation's users, for its admins: list (with each user's newest
sign-in from the audit log), create, change a role, delete. Another organisation's users
answer 404. The last admin of an organisation can be neither demoted nor deleted (409)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request, Response

from dpflex.services import accounts

from ..account_presenters import user_list_out
from ..account_schemas import UserIn, UserListOut, UserPatch
from ..audit import actor_of
from ..auth.dependencies import Admin
from ..deps import DbDep
from ..schemas import ERROR_RESPONSES, MAX_ID

router = APIRouter(prefix="/api/users", tags=["users"])

UserId = Annotated[int, Path(ge=1, le=MAX_ID, description="user id")]


@router.get("", response_model=list[UserListOut], summary="The organisation's users")
def list_users(principal: Admin, db: DbDep) -> list[UserListOut]:
    users, last = accounts.list_users(db, principal.organisation_id)
    return [user_list_out(u, last.get(u.id)) for u in users]


@router.post("", status_code=201, response_model=UserListOut, responses=ERROR_RESPONSES,
             summary="Create a user of your organisation")
def create_user(body: UserIn, principal: Admin, request: Request, db: DbDep) -> UserListOut:
    user = accounts.create_user_in(db, organisation_id=principal.organisation_id,
                                   email=body.email, role=body.role, password=body.password,
                                   actor=actor_of(principal, request))
    return user_list_out(user, None)


@router.patch("/{user_id}", response_model=UserListOut, responses=ERROR_RESPONSES,
              summary="Change a user's role (their keys are capped by it at once)")
def patch_user(user_id: UserId, body: UserPatch, principal: Admin, request: Request,
               db: DbDep) -> UserListOut:
    user, last = accounts.set_role(db, user_id, body.role, actor=actor_of(principal, request))
    return user_list_out(user, last)


@router.delete("/{user_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a user (their sessions and keys end with them)")
def delete_user(user_id: UserId, principal: Admin, request: Request, db: DbDep) -> Response:
    accounts.delete_user(db, user_id, actor=actor_of(principal, request))
    return Response(status_code=204)
