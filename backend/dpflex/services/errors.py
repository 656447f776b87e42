"""Errors the services raise beyond those of the core and of storage."""

from __future__ import annotations

from dpflex.core.errors import DpflexError


class QuotaExceededError(DpflexError):
    """A per-organisation quota would be exceeded: active runs (429), stored bytes or
    buildings per fleet (413). ``quota`` names it (the ``DPFLEX_QUOTA_*`` setting)."""

    def __init__(self, quota: str, detail: str, *, status: int) -> None:
        self.quota = quota
        self.status = status
        self.detail = detail
        super().__init__(detail)
