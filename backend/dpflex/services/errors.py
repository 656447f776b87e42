"""Errors the services raise beyond the domain's (``dpflex.core.errors``): quotas and
credentials. No HTTP status or header: ``dpflex.api.errors`` maps them."""

from __future__ import annotations

from dpflex.core.errors import DpflexError


class QuotaExceededError(DpflexError):
    """A per-organisation quota would be exceeded: active runs, stored bytes or buildings
    per fleet. ``quota`` names it (the ``DPFLEX_QUOTA_*`` setting, lower case)."""

    def __init__(self, quota: str, detail: str) -> None:
        self.quota = quota
        self.detail = detail
        super().__init__(detail)


class AuthenticationError(DpflexError):
    """No valid credentials: no session or key, or an expired, revoked or unknown one,
    or a wrong e-mail or password."""

    def __init__(self, detail: str = "sign in (session cookie) or send "
                 "'Authorization: Bearer <API key>'") -> None:
        self.detail = detail
        super().__init__(detail)


class PermissionDeniedError(DpflexError):
    """Authenticated, but the role or the key's scope does not allow this."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(detail)


class TooManyAttemptsError(DpflexError):
    """Too many failed sign-ins for this account or client address; the next attempt may
    come in ``retry_after_s`` seconds."""

    def __init__(self, retry_after_s: int) -> None:
        self.retry_after_s = max(1, int(retry_after_s))
        self.detail = (f"too many failed sign-ins; try again in {self.retry_after_s} s")
        super().__init__(self.detail)
