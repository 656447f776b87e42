"""The API docs page (Swagger UI) served from our own origin, without a CDN.

Swagger UI's files come from the ``swagger-ui-bundle-v2`` package (Swagger UI 5, which
reads OpenAPI 3.1) and are served at ``/docs-static/``. FastAPI's own docs page loads
them from a CDN and starts Swagger UI with an inline script, which the
Content-Security-Policy (:mod:`dpflex.api.security`) forbids; this page starts it from
``/docs-static/dpflex-init.js`` instead, reading the schema's URL from the page. ReDoc
is not served.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

from .pages import render_page

DOCS_URL = "/docs"
STATIC_URL = "/docs-static"
INIT_SCRIPT = "dpflex-init.js"

_INIT_JS = """// Starts Swagger UI on #swagger-ui with the schema named by its data-openapi-url.
window.addEventListener("DOMContentLoaded", () => {
  const root = document.getElementById("swagger-ui");
  window.ui = SwaggerUIBundle({
    url: root.dataset.openapiUrl,
    dom_id: "#swagger-ui",
    layout: "BaseLayout",
    deepLinking: true,
    showExtensions: true,
    showCommonExtensions: true,
    validatorUrl: null,
    presets: [SwaggerUIBundle.presets.apis],
  });
});
"""


def swagger_ui_dir() -> Path:
    """The folder of Swagger UI's files in the ``swagger-ui-bundle-v2`` package."""
    from swagger_ui_bundle import swagger_ui_path

    return Path(str(swagger_ui_path))


def docs_html(*, title: str, openapi_url: str) -> str:
    """The docs page: Swagger UI's CSS and scripts from :data:`STATIC_URL`, no inline
    script."""
    return render_page("api_docs.html", title=title, openapi_url=openapi_url,
                       static_url=STATIC_URL, init_script=INIT_SCRIPT)


def install_docs(app: FastAPI) -> None:
    """Serve ``/docs`` and ``/docs-static/`` on ``app`` (created with ``docs_url=None,
    redoc_url=None``). Call it before the dashboard's catch-all mount at ``/``."""
    html = docs_html(title=app.title, openapi_url=app.openapi_url or "/openapi.json")

    @app.get(DOCS_URL, include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return HTMLResponse(html)

    @app.get(f"{STATIC_URL}/{INIT_SCRIPT}", include_in_schema=False)
    def swagger_ui_init() -> Response:
        return Response(_INIT_JS, media_type="text/javascript")

    app.mount(STATIC_URL, StaticFiles(directory=swagger_ui_dir()), name="docs-static")
