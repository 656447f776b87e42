"""Bounded waits on the database for every request that uses it.

Sync routes run in anyio's thread pool (40 threads), and so does the file reading of the
dashboard's static files. A database that stalls (accepts connections, never answers)
would hold one of those threads per request until every one is taken, and then even
``/`` and ``/vendor/plotly.min.js`` would wait. This middleware keeps that from
happening:

- at most ``db_concurrency`` requests that use the database run at once (fewer than the
  pool's threads, so static files always find one); a request that cannot get a slot
  within ``database_pool_timeout_s`` is answered 503 at once;
- a request's body is read in full (spooled to a temporary file above 1 MiB) before the
  request takes a slot or its clock starts: the time a client takes to send a large
  upload over a slow link is the client's, not the database's, and it holds no slot;
- a request whose response has not started ``request_timeout_s`` after its body arrived
  is answered 503 (``DatabaseUnavailableError``, the JSON error body); its thread finishes in the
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
import tempfile
import threading
from typing import IO, Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from dpflex.storage.database import watch_caller

from .errors import DatabaseUnavailableError, UploadTooLargeError, status_and_body

log = logging.getLogger(__name__)

DATABASE_FREE = ("/api/health", "/api/templates/", "/api/privacy/")
SPOOL_IN_MEMORY_BYTES = 1 << 20
REPLAY_CHUNK_BYTES = 1 << 16


EVENT_STREAMS = ("/api/runs/", "/api/live/")
"""Prefixes whose ``.../events`` paths are event streams."""


def uses_database(path: str) -> bool:
    """True for the API routes that read or write the database, through this gate: an
    event stream (a run's ``/api/runs/{id}/events``, a live session's
    ``/api/live/{id}/events``) is not, as it would hold a slot for as long as the run or
    the session runs; each of its reads is one short query."""
    return (path.startswith("/api/") and not path.startswith(DATABASE_FREE)
            and not (path.startswith(EVENT_STREAMS) and path.endswith("/events")))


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
        if _has_body(scope):
            body = await _read_body(receive)
            if body is None:
                return  # the client left, or the body was too large (answered 413)
            receive = _replay(body, receive)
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
            "(DPFLEX_REQUEST_TIMEOUT_S, counted from the end of the request body); nothing "
            "was stored"))


def _has_body(scope: Scope) -> bool:
    for key, value in scope.get("headers", []):
        if key == b"transfer-encoding":
            return True
        if key == b"content-length":
            return value.strip() not in (b"0", b"")
    return False


async def _read_body(receive: Receive) -> IO[bytes] | None:
    """The whole request body in a spooled temporary file (rewound); None when the client
    disconnected first or the body passed the size limit (whose 413 has been sent)."""
    body: IO[bytes] = tempfile.SpooledTemporaryFile(max_size=SPOOL_IN_MEMORY_BYTES)
    try:
        while True:
            message = await receive()
            if message["type"] != "http.request":
                body.close()
                return None
            body.write(message.get("body", b""))
            if not message.get("more_body", False):
                break
    except UploadTooLargeError:
        body.close()
        return None
    except BaseException:
        body.close()
        raise
    body.seek(0)
    return body


def _replay(body: IO[bytes], receive: Receive) -> Receive:
    """A ``receive`` that hands the app the spooled body, then (like the server) waits for
    the client to disconnect."""
    size = body.seek(0, 2)
    body.seek(0)

    async def replayed() -> Message:
        if body.closed:
            return await receive()
        chunk = body.read(REPLAY_CHUNK_BYTES)
        more = body.tell() < size
        if not more:
            body.close()
        return {"type": "http.request", "body": chunk, "more_body": more}

    return replayed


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

