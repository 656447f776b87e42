"""``create_app(settings)``: the FastAPI application.

The lifespan creates the engine, checks that the database is migrated (giving up with a
clear message after ``startup_timeout_s`` when the database does not answer, so the
server exits instead of hanging), opens the queue and, unless ``embedded_worker`` is off,
starts a worker (Huey consumer threads and the reaper) in this process; on shutdown it
stops the worker (a running run is given back to the queue) and closes everything.
Nothing is created at import time.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from functools import partial

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from dpflex import __version__
from dpflex.config import Settings, get_settings
from dpflex.services.health import database_state
from dpflex.storage.database import Database
from dpflex.storage.schema_version import check_current_within
from dpflex.worker.queue import RunQueue
from dpflex.worker.service import WorkerService

from .auth.routes import check_every_route_is_guarded, install_scoped_openapi
from .database_gate import DatabaseGateMiddleware
from .docs import install_docs
from .errors import install_error_handlers
from .limits import BodySizeLimitMiddleware
from .routers import (
    audit,
    buildings,
    demo,
    figures,
    fleets,
    forecasts,
    health,
    keys,
    live,
    meta,
    organisation,
    pages,
    privacy,
    profiles,
    public,
    public_live,
    pv_sources,
    releases,
    runs,
    session,
    templates,
    users,
)
from .routers.frontend import mount_frontend
from .routers.health import HealthChecker
from .security import install_security

log = logging.getLogger(__name__)

DESCRIPTION = """Privacy-preserving aggregation of controllable loads to follow solar PV.

Upload a fleet and a profile, queue a run, follow its progress, download the same files
`dpflex simulate` writes. Errors are `{"error", "detail", "file", "row", "column",
"field"}`.

Every `/api` route but `GET /api/health`, `POST /api/session` and the first-run link
needs a session cookie (`POST /api/session`) or `Authorization: Bearer <API key>`
(`POST /api/keys`); `x-dpflex-scope` on each operation says which scope it needs.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API for ``settings`` (default: :func:`dpflex.config.get_settings`)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database.from_settings(settings)
        try:
            await run_in_threadpool(check_current_within, db.engine, settings,
                                    settings.startup_timeout_s)
            queue = RunQueue.from_settings(settings)
        except Exception:
            db.dispose()
            raise
        worker: WorkerService | None = None
        if settings.embedded_worker:
            worker = WorkerService(db=db, queue=queue, settings=settings,
                                   signal_handlers=False)
            worker.start()
        app.state.db, app.state.queue, app.state.worker = db, queue, worker
        app.state.health = HealthChecker(
            partial(database_state, db, write_wait_s=settings.health_timeout_s * 2 / 3),
            queue)
        pages.warm_plotly_js()
        try:
            yield
        finally:
            if worker is not None:
                await run_in_threadpool(worker.stop)
            queue.close()
            db.dispose()

    app = FastAPI(title="dpflex", version=__version__, description=DESCRIPTION,
                  lifespan=lifespan, docs_url=None, redoc_url=None)
    app.state.settings = settings
    install_error_handlers(app)
    app.add_middleware(DatabaseGateMiddleware, concurrency=settings.db_concurrency,
                       wait_s=settings.database_pool_timeout_s,
                       request_timeout_s=settings.request_timeout_s)
    app.add_middleware(BodySizeLimitMiddleware, limit_bytes=settings.upload_limit_bytes)
    install_security(app, cors_origins=settings.cors_origins)
    for module in (health, session, keys, users, audit, organisation, pv_sources, fleets,
                   profiles,
                   forecasts, runs, releases, demo, figures, buildings, privacy, templates,
                   pages, public, live, public_live, meta):
        app.include_router(module.router)
    install_docs(app)
    check_every_route_is_guarded(app)
    install_scoped_openapi(app)
    mount_frontend(app, settings.frontend_dir)
    return app
