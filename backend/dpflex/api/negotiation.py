"""Content negotiation the routers share: whether a request is a browser asking for a
page (then a page answers, else JSON)."""

from __future__ import annotations

from starlette.types import Scope

API_PREFIXES = ("/api/", "/docs", "/openapi.json", "/vendor/")
"""Addresses that are never pages of the dashboard: their 404 stays JSON."""


def wants_page(scope: Scope) -> bool:
    """Whether the request is a browser navigation to a page (GET, Accept: text/html,
    outside the API)."""
    path = str(scope.get("path", ""))
    if scope.get("method") not in ("GET", "HEAD") or path == "/api":
        return False
    if path.startswith(API_PREFIXES):
        return False
    accept = b""
    for name, value in scope.get("headers", []):
        if name == b"accept":
            accept = value
    return b"text/html" in accept
