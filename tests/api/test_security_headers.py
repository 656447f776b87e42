"""Security headers on every kind of response (API JSON, errors, 404s, the body-limit
413, a 500, dashboard files, Plotly, the docs, a streamed CSV), streamed bodies passed on
chunk by chunk, and CORS only when DPFLEX_CORS_ORIGINS names origins."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.api.security import SecurityHeadersMiddleware
from dpflex.config import Settings
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    migrated_settings,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"
EXPECTED = {
    "x-content-type-options": "nosniff",
    "x-frame-options": "DENY",
    "referrer-policy": "same-origin",
}


def _csp(value: str) -> dict[str, list[str]]:
    directives = {}
    for part in value.split(";"):
        words = part.split()
        if words:
            directives[words[0]] = words[1:]
    return directives


def assert_security_headers(response) -> None:
    for name, value in EXPECTED.items():
        assert response.headers.get(name) == value, (response.url, name, response.headers)
    csp = _csp(response.headers["content-security-policy"])
    assert csp["script-src"] == ["'self'"], csp  # no inline scripts, no eval
    assert csp["frame-ancestors"] == ["'none'"]
    assert csp["default-src"] == ["'self'"] and csp["object-src"] == ["'none'"]
    assert csp["style-src"] == ["'self'", "'unsafe-inline'"]  # Plotly's inline styles


@pytest.fixture
def settings(tmp_path: Path) -> Iterator[Settings]:
    with migrated_settings("sqlite", tmp_path, frontend_dir=FRONTEND) as s:
        yield s


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    app = create_app(settings.model_copy(update={"upload_limit_mb": 1.0}))

    @app.get("/api/test-boom", include_in_schema=False)
    def boom() -> None:
        raise RuntimeError("a bug")

    app.router.routes.insert(0, app.router.routes.pop())  # before the dashboard's "/" mount
    with TestClient(app, raise_server_exceptions=False,
                    headers=bearer(create_key(settings))) as c:
        yield c


@pytest.mark.parametrize(("method", "path", "status"), [
    ("GET", "/api/health", 200),
    ("GET", "/api/fleets", 200),
    ("GET", "/api/session/link/not-a-token", 401),
    ("GET", "/openapi.json", 200),
    ("GET", "/api/fleets/999", 404),
    ("GET", "/api/fleets/abc", 422),
    ("POST", "/api/runs", 422),
    ("DELETE", "/api/health", 405),
    ("GET", "/api/templates/fleet.csv", 200),
    ("GET", "/", 200),
    ("GET", "/runs", 200),
    ("GET", "/runs/12", 200),
    ("GET", "/js/main.js", 200),
    ("GET", "/css/app.css", 200),
    ("GET", "/vendor/plotly.min.js", 200),
    ("GET", "/docs", 200),
    ("GET", "/docs-static/swagger-ui-bundle.js", 200),
    ("GET", "/no/such/page", 404),
    ("GET", "/api/test-boom", 500),
])
def test_every_kind_of_response_carries_the_security_headers(client, method, path, status):
    r = client.request(method, path, json={} if method == "POST" else None)
    assert r.status_code == status, r.text[:300]
    assert_security_headers(r)


def test_gzipped_plotly_and_a_304_carry_them_too(client):
    first = client.get("/vendor/plotly.min.js", headers={"accept-encoding": "gzip"})
    assert first.headers["content-encoding"] == "gzip"
    assert_security_headers(first)
    again = client.get("/vendor/plotly.min.js", headers={"if-none-match": first.headers["etag"]})
    assert again.status_code == 304
    assert_security_headers(again)


def test_the_body_limit_413_carries_them(client):
    r = client.post("/api/fleets", content=b"x" * (2 * 1024 * 1024),
                    headers={"content-type": "text/csv"})
    assert r.status_code == 413
    assert_security_headers(r)


def test_a_streamed_buildings_csv_carries_them(client):
    fleet = upload_fleet(client, fleet_csv(3)).json()
    profile = upload_profile(client, profile_csv(3)).json()
    run = client.post("/api/runs", json=run_body(fleet["id"], profile["id"], steps=4)).json()
    assert wait_for_status(client, run["id"])["status"] == "succeeded"
    with client.stream("GET", f"/api/runs/{run['id']}/buildings.csv") as r:
        assert r.status_code == 200
        assert_security_headers(r)
        assert "content-length" not in r.headers  # streamed, not buffered
        text = "".join(r.iter_text())
    assert text.count("\n") == 1 + 4 * 3


def test_the_middleware_passes_each_body_chunk_on_before_the_next_is_made():
    sent: list[dict] = []
    app_saw_delivery: list[bool] = []

    async def app(scope, receive, send):
        await send({"type": "http.response.start", "status": 200,
                    "headers": [(b"content-type", b"text/csv")]})
        for k in range(3):
            await send({"type": "http.response.body", "body": b"row%d\n" % k,
                        "more_body": k < 2})
            # the chunk has reached the server before the app makes the next one
            app_saw_delivery.append(sent[-1].get("body") == b"row%d\n" % k)

    async def send(message):
        sent.append(message)

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    scope = {"type": "http", "method": "GET", "path": "/", "headers": []}
    asyncio.run(SecurityHeadersMiddleware(app)(scope, receive, send))
    assert app_saw_delivery == [True, True, True]
    assert [m["type"] for m in sent] == ["http.response.start"] + ["http.response.body"] * 3
    names = {name for name, _ in sent[0]["headers"]}
    assert {b"content-security-policy", b"x-frame-options", b"content-type"} <= names


def test_a_header_set_by_the_route_is_kept():
    sent: list[dict] = []

    async def app(scope, receive, send):
        await send({"type": "http.response.start", "status": 200,
                    "headers": [(b"x-frame-options", b"SAMEORIGIN")]})
        await send({"type": "http.response.body", "body": b""})

    async def send(message):
        sent.append(message)

    asyncio.run(SecurityHeadersMiddleware(app)({"type": "http", "headers": []}, None, send))
    frame = [v for k, v in sent[0]["headers"] if k == b"x-frame-options"]
    assert frame == [b"SAMEORIGIN"]


# --- CORS -------------------------------------------------------------------------------

EVIL = "https://evil.example"
OPS = "https://ops.example"


def _preflight(client, origin):
    return client.options("/api/runs", headers={
        "origin": origin, "access-control-request-method": "POST",
        "access-control-request-headers": "content-type"})


def test_without_configured_origins_there_is_no_cors(client):
    r = client.get("/api/health", headers={"origin": EVIL})
    assert r.status_code == 200
    assert not any(k.startswith("access-control-") for k in r.headers)
    pre = _preflight(client, EVIL)
    assert pre.status_code == 405
    assert not any(k.startswith("access-control-") for k in pre.headers)


def test_configured_origins_get_cors_and_others_do_not(settings):
    app = create_app(settings.model_copy(update={"cors_origins": (OPS,)}))
    with TestClient(app) as c:
        pre = _preflight(c, OPS)
        assert pre.status_code == 200
        assert pre.headers["access-control-allow-origin"] == OPS
        assert "POST" in pre.headers["access-control-allow-methods"]
        assert_security_headers(pre)
        get = c.get("/api/health", headers={"origin": OPS})
        assert get.headers["access-control-allow-origin"] == OPS
        assert "access-control-allow-credentials" not in get.headers
        other = _preflight(c, EVIL)
        assert other.status_code == 400
        assert "access-control-allow-origin" not in other.headers
        assert "access-control-allow-origin" not in c.get(
            "/api/health", headers={"origin": EVIL}).headers


def test_dpflex_cors_origins_is_a_comma_separated_list(monkeypatch):
    monkeypatch.setenv("DPFLEX_CORS_ORIGINS", f" {OPS}/, http://127.0.0.1:9000 ,")
    assert Settings().cors_origins == (OPS, "http://127.0.0.1:9000")
    monkeypatch.setenv("DPFLEX_CORS_ORIGINS", "")
    assert Settings().cors_origins == ()
    monkeypatch.delenv("DPFLEX_CORS_ORIGINS")
    assert Settings().cors_origins == ()
