"""The dashboard: frontend/ as static files when it has index.html (plus the SPA route
/runs/{id}); otherwise a placeholder page at /."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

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

    app.mount("/", StaticFiles(directory=frontend_dir, html=True), name="frontend")
