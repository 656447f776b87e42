"""One error body for every 4xx, and the mapping of dpflex errors to status codes.

Body: ``{"error": "<ClassName>", "detail": "...", "file": ..., "row": ..., "column": ...,
"field": ...}`` (keys that do not apply are null):

- ``InputFileError`` (``InvalidFleetError``, ``InvalidProfileError``) -> 422 with file,
  row (1-based data row; the header is row 0) and column
- ``InvalidParameterError`` (``PrivacyParameterError``) -> 422 with field
- ``RequestValidationError`` (malformed JSON, wrong types) -> 422 with field
- ``NotFoundError`` -> 404, ``ConflictError`` -> 409, ``PrivacyBudgetExceededError``
  -> 409 with ``budget`` (the window, spent, remaining), ``PrivacyBudgetNotSetError``
  -> 409, ``UploadTooLargeError`` -> 413,
  ``UnsupportedMediaTypeError`` -> 415, any other ``DpflexError`` -> 400
- a database that refuses, stalls or times out (SQLAlchemy ``OperationalError``,
  ``InterfaceError``, a pool timeout) -> 503 ``DatabaseUnavailableError``
- anything else -> 500 with the same body (``InternalServerError``), never plain text
- ``AuthenticationError`` -> 401 (with ``WWW-Authenticate``), ``PermissionDeniedError``
  (``CsrfError``) -> 403, ``TooManyAttemptsError`` -> 429 (with ``Retry-After``),
  ``QuotaExceededError`` -> 429 (active runs: retry when one ends) or 413 (stored
  bytes, buildings per fleet) with ``field`` naming the quota
"""

from __future__ import annotations

import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException

from dpflex.core.errors import (
    ConflictError,
    DpflexError,
    InputFileError,
    InvalidParameterError,
    NotFoundError,
    PrivacyBudgetExceededError,
    PrivacyBudgetNotSetError,
)
from dpflex.services.errors import (
    AuthenticationError,
    PermissionDeniedError,
    QuotaExceededError,
    TooManyAttemptsError,
)

log = logging.getLogger(__name__)

#: The status of each quota: too many active runs passes (429, as a rate limit); the
#: stored bytes and the buildings per fleet refuse the upload's size (413).
QUOTA_STATUS = {"quota_active_runs": 429}


class UploadTooLargeError(DpflexError):
    """The request body is larger than ``DPFLEX_UPLOAD_LIMIT_MB``."""

    def __init__(self, limit_bytes: int, size_bytes: int | None = None) -> None:
        self.limit_bytes = limit_bytes
        size = f"{size_bytes} bytes" if size_bytes is not None else "more"
        self.detail = (f"the request body ({size}) is larger than the upload limit of "
                       f"{limit_bytes / 1024 / 1024:g} MB (DPFLEX_UPLOAD_LIMIT_MB)")
        super().__init__(self.detail)


class DatabaseUnavailableError(DpflexError):
    """The database refused, stalled or timed out; the request can be retried."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(detail)


class UnsupportedMediaTypeError(DpflexError):
    def __init__(self, content_type: str, accepted: str) -> None:
        self.detail = f"content type '{content_type or 'none'}' is not accepted; send {accepted}"
        super().__init__(self.detail)


def error_body(
    error: str,
    detail: str,
    *,
    file: str | None = None,
    row: int | None = None,
    column: str | None = None,
    field: str | None = None,
) -> dict[str, Any]:
    return {"error": error, "detail": detail, "file": file, "row": row, "column": column,
            "field": field}


#: The errors whose body is their message alone, and their statuses.
PLAIN_STATUS: tuple[tuple[type[DpflexError], int], ...] = (
    (UploadTooLargeError, 413), (UnsupportedMediaTypeError, 415),
    (DatabaseUnavailableError, 503), (AuthenticationError, 401),
    (PermissionDeniedError, 403), (TooManyAttemptsError, 429),
)


def status_and_body(err: DpflexError) -> tuple[int, dict[str, Any]]:
    """The HTTP status and body for a dpflex error."""
    name = type(err).__name__
    if isinstance(err, InputFileError):
        return 422, error_body(name, err.detail, file=err.file, row=err.row, column=err.column)
    if isinstance(err, InvalidParameterError):
        return 422, error_body(name, err.detail, field=err.parameter)
    if isinstance(err, NotFoundError):
        return 404, error_body(name, err.detail, field=err.field)
    if isinstance(err, ConflictError):
        return 409, error_body(name, err.detail, field=err.field)
    if isinstance(err, PrivacyBudgetExceededError):
        return 409, {**error_body(name, err.detail), "budget": err.as_dict()}
    if isinstance(err, PrivacyBudgetNotSetError):
        return 409, error_body(name, err.detail, field="privacy_budget_epsilon_per_day")
    if isinstance(err, QuotaExceededError):
        return QUOTA_STATUS.get(err.quota, 413), error_body(name, err.detail, field=err.quota)
    for kind, status in PLAIN_STATUS:
        if isinstance(err, kind):
            return status, error_body(name, str(err))
    return 400, error_body(name, str(err))


def headers_of(err: DpflexError) -> dict[str, str] | None:
    """The response headers an error needs: how to authenticate after a 401, when to
    retry after a throttled sign-in."""
    if isinstance(err, AuthenticationError):
        return {"www-authenticate": 'Bearer realm="dpflex"'}
    if isinstance(err, TooManyAttemptsError):
        return {"retry-after": str(err.retry_after_s)}
    return None


def _field(loc: tuple[Any, ...]) -> str | None:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    return ".".join(parts) or None


async def _dpflex_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, DpflexError)
    status, body = status_and_body(exc)
    return JSONResponse(body, status_code=status, headers=headers_of(exc))


def json_position(text: str, offset: int) -> tuple[int, int]:
    """Line and column (both from 1) of the character ``offset`` of ``text``."""
    offset = max(0, min(offset, len(text)))
    line = text.count("\n", 0, offset) + 1
    column = offset - (text.rfind("\n", 0, offset) + 1) + 1
    return line, column


async def _validation_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = list(exc.errors())
    first = errors[0] if errors else {}
    loc = tuple(first.get("loc", ()))
    if first.get("type") == "json_invalid" and len(loc) == 2 and isinstance(loc[1], int):
        # the body is not JSON: say where, as a line and column (not a character offset
        # presented as a field)
        text = (await request.body()).decode("utf-8", errors="replace")
        line, column = json_position(text, loc[1])
        reason = str((first.get("ctx") or {}).get("error", "")).strip()
        detail = f"invalid JSON at line {line}, column {column}" + (
            f": {reason[:1].lower() + reason[1:]}" if reason else "")
        return JSONResponse(error_body("RequestValidationError", detail, field="body"),
                            status_code=422)
    detail = "; ".join(
        f"{_field(tuple(e.get('loc', ()))) or 'body'}: {e.get('msg', 'invalid')}" for e in errors
    ) or "invalid request"
    return JSONResponse(
        error_body("RequestValidationError", detail, field=_field(tuple(first.get("loc", ())))),
        status_code=422,
    )


async def _http_handler(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    try:
        name = HTTPStatus(exc.status_code).phrase.replace(" ", "").replace("-", "")
    except ValueError:
        name = "HTTPError"
    return JSONResponse(error_body(name, str(exc.detail)), status_code=exc.status_code,
                        headers=getattr(exc, "headers", None))


async def _database_handler(_request: Request, exc: Exception) -> JSONResponse:
    log.warning("database unavailable: %s", exc)
    err = DatabaseUnavailableError(f"the database is unavailable ({type(exc).__name__}); "
                                   "retry later")
    status, body = status_and_body(err)
    return JSONResponse(body, status_code=status, headers={"retry-after": "2"})


async def _internal_handler(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(error_body("InternalServerError",
                                   f"unexpected {type(exc).__name__}; see the server log"),
                        status_code=500)


def install_error_handlers(app: FastAPI) -> None:
    for database_error in (OperationalError, InterfaceError, PoolTimeoutError):
        app.add_exception_handler(database_error, _database_handler)
    app.add_exception_handler(Exception, _internal_handler)
    app.add_exception_handler(DpflexError, _dpflex_handler)
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(StarletteHTTPException, _http_handler)
