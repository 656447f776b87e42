"""/api/session: sign in (e-mail and password, or the first-run one-time link), who am
I, sign out; /api/users/me/password: change the password (ends every session)."""

from __future__ import annotations

from datetime import datetime

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse, RedirectResponse
from starlette.concurrency import run_in_threadpool

from dpflex.services import accounts

from ..account_presenters import user_out
from ..account_schemas import (
    OrganisationOut,
    PasswordChangeOut,
    PasswordIn,
    SessionIn,
    SessionOut,
)
from ..audit import actor_of, client_addr
from ..auth.dependencies import SESSION_COOKIE, Reader, SessionHolder, check_same_origin
from ..auth.errors import AuthenticationError
from ..auth.principal import effective_scope
from ..deps import DbDep, SettingsDep
from ..pages import render_page
from ..schemas import ERROR_RESPONSES

router = APIRouter(prefix="/api", tags=["session"])

_SESSION_RESPONSES = {
    **ERROR_RESPONSES,
    429: {"description": "too many failed sign-ins (see Retry-After)"},
}


def _set_cookie(request: Request, response: Response, new: accounts.NewSession,
                ttl_s: float) -> None:
    response.set_cookie(SESSION_COOKIE, new.token, max_age=int(ttl_s), path="/",
                        httponly=True, samesite="lax", secure=request.url.scheme == "https")


def _clear_cookie(request: Request, response: Response) -> None:
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="lax",
                           secure=request.url.scheme == "https")


def _session_out(db: DbDep, user_id: int, *, via: str, scope: str, csrf: str | None,
                 expires_at: datetime | None, key_id: str | None) -> SessionOut:
    user, org = accounts.user_and_organisation(db, user_id)
    return SessionOut(user=user_out(user), organisation=OrganisationOut(id=org.id, name=org.name),
                      via=via, scope=scope, csrf_token=csrf,  # type: ignore[arg-type]
                      expires_at=expires_at, key_id=key_id)


@router.post("/session", response_model=SessionOut, responses=_SESSION_RESPONSES,
             summary="Sign in with e-mail and password (sets the session cookie)")
async def post_session(body: SessionIn, request: Request, response: Response, db: DbDep,
                       settings: SettingsDep) -> SessionOut:
    if request.headers.get("origin") or request.headers.get("referer"):
        check_same_origin(request)
    new = await run_in_threadpool(accounts.sign_in, db, settings, email=body.email,
                                  password=body.password, client_addr=client_addr(request))
    _set_cookie(request, response, new, settings.session_ttl_h * 3600)
    return await run_in_threadpool(
        _session_out, db, new.user.id, via="session",
        scope=effective_scope(new.user.role), csrf=new.csrf_token,
        expires_at=new.expires_at, key_id=None)


@router.get("/session", response_model=SessionOut, responses=ERROR_RESPONSES,
            summary="Who is signed in (and the session's CSRF token)")
def get_session(principal: Reader, db: DbDep) -> SessionOut:
    return _session_out(db, principal.user_id, via=principal.via, scope=principal.scope,
                        csrf=principal.csrf_token, expires_at=None, key_id=principal.key_id)


@router.delete("/session", status_code=204, responses=ERROR_RESPONSES,
               summary="Sign out (ends this browser session)")
def delete_session(principal: SessionHolder, request: Request, db: DbDep) -> Response:
    token = request.cookies.get(SESSION_COOKIE, "")
    accounts.end_session(db, token, actor_of(principal, request))
    response = Response(status_code=204)
    _clear_cookie(request, response)
    return response


FIRST_SIGN_IN_PAGE = "/account?welcome=1"
"""Where the one-time link lands: the account page, prompting for a first password."""


def _accepts_html(request: Request) -> bool:
    return "text/html" in request.headers.get("accept", "")


def _link_refused_page(detail: str) -> str:
    """The page a browser sees for an unknown, used or expired sign-in link."""
    return render_page("sign_in_link_refused.html", reason=detail[:1].upper() + detail[1:])


@router.get("/session/link/{token}", status_code=303, responses={
    303: {"description": "signed in: the session cookie is set, on to the dashboard"},
    401: ERROR_RESPONSES[401]},
    summary="Sign in with the one-time link `dpflex serve` prints on first run")
def get_session_link(token: str, request: Request, db: DbDep, settings: SettingsDep
                     ) -> Response:
    try:
        new = accounts.sign_in_with_link(db, settings, token, client_addr(request))
    except AuthenticationError as err:
        if not _accepts_html(request):
            raise
        return Response(_link_refused_page(err.detail), status_code=401,
                        media_type="text/html; charset=utf-8",
                        headers={"referrer-policy": "no-referrer", "cache-control": "no-store"})
    # the link's user has no password yet: the account page asks for one first
    response = RedirectResponse(FIRST_SIGN_IN_PAGE, status_code=303,
                                headers={"referrer-policy": "no-referrer",
                                         "cache-control": "no-store"})
    _set_cookie(request, response, new, settings.session_ttl_h * 3600)
    return response


@router.post("/users/me/password", response_model=PasswordChangeOut,
             responses=ERROR_RESPONSES,
             summary="Set or change your password; every session of yours ends (sign in "
                     "again); the answer says how many API keys were revoked (by default "
                     "all of yours when a password is replaced, none for a first password)")
async def post_password(body: PasswordIn, principal: SessionHolder, request: Request,
                        db: DbDep) -> Response:
    ended, revoked = await run_in_threadpool(  # the numbers are audited with the change
        accounts.change_password, db, user_id=principal.user_id,
        current_password=body.current_password, new_password=body.new_password,
        revoke_api_keys=body.revoke_api_keys, actor=actor_of(principal, request))
    response = JSONResponse(PasswordChangeOut(sessions_ended=ended,
                                              api_keys_revoked=revoked).model_dump())
    _clear_cookie(request, response)
    return response


