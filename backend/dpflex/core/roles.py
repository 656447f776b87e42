"""Who may do what: a user's role in their organisation and the scope an API key (or a
session) acts with, in increasing order of what they allow."""

from __future__ import annotations

import enum


class Role(enum.StrEnum):
    """A user's role in their organisation: read; also upload, run, cancel, delete; also
    the organisation's users and keys."""

    VIEWER = "viewer"
    OPERATOR = "operator"
    ADMIN = "admin"


class Scope(enum.StrEnum):
    """What an API key may do (never above its user's role)."""

    READ = "read"
    OPERATE = "operate"
    ADMIN = "admin"


#: Scopes in increasing order of what they allow.
SCOPE_LEVEL = {Scope.READ.value: 1, Scope.OPERATE.value: 2, Scope.ADMIN.value: 3}
#: The scope a role grants (a key's scope is at most its user's).
ROLE_SCOPE = {Role.VIEWER.value: Scope.READ.value, Role.OPERATOR.value: Scope.OPERATE.value,
              Role.ADMIN.value: Scope.ADMIN.value}


def key_scopes(role: str) -> tuple[str, ...]:
    """The scopes a user with ``role`` may give an API key of theirs, weakest first."""
    return tuple(s for s, level in SCOPE_LEVEL.items()
                 if level <= SCOPE_LEVEL[ROLE_SCOPE[role]])
