"""FastAPI dependencies: authenticate every ``/api`` request and check its scope.

A request is authenticated by ``Authorization: Bearer <API key>`` or, without that
header, by the session cookie. Anonymous -> 401 (:class:`AuthenticationError`); a role or
key scope below what the route needs -> 403 (:class:`PermissionDeniedError`). A write
(any method but GET/HEAD/OPTIONS) made with the session cookie must carry the session's
CSRF token in ``X-CSRF-Token`` and come from our own origin (``Origin``, else
``Referer``), or it is refused with 403 (:class:`CsrfError`) before the route runs.

Routes declare what they need with :data:`Reader`, :data:`Operator`, :data:`Admin` or
:data:`AccountHolder`; the dependency callables carry ``dpflex_scope`` so the app can
check that every ``/api`` route has one and write it into the OpenAPI schema.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable
from datetime import timedelta
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, Request
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer

from dpflex.services.credentials import hashes_match, split_api_key, token_hash
from dpflex.storage import credentials as cred_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database

from .errors import AuthenticationError, CsrfError, PermissionDeniedError
from .principal import Principal, effective_scope

SESSION_COOKIE = "dpflex_session"
CSRF_HEADER = "x-csrf-token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: last_used_at of a key and last_seen_at of a session are written at most this often
TOUCH_INTERVAL = timedelta(seconds=60)

bearer_scheme = HTTPBearer(
    auto_error=False, scheme_name="apiKey", bearerFormat="dpf_<id>_<secret>",
    description="An API key (`POST /api/keys`, `dpflex keys create`) as "
                "`Authorization: Bearer dpf_...`.")
cookie_scheme = APIKeyCookie(
    name=SESSION_COOKIE, auto_error=False, scheme_name="sessionCookie",
    description="The browser session set by `POST /api/session`. Writes also need the "
                "session's CSRF token in `X-CSRF-Token` and a same-origin `Origin`.")


def own_origin(request: Request) -> str:
    return f"{request.url.scheme}://{request.headers.get('host', request.url.netloc)}"


def request_origin(request: Request) -> str | None:
    """The ``Origin`` header, else the origin of ``Referer``, else None."""
    origin = request.headers.get("origin")
    if origin and origin != "null":
        return origin
    if origin == "null":
        return "null"
    referer = request.headers.get("referer")
    if referer:
        parts = urlsplit(referer)
        if parts.scheme and parts.netloc:
            return f"{parts.scheme}://{parts.netloc}"
    return None


def check_same_origin(request: Request) -> None:
    origin = request_origin(request)
    if origin is None:
        raise CsrfError("a write with a session cookie needs an Origin or Referer header")
    if origin != own_origin(request):
        raise CsrfError(f"a write with a session cookie must come from {own_origin(request)}, "
                        f"not {origin}")


def _check_csrf(request: Request, principal: Principal) -> None:
    if request.method in SAFE_METHODS:
        return
    sent = request.headers.get(CSRF_HEADER, "")
    if not sent or principal.csrf_token is None or not hmac.compare_digest(
            sent.encode(), principal.csrf_token.encode()):
        raise CsrfError("a write with a session cookie needs the session's CSRF token in the "
                        "X-CSRF-Token header (GET /api/session returns it)")
    check_same_origin(request)


def _from_key(db: Database, key: str) -> Principal:
    parts = split_api_key(key)
    if parts is None:
        raise AuthenticationError("the Bearer credential is not a dpflex API key (dpf_...)")
    key_id, secret = parts
    with db.read() as session:
        found = cred_repo.key_with_user(session=session, key_id=key_id)
    if found is None or not hashes_match(secret, found[0].secret_hash):
        raise AuthenticationError("unknown API key")
    row, user = found
    now = utcnow()
    if row.revoked_at is not None:
        raise AuthenticationError(f"API key {key_id} has been revoked")
    expires = row.expires_at
    if expires is not None and expires <= now:
        raise AuthenticationError(f"API key {key_id} expired at {expires.isoformat()}")
    last = row.last_used_at
    if last is None or now - last > TOUCH_INTERVAL:
        with db.write() as session:
            cred_repo.mark_key_used(session=session, key_id=key_id, now=now,
                                    older_than=now - TOUCH_INTERVAL)
    return Principal(user_id=user.id, email=user.email, role=user.role,
                     organisation_id=user.organisation_id,
                     scope=effective_scope(user.role, row.scope), via="key", key_id=key_id)


def _from_session(db: Database, token: str) -> Principal:
    with db.read() as session:
        found = cred_repo.session_with_user(session=session, token_hash=token_hash(token))
    if found is None:
        raise AuthenticationError("your session has ended: sign in again")
    row, user = found
    now = utcnow()
    if row.expires_at <= now:
        raise AuthenticationError("your session has expired: sign in again")
    last = row.last_seen_at
    if last is None or now - last > TOUCH_INTERVAL:
        with db.write() as session:
            cred_repo.touch_session(session=session, session_id=row.id, now=now)
    return Principal(user_id=user.id, email=user.email, role=user.role,
                     organisation_id=user.organisation_id, scope=effective_scope(user.role),
                     via="session", session_id=row.id, csrf_token=row.csrf_token)


def authenticate(
    request: Request,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    cookie: Annotated[str | None, Depends(cookie_scheme)],
) -> Principal:
    """The principal of the request (401 without valid credentials; 403 for a cookie
    write without the CSRF token or from another origin)."""
    cached = getattr(request.state, "principal", None)
    if isinstance(cached, Principal):
        return cached
    db: Database = request.app.state.db
    if request.headers.get("authorization"):
        if bearer is None:
            raise AuthenticationError("the Authorization header must be 'Bearer <API key>'")
        principal = _from_key(db, bearer.credentials)
    elif cookie:
        principal = _from_session(db, cookie)
        _check_csrf(request, principal)
    else:
        raise AuthenticationError()
    request.state.principal = principal
    return principal


def check_scope(principal: Principal, needed: str, *, account: bool) -> None:
    """403 (:class:`PermissionDeniedError`) unless ``principal`` may do what needs scope
    ``needed``; with ``account`` (the caller's own credentials) a key must also be of scope
    admin. Called on every request by the dependencies of :func:`_require`."""
    if account and principal.via == "key" and principal.scope != "admin":
        raise PermissionDeniedError(
            f"a key of scope '{principal.scope}' cannot manage credentials; sign in, "
            "or use a key of scope 'admin'")
    if not principal.allows(needed):
        what = f"key of scope '{principal.scope}'" if principal.via == "key" else (
            f"role '{principal.role}'")
        raise PermissionDeniedError(f"this needs scope '{needed}'; your {what} does not "
                                    "allow it")


def _require(needed: str, *, account: bool = False) -> Callable[..., Principal]:
    def dependency(principal: Annotated[Principal, Depends(authenticate)]) -> Principal:
        check_scope(principal, needed, account=account)
        return principal

    dependency.dpflex_scope = "account" if account else needed  # type: ignore[attr-defined]
    dependency.__name__ = f"require_{'account' if account else needed}"
    return dependency


def require_session(principal: Annotated[Principal, Depends(authenticate)]) -> Principal:
    if principal.via != "session":
        raise PermissionDeniedError("this acts on a browser session; an API key has none")
    return principal


require_session.dpflex_scope = "session"  # type: ignore[attr-defined]

#: read: GET of the organisation's objects (viewer, operator, admin; any key scope)
Reader = Annotated[Principal, Depends(_require("read"))]
#: operate: upload, run, cancel, delete (operator, admin; keys of scope operate, admin)
Operator = Annotated[Principal, Depends(_require("operate"))]
#: admin: the organisation's users and audit log (admin; keys of scope admin)
Admin = Annotated[Principal, Depends(_require("admin"))]
#: the caller's own credentials: any signed-in user, or a key of scope admin
AccountHolder = Annotated[Principal, Depends(_require("read", account=True))]
#: a browser session (sign-out, password change)
SessionHolder = Annotated[Principal, Depends(require_session)]

