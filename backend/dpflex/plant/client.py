"""The plant's HTTP client of the live API (docs/live.md), on the standard library: the
session (its clock and state), posting telemetry, and reading commands since a sequence
number. Authenticated with an API key (``Authorization: Bearer``)."""

from __future__ import annotations

import http.client
import json
import urllib.error
import urllib.request
from typing import Any


class LiveApiError(Exception):
    """An answer other than 2xx (``status``), or no answer at all (``status`` 0)."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(f"HTTP {status}: {detail}" if status else detail)
        self.status = status
        self.detail = detail


class LiveClient:
    """``GET /api/live/{id}``, ``POST /api/live/{id}/telemetry`` and
    ``GET /api/live/{id}/commands?since=N`` of the server at ``url``."""

    def __init__(self, url: str, key: str, *, timeout_s: float = 30.0) -> None:
        self.url = url.rstrip("/")
        self.key = key
        self.timeout_s = timeout_s

    def _request(self, method: str, path: str, body: Any = None) -> Any:
        data = None if body is None else json.dumps(body).encode("utf-8")
        request = urllib.request.Request(self.url + path, data=data, method=method)
        request.add_header("Authorization", f"Bearer {self.key}")
        request.add_header("Accept", "application/json")
        if data is not None:
            request.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(request, timeout=self.timeout_s) as answer:
                raw = answer.read()
        except urllib.error.HTTPError as err:
            detail = err.read().decode("utf-8", errors="replace")[:2000]
            raise LiveApiError(err.code, detail) from err
        except (urllib.error.URLError, OSError, http.client.HTTPException) as err:
            # no server, or one that went away mid-answer (IncompleteRead, BadStatusLine)
            raise LiveApiError(0, f"{method} {path}: {type(err).__name__}: {err}") from err
        try:
            return json.loads(raw) if raw else None
        except ValueError as err:  # a body cut short
            raise LiveApiError(0, f"{method} {path}: unreadable answer: {err}") from err

    def session(self, session_id: int) -> dict[str, Any]:
        """The session: its clock (start_at, step_minutes, steps, speed, the wall instant
        it started) and its status."""
        answer: dict[str, Any] = self._request("GET", f"/api/live/{session_id}")
        return answer

    def post_telemetry(self, session_id: int, meter: list[dict[str, Any]],
                       buildings: list[dict[str, Any]]) -> dict[str, Any]:
        """Post meter and building rows; the answer counts accepted, duplicates, late."""
        answer: dict[str, Any] = self._request(
            "POST", f"/api/live/{session_id}/telemetry",
            {"meter": meter, "buildings": buildings})
        return answer

    def commands_since(self, session_id: int, since: int) -> dict[str, Any]:
        """The commands with a sequence number above ``since``, and ``next_since``."""
        answer: dict[str, Any] = self._request(
            "GET", f"/api/live/{session_id}/commands?since={int(since)}")
        return answer
