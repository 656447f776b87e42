"""Which scope each ``/api`` route needs: checked when the app is built (a route without
an authorization dependency is a start-up error, not a silent hole) and written into
the OpenAPI schema as ``x-dpflex-scope``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from fastapi import FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute, iter_route_contexts

#: The only /api routes an anonymous caller may use.
PUBLIC_ROUTES = frozenset({("GET", "/api/health"), ("POST", "/api/session"),
                           ("GET", "/api/session/link/{token}")})


def _walk(dependant: Dependant) -> Iterator[Dependant]:
    for dep in dependant.dependencies:
        yield dep
        yield from _walk(dep)


def route_scope(route: Any) -> str | None:
    """"read", "operate", "admin", "account", "session", or None (no authorization)."""
    for dep in _walk(route.dependant):
        scope = getattr(dep.call, "dpflex_scope", None)
        if scope is not None:
            return str(scope)
    return None


def api_routes(app: FastAPI) -> Iterator[tuple[str, Any]]:
    """(method, route) of every API route under /api (routes of included routers too)."""
    for route in iter_route_contexts(app.routes):
        if not isinstance(route.original_route, APIRoute):
            continue
        if route.path and route.path.startswith("/api"):
            for method in sorted(route.methods or ()):
                yield method, route


def check_every_route_is_guarded(app: FastAPI) -> None:
    unguarded = [f"{method} {route.path}" for method, route in api_routes(app)
                 if (method, route.path) not in PUBLIC_ROUTES and route_scope(route) is None]
    if unguarded:
        raise RuntimeError("these /api routes have no authorization dependency: "
                           + ", ".join(unguarded))


def install_scoped_openapi(app: FastAPI) -> None:
    """``app.openapi()`` with ``x-dpflex-scope`` on every operation ("public" for the
    anonymous ones)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version,
                             description=app.description, routes=app.routes)
        for method, route in api_routes(app):
            operation = schema.get("paths", {}).get(route.path, {}).get(method.lower())
            if operation is None:
                continue
            public = (method, route.path) in PUBLIC_ROUTES
            operation["x-dpflex-scope"] = "public" if public else route_scope(route)
            if public:
                operation.pop("security", None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
