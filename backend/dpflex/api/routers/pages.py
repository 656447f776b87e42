"""The dashboard's own routes: Plotly from our origin (no CDN) and the page URLs of the
single-page app (/fleets, /profiles, /new-run, /runs, /compare, /account, /users, /audit, /live;
/runs/{id} and /live/{id} are in ``frontend.py``), each answered with frontend/index.html."""

from __future__ import annotations

import gzip
import hashlib
from functools import lru_cache
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, Response
from starlette.concurrency import run_in_threadpool

from dpflex.core.errors import NotFoundError

from ..deps import SettingsDep

router = APIRouter(include_in_schema=False)

PAGES = ("fleets", "profiles", "new-run", "runs", "compare", "sign-in", "account", "users",
         "audit", "live")


def plotly_js_path() -> Path:
    """plotly.min.js as shipped by the ``plotly`` Python package."""
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


@lru_cache(maxsize=1)
def _plotly_js() -> tuple[bytes, bytes, str]:
    raw = plotly_js_path().read_bytes()
    return raw, gzip.compress(raw, compresslevel=6), hashlib.sha256(raw).hexdigest()[:16]


def warm_plotly_js() -> None:
    """Read and compress plotly.min.js now, in a background thread (the first page view
    then does not wait for it)."""
    import threading

    threading.Thread(target=_plotly_js, name="dpflex-plotly-warm", daemon=True).start()


@router.get("/vendor/plotly.min.js")
async def plotly_js(request: Request) -> Response:
    # async, so it never waits for a thread of the pool that database requests use; the
    # file is read and compressed once, in a thread
    cached = _plotly_js.cache_info().currsize > 0
    raw, packed, digest = _plotly_js() if cached else await run_in_threadpool(_plotly_js)
    etag = f'"{digest}"'
    headers = {"cache-control": "public, max-age=86400", "etag": etag, "vary": "accept-encoding"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(packed, media_type="text/javascript",
                        headers={**headers, "content-encoding": "gzip"})
    return Response(raw, media_type="text/javascript", headers=headers)


def _index(settings: SettingsDep, page: str) -> FileResponse:
    index = settings.frontend_dir / "index.html"
    if not index.is_file():
        raise NotFoundError("page", page)
    return FileResponse(index)


def _page_route(page: str) -> None:
    async def handler(settings: SettingsDep) -> FileResponse:
        return _index(settings, page)

    handler.__name__ = f"page_{page.replace('-', '_')}"
    router.add_api_route(f"/{page}", handler, methods=["GET"])


for _page in PAGES:
    _page_route(_page)
