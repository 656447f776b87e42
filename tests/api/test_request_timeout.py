"""DPFLEX_REQUEST_TIMEOUT_S bounds the wait on the database and the processing, not the
time a client takes to send its body (a ~33 MB upload on a loaded machine must not get
503). The clock is told apart by the order of events, not by thresholds: a body sent over
several timeouts still succeeds, a handler slower than the timeout still gets 503."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import httpx
import pytest

from dpflex.api.database_gate import DatabaseGateMiddleware
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    free_port,
    migrated_settings,
    settings_env,
    wait_healthy,
)

TIMEOUT_S = 0.3


def _app(handler_s: float, got: list[bytes]):
    async def app(scope, receive, send):
        body = b""
        while True:
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body", False):
                break
        got.append(body)
        await asyncio.sleep(handler_s)  # the database at work
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    return app


def _slow_receive(chunks: list[bytes], pause_s: float):
    pending = list(chunks)

    async def receive():
        if not pending:
            await asyncio.sleep(3600)  # no disconnect
        await asyncio.sleep(pause_s)
        chunk = pending.pop(0)
        return {"type": "http.request", "body": chunk, "more_body": bool(pending)}

    return receive


async def _call(gate, chunks: list[bytes], pause_s: float, path: str = "/api/fleets"):
    sent: list[dict] = []

    async def send(message):
        sent.append(message)

    headers = [(b"content-length", str(sum(map(len, chunks))).encode())] if chunks else []
    scope = {
        "type": "http",
        "path": path,
        "method": "POST" if chunks else "GET",
        "headers": headers,
    }
    receive = _slow_receive(chunks, pause_s) if chunks else _slow_receive([b""], 0)
    await gate(scope, receive, send)
    return sent[0]["status"], b"".join(m.get("body", b"") for m in sent[1:])


def test_a_body_sent_over_many_timeouts_is_not_cut_short() -> None:
    got: list[bytes] = []
    gate = DatabaseGateMiddleware(
        _app(0.0, got), concurrency=1, wait_s=TIMEOUT_S, request_timeout_s=TIMEOUT_S
    )
    chunks = [bytes([k]) * 1000 for k in range(10)]  # 10 x 0.1 s: over 3 timeouts
    status, body = asyncio.run(_call(gate, chunks, TIMEOUT_S / 3))
    assert (status, body) == (200, b"ok")
    assert got == [b"".join(chunks)]  # the app saw the whole body, in order


def test_a_handler_slower_than_the_timeout_after_its_body_still_gets_503() -> None:
    gate = DatabaseGateMiddleware(
        _app(30 * TIMEOUT_S, []), concurrency=1, wait_s=TIMEOUT_S, request_timeout_s=TIMEOUT_S
    )
    status, body = asyncio.run(_call(gate, [b"x" * 100], 0.0))
    assert status == 503
    payload = json.loads(body)
    assert payload["error"] == "DatabaseUnavailableError"
    assert "counted from the end of the request body" in payload["detail"]


def test_a_slow_upload_holds_no_database_slot() -> None:
    gate = DatabaseGateMiddleware(
        _app(0.0, []), concurrency=1, wait_s=TIMEOUT_S, request_timeout_s=TIMEOUT_S
    )
    order: list[str] = []

    async def main() -> None:
        async def upload() -> None:
            await _call(gate, [b"a"] * 10, TIMEOUT_S / 3)
            order.append("upload done")

        task = asyncio.create_task(upload())
        await asyncio.sleep(TIMEOUT_S)  # the upload is under way
        status, _ = await _call(gate, [], 0.0, path="/api/runs")
        order.append(f"GET {status}")
        await task

    asyncio.run(main())
    # with one slot, the GET got it while the upload was still sending
    assert order == ["GET 200", "upload done"]


def _multipart(csv_text: str, boundary: str = "dpflexslowbody") -> tuple[bytes, str]:
    body = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="name"\r\n\r\nslow\r\n'
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; '
        f'filename="fleet.csv"\r\nContent-Type: text/csv\r\n\r\n{csv_text}\r\n'
        f"--{boundary}--\r\n"
    ).encode()
    return body, f"multipart/form-data; boundary={boundary}"


@pytest.fixture
def serve(tmp_path) -> Iterator[tuple[str, str]]:
    with migrated_settings("sqlite", tmp_path) as settings:
        port = free_port()
        env = settings_env(settings, port=port, embedded_worker=False, request_timeout_s=1.0)
        log = (tmp_path / "serve.log").open("ab")
        proc = subprocess.Popen(
            [sys.executable, "-m", "dpflex.cli", "serve", "--log-level", "warning"],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        base = f"http://127.0.0.1:{port}"
        try:
            key = create_key(settings)
            wait_healthy(base, proc)
            yield base, key
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_a_real_server_takes_an_upload_sent_slower_than_its_request_timeout(serve) -> None:
    base, key = serve
    body, content_type = _multipart(fleet_csv(200))
    pieces = 12
    step = len(body) // pieces + 1

    def slowly() -> Iterator[bytes]:
        for k in range(pieces):
            time.sleep(0.25)  # 12 x 0.25 s = 3 s of sending: 3 x DPFLEX_REQUEST_TIMEOUT_S
            yield body[k * step : (k + 1) * step]

    t0 = time.monotonic()
    with httpx.Client(base_url=base, timeout=60, headers=bearer(key)) as client:
        r = client.post("/api/fleets", content=slowly(), headers={"content-type": content_type})
        took_s = time.monotonic() - t0
        print(
            f"upload of {len(body)} bytes sent over {took_s:.2f} s with a 1 s request "
            f"timeout: {r.status_code}"
        )
        assert r.status_code == 201, r.text
        assert r.json()["buildings"] == 200
        assert client.get(f"/api/fleets/{r.json()['id']}").status_code == 200
