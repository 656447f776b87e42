"""Security headers on every response, and CORS only when it is configured.

:class:`SecurityHeadersMiddleware` is plain ASGI: it adds its headers to the
``http.response.start`` message and passes every body chunk on untouched, so streamed
responses (``buildings.csv``) stay streamed. :func:`install_security` wraps the whole
middleware stack with it, outside Starlette's ``ServerErrorMiddleware``, so that a 500
and the body-limit 413 carry the headers too.

The Content-Security-Policy allows scripts from our origin only (no inline scripts, no
``eval``): the dashboard is ES modules from ``/js``, Plotly is ``/vendor/plotly.min.js``
and the API docs are Swagger UI from ``/docs-static`` (see :mod:`dpflex.api.docs`).
Plotly and Swagger UI set inline styles, hence ``style-src 'unsafe-inline'``; Plotly's
"download as PNG" needs ``data:`` and ``blob:`` images.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from fastapi import FastAPI
from starlette.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CONTENT_SECURITY_POLICY = "; ".join((
    "default-src 'self'",
    "script-src 'self'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "font-src 'self' data:",
    "connect-src 'self'",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'self'",
    "frame-ancestors 'none'",
))

SECURITY_HEADERS: tuple[tuple[bytes, bytes], ...] = (
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"same-origin"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), payment=()"),
)
"""Added to every HTTP response (a header the response already has is left as it is)."""

HSTS_HEADER: tuple[bytes, bytes] = (b"strict-transport-security", b"max-age=31536000")
"""Added to every response of a request made over https: served over TLS directly, or
through a proxy of ``DPFLEX_TRUSTED_PROXIES`` that says ``X-Forwarded-Proto: https``
(uvicorn then sets the request's scheme, see :mod:`dpflex.api.serving`). Never over plain
http: a browser ignores it there, and a forged header must not pin a site to https."""


class SecurityHeadersMiddleware:
    """Adds :data:`SECURITY_HEADERS` to every HTTP response start, and :data:`HSTS_HEADER`
    to those of https requests."""

    def __init__(self, app: ASGIApp,
                 headers: Sequence[tuple[bytes, bytes]] = SECURITY_HEADERS) -> None:
        self.app = app
        self.headers = tuple(headers)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        extra = (*self.headers, HSTS_HEADER) if scope.get("scheme") == "https" else self.headers

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers.extend(h for h in extra if h[0] not in present)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


def install_security(app: FastAPI, *, cors_origins: Sequence[str]) -> None:
    """Security headers on every response of ``app``; CORS for ``cors_origins`` only
    when there are any (none by default: browsers then refuse cross-origin reads)."""
    if cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(cors_origins),
                           allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["authorization", "content-type"],
                           allow_credentials=False, max_age=600)
    build: Callable[[], ASGIApp] = app.build_middleware_stack

    def build_with_headers() -> ASGIApp:
        return SecurityHeadersMiddleware(build())

    app.build_middleware_stack = build_with_headers  # type: ignore[method-assign]
