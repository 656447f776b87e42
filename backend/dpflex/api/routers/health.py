"""/api/health: the API answers, the database answers, the queue answers, within
``health_timeout_s``.

The checks run in one background thread of their own (never in the request thread
pool), one check at a time: a request waits for the running check at most
``health_timeout_s`` and reports whatever has not answered by then as down (503). A
stalled database therefore gives 503 in about ``health_timeout_s``, and the first check
after it answers again gives 200. On SQLite the check also takes and releases the write
lock (waiting at most two thirds of ``health_timeout_s``): another process that holds it
stalls every write, so health says so (a single write transaction longer than that shows
as 503 too, while it lasts).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import Future

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from dpflex import __version__
from dpflex.worker.queue import RunQueue

from ..schemas import HealthOut

router = APIRouter(prefix="/api", tags=["health"])


class HealthChecker:
    """Single-flight database and queue checks in a daemon thread. ``database_state``
    answers "ok" or what is wrong (:func:`dpflex.services.health.database_state`)."""

    def __init__(self, database_state: Callable[[], str], queue: RunQueue) -> None:
        self.database_state = database_state
        self.queue = queue
        self._lock = threading.Lock()
        self._running: Future[tuple[str, str]] | None = None

    def _check(self) -> tuple[str, str]:
        database, queue_state = self.database_state(), "ok"
        try:
            self.queue.pending_count()
        except Exception as exc:  # report, do not crash: that is what a health check is for
            queue_state = f"error: {type(exc).__name__}"
        return database, queue_state

    def start(self) -> Future[tuple[str, str]]:
        """The running check, or a new one."""
        with self._lock:
            if self._running is not None and not self._running.done():
                return self._running
            future: Future[tuple[str, str]] = Future()
            future.set_running_or_notify_cancel()  # a caller's timeout must not cancel it

            def run() -> None:
                try:
                    future.set_result(self._check())
                except BaseException as exc:  # pragma: no cover - _check catches
                    future.set_exception(exc)

            threading.Thread(target=run, name="dpflex-health", daemon=True).start()
            self._running = future
            return future


@router.get("/health", response_model=HealthOut,
            responses={503: {"model": HealthOut, "description": "database or queue down"}})
async def health(request: Request) -> HealthOut | JSONResponse:
    checker: HealthChecker = request.app.state.health
    timeout_s: float = request.app.state.settings.health_timeout_s
    try:
        database, queue_state = await asyncio.wait_for(
            asyncio.wrap_future(checker.start()), timeout_s)
    except TimeoutError:
        database = queue_state = f"error: no answer within {timeout_s:g} s"
    body = HealthOut(status="ok" if database == queue_state == "ok" else "degraded",
                     database=database, queue=f"{checker.queue.backend} {queue_state}",
                     version=__version__)
    if body.status != "ok":
        return JSONResponse(body.model_dump(), status_code=503)
    return body
