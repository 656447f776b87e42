"""The dashboard: frontend/ as static files when it has index.html (plus the SPA routes
/runs/{id}, /fleets/{id}); otherwise a placeholder page at /. A browser navigation
(Accept: text/html) to an unknown address outside /api is answered 404 with the
dashboard, which shows its own "Page not found"; everything else (the API, scripts,
fetches) keeps the JSON 404."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException
from starlette.responses import Response
from starlette.types import Scope

PLACEHOLDER = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>dpflex</title></head>
<body>
<h1>dpflex</h1>
<p>The dashboard is not installed (no <code>frontend/index.html</code>).
The API is running:</p>
<ul>
<li><a href="/docs">/docs</a> (OpenAPI)</li>
<li><a href="/api/health">/api/health</a></li>
<li><a href="/api/runs">/api/runs</a>, <a href="/api/fleets">/api/fleets</a>,
<a href="/api/profiles">/api/profiles</a></li>
</ul>
<p>Load the demo with <code>curl -X POST http://HOST/api/demo</code>.</p>
</body></html>
"""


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


class DashboardFiles(StaticFiles):
    """frontend/ as static files; an unknown page asked for by a browser gets the
    dashboard (status 404), so the operator sees the dashboard's own not-found page."""

    def __init__(self, *, directory: Path, index: Path) -> None:
        super().__init__(directory=directory, html=True)
        self.index = index

    async def get_response(self, path: str, scope: Scope) -> Response:
        try:
            return await super().get_response(path, scope)
        except HTTPException as exc:
            if exc.status_code == 404 and wants_page(scope):
                return FileResponse(self.index, status_code=404)
            raise


def mount_frontend(app: FastAPI, frontend_dir: Path) -> None:
    index = frontend_dir / "index.html"
    if not index.is_file():
        @app.get("/", response_class=HTMLResponse, include_in_schema=False)
        async def placeholder() -> HTMLResponse:
            return HTMLResponse(PLACEHOLDER)
        return

    @app.get("/runs/{run_id}", include_in_schema=False)
    async def run_page(run_id: str) -> FileResponse:
        return FileResponse(index)

    @app.get("/live/{session_id}", include_in_schema=False)
    async def live_session_page(session_id: str) -> FileResponse:
        return FileResponse(index)

    @app.get("/fleets/{fleet_id}", include_in_schema=False)
    async def fleet_page(fleet_id: str) -> FileResponse:
        return FileResponse(index)

    app.mount("/", DashboardFiles(directory=frontend_dir, index=index), name="frontend")
