"""Bounded waits on the database for every request that uses it.

Sync routes run in anyio's thread pool (40 threads), and so does the file reading of the
dashboard's static files. A database that stalls (accepts connections, never answers)
would hold one of those threads per request until every one is taken, and then even
``/`` and ``/vendor/plotly.min.js`` would wait. This middleware keeps that from
happening:

- at most ``db_concurrency`` requests that use the database run at once (fewer than the
  pool's threads, so static files always find one); a request that cannot get a slot
  within ``database_pool_timeout_s`` is answered 503 at once;
- a request whose response has not started after ``request_timeout_s`` is answered 503
  (``DatabaseUnavailableError``, the JSON error body); its thread finishes in the
  background when the database answers again, and its writes roll back instead of
  committing (:func:`dpflex.storage.database.watch_caller`), so nothing is stored from a
  request that was answered 503, unless its COMMIT was already on its way.

Paths that never touch the database pass straight through: the dashboard's files,
``/vendor/``, ``/api/health`` (bounded by its own timeout), ``/api/templates/``,
``/api/privacy/`` and the OpenAPI pages.
"""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import threading
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from dpflex.storage.database import watch_caller

from .errors import DatabaseUnavailableError, status_and_body

log = logging.getLogger(__name__)

DATABASE_FREE = ("/api/health", "/api/templates/", "/api/privacy/")


def uses_database(path: str) -> bool:
    """True for the API routes that read or write the database."""
    return path.startswith("/api/") and not path.startswith(DATABASE_FREE)


class DatabaseGateMiddleware:
    def __init__(self, app: ASGIApp, *, concurrency: int, wait_s: float,
                 request_timeout_s: float) -> None:
        self.app = app
        self.concurrency = concurrency
        self.wait_s = wait_s
        self.request_timeout_s = request_timeout_s
        self._slots: asyncio.Semaphore | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not uses_database(scope["path"]):
            await self.app(scope, receive, send)
            return
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.concurrency)
        slots = self._slots
        try:
            await asyncio.wait_for(slots.acquire(), self.wait_s)
        except TimeoutError:
            await _send_503(send, DatabaseUnavailableError(
                f"{self.concurrency} requests are already waiting on the database; none "
                f"finished within {self.wait_s:g} s (DPFLEX_DATABASE_POOL_TIMEOUT_S)"))
            return
        gone = threading.Event()
        started = False

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if gone.is_set():
                return  # answered 503 already
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        async def handle() -> None:
            try:
                await self.app(scope, receive, guarded_send)
            finally:
                slots.release()

        context = contextvars.copy_context()
        context.run(watch_caller, gone)
        task = asyncio.get_running_loop().create_task(handle(), context=context)
        done, _ = await asyncio.wait({task}, timeout=self.request_timeout_s)
        if task in done or started:
            await task
            return
        gone.set()
        task.add_done_callback(_log_late_end)
        await _send_503(send, DatabaseUnavailableError(
            f"the database did not answer within {self.request_timeout_s:g} s "
            "(DPFLEX_REQUEST_TIMEOUT_S); nothing was stored"))


def _log_late_end(task: asyncio.Future[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.warning("a request answered 503 (database timeout) ended later with %r",
                    task.exception())


async def _send_503(send: Send, err: DatabaseUnavailableError) -> None:
    status, body = status_and_body(err)
    payload = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode()),
                            (b"retry-after", b"2")]})
    await send({"type": "http.response.body", "body": payload})

