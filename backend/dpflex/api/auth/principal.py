"""The principal of a request: who (user), for whom (organisation), with what rights
(role, and the scope of the credential used)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

# the rules of roles and scopes are the credentials service's
from dpflex.services.credentials import ROLE_SCOPE as ROLE_SCOPE
from dpflex.services.credentials import SCOPE_LEVEL as SCOPE_LEVEL
from dpflex.services.credentials import effective_scope as effective_scope
from dpflex.services.credentials import scope_allows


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
