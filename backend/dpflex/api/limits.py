"""Request body limit (``DPFLEX_UPLOAD_LIMIT_MB``), enforced before anything is parsed.

A declared ``Content-Length`` above the limit is answered 413 at once, without reading
the body. A body that grows past the limit while it streams (chunked) is answered the same
413 by this middleware the moment it passes the limit, whichever route reads it (FastAPI
turns any error raised while it reads a JSON body into a 400, so the answer cannot be
left to the route); ``receive`` then raises
:class:`~dpflex.api.errors.UploadTooLargeError` to stop the route, and whatever the route
answers after that is dropped.
"""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .errors import UploadTooLargeError, status_and_body


class BodySizeLimitMiddleware:
    def __init__(self, app: ASGIApp, *, limit_bytes: int) -> None:
        self.app = app
        self.limit_bytes = limit_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.limit_bytes:
            await _send_413(send, UploadTooLargeError(self.limit_bytes, declared))
            return
        received = 0
        limit = self.limit_bytes
        started = answered = False

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if answered:
                return  # the 413 has been sent
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        async def limited_receive() -> Message:
            nonlocal received, answered
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    err = UploadTooLargeError(limit)
                    if not started and not answered:
                        answered = True
                        await _send_413(send, err)
                    raise err
            return message

        await self.app(scope, limited_receive, guarded_send)


def _content_length(scope: Scope) -> int | None:
    for key, value in scope.get("headers", []):
        if key == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


async def _send_413(send: Send, err: UploadTooLargeError) -> None:
    status, body = status_and_body(err)
    payload: Any = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": payload})
