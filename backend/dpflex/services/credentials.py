"""Credentials: tokens, API keys, password hashes and what a role or a key's scope allows
(no HTTP, no SQL).

- Session tokens, CSRF tokens and one-time link tokens: 256 random bits, URL-safe; only
  their SHA-256 is stored (made by :mod:`dpflex.services.tokens`, as release links are).
- API keys: ``dpf_<key id>_<secret>``: the key id (48 random bits, hex) is public and
  finds the row, the secret (192 random bits) is stored as its SHA-256 and compared in
  constant time. A fast hash is enough for a random 192-bit secret; Argon2 is for
  passwords, which people choose.
- Passwords: Argon2id (pwdlib, its default parameters). Checking a sign-in for an
  unknown e-mail verifies against a dummy hash, so it costs the same time.
"""

from __future__ import annotations

import hmac
import secrets
from functools import lru_cache

from pwdlib import PasswordHash
from pwdlib.hashers.argon2 import Argon2Hasher

from dpflex.core.roles import ROLE_SCOPE as ROLE_SCOPE
from dpflex.core.roles import SCOPE_LEVEL as SCOPE_LEVEL

# the tokens are the services' too (release links): made in one place
from dpflex.services.tokens import new_token as new_token
from dpflex.services.tokens import token_hash as token_hash

KEY_PREFIX = "dpf_"
KEY_ID_BYTES = 6
KEY_SECRET_BYTES = 24
MIN_PASSWORD_CHARS = 10
MAX_PASSWORD_CHARS = 1024



def scope_allows(granted: str, needed: str) -> bool:
    return SCOPE_LEVEL[granted] >= SCOPE_LEVEL[needed]


def effective_scope(role: str, key_scope: str | None = None) -> str:
    """What a user of ``role`` may do with a key of ``key_scope`` (None: a session):
    the lower of the two, so lowering a user's role lowers their keys at once."""
    granted = ROLE_SCOPE[role]
    if key_scope is None or SCOPE_LEVEL[key_scope] >= SCOPE_LEVEL[granted]:
        return granted
    return key_scope


def hashes_match(secret: str, stored_hash: str) -> bool:
    return hmac.compare_digest(token_hash(secret), stored_hash)


def new_api_key() -> tuple[str, str]:
    """A new key: (key id, the whole key ``dpf_<id>_<secret>``)."""
    key_id = secrets.token_hex(KEY_ID_BYTES)
    return key_id, f"{KEY_PREFIX}{key_id}_{secrets.token_urlsafe(KEY_SECRET_BYTES)}"


def split_api_key(key: str) -> tuple[str, str] | None:
    """(key id, secret) of a well-formed key, else None."""
    if not key.startswith(KEY_PREFIX):
        return None
    key_id, sep, secret = key[len(KEY_PREFIX):].partition("_")
    if not sep or len(key_id) != 2 * KEY_ID_BYTES or not secret or len(secret) > 200:
        return None
    if any(c not in "0123456789abcdef" for c in key_id):
        return None
    return key_id, secret


@lru_cache(maxsize=1)
def _hasher() -> PasswordHash:
    return PasswordHash((Argon2Hasher(),))


@lru_cache(maxsize=1)
def _dummy_hash() -> str:
    return _hasher().hash(secrets.token_urlsafe(16))


def hash_password(password: str) -> str:
    """Argon2id PHC string of ``password``."""
    return _hasher().hash(password)


def verify_password(password: str, password_hash: str | None) -> bool:
    """Whether ``password`` matches; a missing hash (unknown user, or no password set)
    is checked against a dummy hash first, so every answer takes as long."""
    if password_hash is None:
        _hasher().verify(password, _dummy_hash())
        return False
    try:
        return bool(_hasher().verify(password, password_hash))
    except Exception:  # a malformed stored hash never signs anyone in
        return False


def password_problem(password: str) -> str | None:
    """Why ``password`` is not acceptable, or None."""
    if len(password) < MIN_PASSWORD_CHARS:
        return f"must have at least {MIN_PASSWORD_CHARS} characters"
    if len(password) > MAX_PASSWORD_CHARS:
        return f"must have at most {MAX_PASSWORD_CHARS} characters"
    return None
