"""The plant's telemetry outbox (plant/sender.py) against a real HTTP server on loopback:
a post that finds no server, or one answering 503, is tried again with a growing pause
and delivered once the server is back (logged both times); a refusal is not retried."""

from __future__ import annotations

import io
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from dpflex.plant import sender as sender_module
from dpflex.plant.client import LiveClient
from dpflex.plant.sender import TelemetrySender
from service_support import free_port

HANG_GUARD_S = 60.0


class _Api(BaseHTTPRequestHandler):
    answers: list[int] = []  # statuses to answer, in order; then 200
    bodies: list[dict] = []

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        status = type(self).answers.pop(0) if type(self).answers else 200
        if status == 200:
            type(self).bodies.append(body)
        payload = json.dumps({"accepted": len(body["buildings"]), "duplicates": 0,
                              "late": 0} if status == 200 else {"detail": "no"}).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(payload)))
        self.end_headers()
        self.wfile.write(payload)

    def log_message(self, *args: object) -> None:
        pass


def _serve(port: int) -> ThreadingHTTPServer:
    httpd = ThreadingHTTPServer(("127.0.0.1", port), _Api)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def _wait(check, what: str) -> None:
    deadline = time.monotonic() + HANG_GUARD_S
    while not check():
        assert time.monotonic() < deadline, f"timeout waiting for {what}"
        time.sleep(0.02)


@pytest.fixture(autouse=True)
def _fresh_api(monkeypatch):
    _Api.answers, _Api.bodies = [], []
    monkeypatch.setattr(sender_module, "UNREACHABLE_RETRY_S", 0.05)
    monkeypatch.setattr(sender_module, "UNREACHABLE_MAX_RETRY_S", 0.2)


READING = {"building_id": "b001", "valid_at": "2024-07-01T12:00:00Z", "temp_indoor_c": 23.0}


def test_a_post_that_finds_no_server_is_delivered_when_the_server_comes_up():
    port = free_port()
    errors, stop = io.StringIO(), threading.Event()
    sender = TelemetrySender(LiveClient(f"http://127.0.0.1:{port}", "k", timeout_s=5), 1,
                             stop=stop, errors=errors)
    sender.start()
    sender.send(time.time(), [], [READING])
    # down for more tries than the five a post used to get
    _wait(lambda: sender.totals.retries >= 10, "ten failed tries")
    httpd = _serve(port)
    try:
        _wait(lambda: sender.totals.posts == 1, "the post delivered")
    finally:
        sender.close(timeout_s=1)
        httpd.shutdown()
        httpd.server_close()
    assert _Api.bodies == [{"meter": [], "buildings": [READING]}]
    t = sender.totals
    assert (t.accepted, t.unreachable, t.refused) == (1, 0, 0), t
    log = errors.getvalue()
    assert "server unavailable, retrying with backoff" in log and "server back" in log, log


def test_503_is_retried_and_422_is_not():
    port = free_port()
    httpd = _serve(port)
    errors, stop = io.StringIO(), threading.Event()
    sender = TelemetrySender(LiveClient(f"http://127.0.0.1:{port}", "k", timeout_s=5), 1,
                             stop=stop, errors=errors)
    sender.start()
    try:
        _Api.answers = [503, 503, 503]
        sender.send(time.time(), [], [READING])
        _wait(lambda: sender.totals.posts == 1, "the post delivered after three 503")
        _Api.answers = [422]
        sender.send(time.time(), [], [READING])
        _wait(lambda: sender.totals.refused == 1, "the refusal counted")
    finally:
        sender.close(timeout_s=1)
        httpd.shutdown()
        httpd.server_close()
    assert len(_Api.bodies) == 1 and _Api.answers == []
    assert sender.totals.retried == 1 and sender.totals.posts == 1, sender.totals
