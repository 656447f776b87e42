"""/api/users: the organisation's users, for its admins: list (with each user's newest
sign-in from the audit log), create, change a role, delete. Another organisation's users
answer 404. The last admin of an organisation can be neither demoted nor deleted (409)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Path, Request, Response
from sqlalchemy.orm import Session

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.services import accounts
from dpflex.storage import accounts as account_repo
from dpflex.storage import audit as audit_repo
from dpflex.storage import credentials as cred_repo
from dpflex.storage.clock import as_utc
from dpflex.storage.models import UserRow

from ..account_schemas import UserIn, UserListOut, UserPatch
from ..audit import actor_of, audit
from ..auth.dependencies import Admin
from ..auth.principal import Principal
from ..deps import DbDep
from ..schemas import ERROR_RESPONSES, MAX_ID
from .session import user_out

router = APIRouter(prefix="/api/users", tags=["users"])

UserId = Annotated[int, Path(ge=1, le=MAX_ID, description="user id")]


def _own_user(session: object, principal: Principal, user_id: int) -> UserRow:
    user = account_repo.get_user(session=session,  # type: ignore[arg-type]
                                 user_id=user_id, organisation_id=principal.organisation_id)
    if user is None:
        raise NotFoundError("user", user_id)
    return user


def _listed(user: UserRow, last_sign_ins: dict[int, datetime]) -> UserListOut:
    return UserListOut(**user_out(user).model_dump(),
                       last_sign_in_at=as_utc(last_sign_ins.get(user.id)))


def _one(session: Session, user: UserRow) -> UserListOut:
    return _listed(user, audit_repo.last_sign_ins(session=session,
                                                  organisation_id=user.organisation_id))


@router.get("", response_model=list[UserListOut], summary="The organisation's users")
def list_users(principal: Admin, db: DbDep) -> list[UserListOut]:
    with db.read() as session:
        last = audit_repo.last_sign_ins(session=session,
                                        organisation_id=principal.organisation_id)
        return [_listed(u, last) for u in account_repo.list_users(
            session=session, organisation_id=principal.organisation_id)]


@router.post("", status_code=201, response_model=UserListOut, responses=ERROR_RESPONSES,
             summary="Create a user of your organisation")
def create_user(body: UserIn, principal: Admin, request: Request, db: DbDep) -> UserListOut:
    user = accounts.create_user_in(db, organisation_id=principal.organisation_id,
                                   email=body.email, role=body.role, password=body.password,
                                   actor=actor_of(principal, request))
    return _listed(user, {})


@router.patch("/{user_id}", response_model=UserListOut, responses=ERROR_RESPONSES,
              summary="Change a user's role (their keys are capped by it at once)")
def patch_user(user_id: UserId, body: UserPatch, principal: Admin, request: Request,
               db: DbDep) -> UserListOut:
    with db.write() as session:
        user = _own_user(session, principal, user_id)
        if user.role == "admin" and body.role != "admin" and account_repo.count_admins(
                session=session, organisation_id=principal.organisation_id) <= 1:
            raise ConflictError("the organisation's last admin cannot be demoted",
                                field="role")
        before = user.role
        account_repo.set_role(session=session, user_id=user_id, role=body.role)
        audit(session, principal, request, "user_role_changed", f"user {user_id}",
              {"email": user.email, "from": before, "to": body.role})
        user = _own_user(session, principal, user_id)
        session.refresh(user)
        return _one(session, user)


@router.delete("/{user_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a user (their sessions and keys end with them)")
def delete_user(user_id: UserId, principal: Admin, request: Request, db: DbDep) -> Response:
    with db.write() as session:
        user = _own_user(session, principal, user_id)
        if user.role == "admin" and account_repo.count_admins(
                session=session, organisation_id=principal.organisation_id) <= 1:
            raise ConflictError("the organisation's last admin cannot be deleted")
        email = user.email
        cred_repo.delete_user_sessions(session=session, user_id=user_id)
        account_repo.delete_user(session=session, user_id=user_id)
        audit(session, principal, request, "user_deleted", f"user {user_id}", {"email": email})
    return Response(status_code=204)
