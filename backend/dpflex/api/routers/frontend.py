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

from ..negotiation import wants_page
from ..pages import render_page

PLACEHOLDER = "dashboard_placeholder.html"
"""The page at / when the dashboard is not installed (its template)."""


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
            return HTMLResponse(render_page(PLACEHOLDER))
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
