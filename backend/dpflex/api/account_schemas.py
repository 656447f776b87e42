"""Request and response bodies of sessions, API keys, users and the audit log."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

from pydantic import BaseModel, ConfigDict, Field

from dpflex.core.roles import Role, Scope

# the core's roles and scopes (defined once there) as request and response types: one of
# the names at run time (validated, listed in the OpenAPI schema), a str to mypy
if TYPE_CHECKING:
    RoleName: TypeAlias = str
    ScopeName: TypeAlias = str
else:
    RoleName = Literal[tuple(r.value for r in Role)]
    ScopeName = Literal[tuple(s.value for s in Scope)]


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    email: str = Field(max_length=320)
    password: str = Field(max_length=1024)


class OrganisationOut(BaseModel):
    id: int
    name: str


class UserOut(BaseModel):
    id: int
    email: str
    role: RoleName
    has_password: bool
    created_at: datetime


class UserListOut(UserOut):
    """A user as the organisation's admins see it."""

    last_sign_in_at: datetime | None = Field(
        description="the user's newest sign-in (password or one-time link) in the audit "
                    "log; none when there is none")


class SessionOut(BaseModel):
    """Who is signed in. ``csrf_token`` (sessions only) goes into the ``X-CSRF-Token``
    header of every write made with the session cookie."""

    user: UserOut
    organisation: OrganisationOut
    via: Literal["session", "key"]
    scope: ScopeName = Field(description="what this credential may do")
    csrf_token: str | None
    expires_at: datetime | None
    key_id: str | None


class KeyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    scope: ScopeName
    expires_days: int | None = Field(default=None, ge=1, le=3650,
                                     description="days until it expires; none: never")
    label: str | None = Field(default=None, max_length=200)


class KeyOut(BaseModel):
    id: str = Field(description="the key id (public; the key is dpf_<id>_<secret>)")
    scope: ScopeName
    label: str | None
    user_email: str
    created_at: datetime
    expires_at: datetime | None
    last_used_at: datetime | None
    revoked_at: datetime | None
    active: bool


class KeyCreatedOut(KeyOut):
    key: str = Field(description="the key itself, shown this once (only its hash is kept)")


class PasswordIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    current_password: str | None = Field(default=None, max_length=1024,
                                         description="needed once a password is set")
    new_password: str = Field(max_length=1024)
    revoke_api_keys: bool | None = Field(
        default=None, description="also revoke every API key of yours; unset: yes when a "
        "password is replaced (a key made by whoever knew the old password dies with it), "
        "no for a first password (nobody else knew one)")


class PasswordChangeOut(BaseModel):
    sessions_ended: int = Field(description="your sessions that ended (sign in again)")
    api_keys_revoked: int = Field(description="your API keys that were revoked")


class UserIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    email: str = Field(max_length=320)
    role: RoleName
    password: str = Field(max_length=1024)


class UserPatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    role: RoleName


class AuditOut(BaseModel):
    id: int
    created_at: datetime
    actor: str
    action: str
    target: str | None
    detail: dict[str, Any] | None
    client_addr: str | None
