"""How every public answer (a release's link, a live session's link) is sent: not
indexed, never sent on as a referrer, revalidated on every use, so a revoked link ends at
once even behind a cache."""

from __future__ import annotations

import hashlib

from fastapi import Request
from fastapi.responses import Response

PUBLIC_HEADERS = {"x-robots-tag": "noindex, nofollow, noarchive",
                  "referrer-policy": "no-referrer"}
"""Every public answer: not indexed, never sent on as a referrer."""


def public_answer(
    request: Request, body: bytes, media_type: str, extra: dict[str, str] | None = None
) -> Response:
    """``body`` revalidated on every use (``no-cache`` with an ETag; 304 when it matches
    ``If-None-Match``)."""
    etag = f'"{hashlib.sha256(body).hexdigest()[:32]}"'
    headers = {**PUBLIC_HEADERS, "cache-control": "public, no-cache", "etag": etag,
               **(extra or {})}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    return Response(body, media_type=media_type, headers=headers)
