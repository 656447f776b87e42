"""How ``dpflex serve`` runs uvicorn (:func:`dpflex.api.serving.uvicorn_options`), on a real
uvicorn server in this process reached over loopback TCP: forwarded headers are believed
only from ``DPFLEX_TRUSTED_PROXIES`` (the sign-in throttle and the audit log use the real
peer otherwise), HSTS on https requests only, and the access log without the tokens of
public release and sign-in-link paths."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.api.serving import ACCESS_LOGGER, REDACTED, redact_path, uvicorn_options
from dpflex.config import Settings
from service_support import InProcessUvicorn, bearer, create_key, migrated_settings

PASSWORD = "a long enough password"


@pytest.fixture
def base(tmp_path: Path) -> Iterator[Settings]:
    with migrated_settings("sqlite", tmp_path, embedded_worker=False,
                           signin_max_failures=3) as s:
        yield s


def _fail_sign_in(url: str, email: str, forwarded_for: str | None = None) -> int:
    headers = {"x-forwarded-for": forwarded_for} if forwarded_for else {}
    r = httpx.post(f"{url}/api/session", json={"email": email, "password": "not it at all"},
                   headers=headers, timeout=30)
    return r.status_code


def test_the_default_trusts_no_proxy(base: Settings) -> None:
    options = uvicorn_options(base)
    assert options["proxy_headers"] is False and options["forwarded_allow_ips"] == []
    listed = base.model_copy(update={"trusted_proxies": ("10.0.0.2", "192.168.0.0/24")})
    assert uvicorn_options(listed)["forwarded_allow_ips"] == ["10.0.0.2", "192.168.0.0/24"]


def test_trusted_proxies_are_read_comma_separated_and_checked(monkeypatch) -> None:
    monkeypatch.setenv("DPFLEX_TRUSTED_PROXIES", "10.0.0.2, 192.168.0.0/24")
    assert Settings().trusted_proxies == ("10.0.0.2", "192.168.0.0/24")
    monkeypatch.setenv("DPFLEX_TRUSTED_PROXIES", "proxy.example.org")
    with pytest.raises(ValueError, match="DPFLEX_TRUSTED_PROXIES: 'proxy.example.org'"):
        Settings()


def test_a_forged_x_forwarded_for_escapes_neither_the_throttle_nor_the_audit_log(
        base: Settings) -> None:
    key = create_key(base, password=PASSWORD)
    with InProcessUvicorn(base) as srv:
        # the audit log records failures on known accounts
        assert _fail_sign_in(srv.url, "admin@example.org", "198.51.100.7") == 401
        for n in range(2):
            assert _fail_sign_in(srv.url, f"guess{n}@example.org") == 401
        for n in range(4):  # a new address each time: still the same peer, still throttled
            assert _fail_sign_in(srv.url, f"more{n}@example.org", f"203.0.113.{n + 1}") == 429
        entries = httpx.get(f"{srv.url}/api/audit", headers=bearer(key), timeout=30).json()
    failed = [e for e in entries if e["action"] == "sign_in_failed"]
    assert failed and {e["client_addr"] for e in failed} == {"127.0.0.1"}, failed


def test_a_listed_proxy_names_the_client(base: Settings) -> None:
    settings = base.model_copy(update={"trusted_proxies": ("127.0.0.1",)})
    key = create_key(settings, password=PASSWORD)
    with InProcessUvicorn(settings) as srv:
        for n in range(5):  # each forwarded client has its own count
            assert _fail_sign_in(srv.url, f"guess{n}@example.org", f"203.0.113.{n + 1}") == 401
        assert _fail_sign_in(srv.url, "admin@example.org", "198.51.100.7") == 401
        entries = httpx.get(f"{srv.url}/api/audit", headers=bearer(key), timeout=30).json()
    addresses = {e["client_addr"] for e in entries if e["action"] == "sign_in_failed"}
    assert "198.51.100.7" in addresses and "127.0.0.1" not in addresses, addresses


def test_hsts_only_on_https_requests(base: Settings) -> None:
    hsts = "strict-transport-security"
    # no proxy trusted: a forged X-Forwarded-Proto changes nothing
    with InProcessUvicorn(base) as srv:
        r = httpx.get(f"{srv.url}/api/health", headers={"x-forwarded-proto": "https"},
                      timeout=30)
        assert hsts not in r.headers
    trusting = base.model_copy(update={"trusted_proxies": ("127.0.0.1",)})
    with InProcessUvicorn(trusting) as srv:
        assert hsts not in httpx.get(f"{srv.url}/api/health", timeout=30).headers
        r = httpx.get(f"{srv.url}/api/health", headers={"x-forwarded-proto": "https"},
                      timeout=30)
        assert r.headers[hsts] == "max-age=31536000"
    with TestClient(create_app(base), base_url="https://testserver") as direct:
        assert direct.get("/api/health").headers[hsts] == "max-age=31536000"
    with TestClient(create_app(base), base_url="http://testserver") as plain:
        assert hsts not in plain.get("/api/health").headers


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def test_the_access_log_redacts_release_and_sign_in_link_tokens(base: Settings) -> None:
    token = "Zq3xY_secret-release-token"
    link = "Lk9_secret-sign-in-link"
    live = "Lv7_secret-live-session-link"
    lines = _Lines()
    with InProcessUvicorn(base) as srv:
        logging.getLogger(ACCESS_LOGGER).addHandler(lines)
        try:
            for path in (f"/public/releases/{token}", f"/public/releases/{token}.json",
                         f"/public/releases/{token}.csv?x=1", f"/api/session/link/{link}",
                         "/api/health", f"/public/live/{live}", f"/public/live/{live}.json",
                         f"/public/live/{live}/events"):
                httpx.get(f"{srv.url}{path}", timeout=30, follow_redirects=False)
        finally:
            logging.getLogger(ACCESS_LOGGER).removeHandler(lines)
    text = "\n".join(lines.lines)
    assert len(lines.lines) == 8, text
    assert token not in text and link not in text and live not in text, text
    assert f"/public/live/{REDACTED}.json" in text and f"/public/live/{REDACTED}/events" in text
    assert f"/public/releases/{REDACTED}.json" in text
    assert f"/public/releases/{REDACTED}.csv?x=1" in text
    assert f"/api/session/link/{REDACTED}" in text and "/api/health" in text


def test_redact_path_leaves_other_paths_alone() -> None:
    assert redact_path("GET /api/runs/7/events HTTP/1.1") == "GET /api/runs/7/events HTTP/1.1"
    assert redact_path("/public/releases/abc") == f"/public/releases/{REDACTED}"
    assert redact_path("GET /public/live/Tk_9-x/events HTTP/1.1") == \
        f"GET /public/live/{REDACTED}/events HTTP/1.1"
    assert redact_path("/public/live/Tk_9-x.csv?a=1") == f"/public/live/{REDACTED}.csv?a=1"
