"""Capability tokens (no HTTP, no SQL): 256 random bits, URL-safe; only their SHA-256 is
stored. Session, CSRF and sign-in link tokens (``dpflex.api.auth``) and release links
(:mod:`dpflex.services.releases`) are made here."""

from __future__ import annotations

import hashlib
import secrets

TOKEN_BYTES = 32


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_hash(token: str) -> str:
    """SHA-256 (hex) of a token or key secret: what the database keeps."""
    return hashlib.sha256(token.encode()).hexdigest()
