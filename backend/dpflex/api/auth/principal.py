"""The principal of a request: who (user), for whom (organisation), with what rights
(role, and the scope of the credential used)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from dpflex.storage.models import Role, Scope

#: Scopes in increasing order of what they allow.
SCOPE_LEVEL = {Scope.READ.value: 1, Scope.OPERATE.value: 2, Scope.ADMIN.value: 3}
#: The scope a role grants (a key's scope is at most its user's).
ROLE_SCOPE = {Role.VIEWER.value: Scope.READ.value, Role.OPERATOR.value: Scope.OPERATE.value,
              Role.ADMIN.value: Scope.ADMIN.value}


def scope_allows(granted: str, needed: str) -> bool:
    return SCOPE_LEVEL[granted] >= SCOPE_LEVEL[needed]


def effective_scope(role: str, key_scope: str | None = None) -> str:
    """What a user of ``role`` may do with a key of ``key_scope`` (None: a session):
    the lower of the two, so lowering a user's role lowers their keys at once."""
    granted = ROLE_SCOPE[role]
    if key_scope is None or SCOPE_LEVEL[key_scope] >= SCOPE_LEVEL[granted]:
        return granted
    return key_scope


@dataclass(frozen=True)
class Principal:
    """An authenticated caller.

    Attributes
    ----------
    user_id, email, role : the user
    organisation_id : the organisation whose objects the request sees
    scope : what this request may do ("read", "operate", "admin")
    via : "session" (browser cookie) or "key" (``Authorization: Bearer``)
    key_id : the API key's id when ``via == "key"``
    session_id, csrf_token : the browser session when ``via == "session"``
    """

    user_id: int
    email: str
    role: str
    organisation_id: int
    scope: str
    via: Literal["session", "key"]
    key_id: str | None = None
    session_id: int | None = None
    csrf_token: str | None = None

    def allows(self, needed: str) -> bool:
        return scope_allows(self.scope, needed)

    @property
    def actor(self) -> str:
        """How the audit log names the caller."""
        return self.email if self.key_id is None else f"{self.email} (key {self.key_id})"
