"""Errors of authentication and authorization (mapped to 401, 403 and 429)."""

from __future__ import annotations

from dpflex.core.errors import DpflexError


class AuthenticationError(DpflexError):
    """No valid credentials: no session cookie or key, or an expired, revoked or unknown
    one (401)."""

    def __init__(self, detail: str = "sign in (session cookie) or send "
                 "'Authorization: Bearer <API key>'") -> None:
        self.detail = detail
        self.headers = {"www-authenticate": 'Bearer realm="dpflex"'}
        super().__init__(detail)


class PermissionDeniedError(DpflexError):
    """Authenticated, but the role or the key's scope does not allow this (403)."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(detail)


class CsrfError(PermissionDeniedError):
    """A write with a session cookie without the CSRF token header, or from another
    origin (403)."""


class TooManyAttemptsError(DpflexError):
    """Too many failed sign-ins for this account or client address (429)."""

    def __init__(self, retry_after_s: int) -> None:
        self.retry_after_s = max(1, int(retry_after_s))
        self.detail = (f"too many failed sign-ins; try again in {self.retry_after_s} s")
        self.headers = {"retry-after": str(self.retry_after_s)}
        super().__init__(self.detail)
