"""Server-sent events (``text/event-stream``): how the API's event streams write an event
and the response headers they share (a run's progress, a live session's decided steps,
a public live link's releases). Each stream polls the database with one short query per
read, outside the database gate (:mod:`dpflex.api.database_gate`)."""

from __future__ import annotations

import json
from typing import Any

MEDIA_TYPE = "text/event-stream"
HEADERS = {"cache-control": "no-store", "x-accel-buffering": "no"}
"""Never cached, never buffered by a proxy (nginx): each event reaches the client at once."""
POLL_MIN_S = 0.1
"""A stream reads the database at most this often [s]."""


def sse(event: str, data: dict[str, Any], *, event_id: int | str | None = None) -> str:
    """One event: ``event: NAME``, an optional ``id:`` (what a reconnecting client sends
    back as ``Last-Event-ID``) and the data as one line of JSON."""
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"
