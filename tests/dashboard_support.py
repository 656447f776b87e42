"""Browser-test support: a real ``dpflex serve`` subprocess (embedded worker, temporary
migrated SQLite) on a free loopback port, Debian's Chromium settings, and screenshots
under ``test-artifacts/e2e/``. Used by tests/e2e."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service_support import (
    FAST,
    bearer,
    create_key,
    free_port,
    settings_env,
    sqlite_settings,
    wait_healthy,
)
from service_support import _copy_sqlite as copy_sqlite
from service_support import _migrated_sqlite_template as migrated_sqlite_template

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts" / "e2e"
CHROMIUM = Path(os.environ.get("DPFLEX_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 800}
PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
#: The screens a layout test runs on (``sized_page`` parameters).
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]


def size_name(viewport: dict[str, int]) -> str:
    """``1280x800``: how screenshots name a viewport."""
    return f"{viewport['width']}x{viewport['height']}"

REQUIRE_BROWSER_ENV = ("CI", "DPFLEX_REQUIRE_BROWSER")
"""Either set (non-empty, not "0"): a missing Chromium fails the browser tests, never skips
them (.ci/run sets DPFLEX_REQUIRE_BROWSER=1)."""


def chromium_executable(chromium: Path = CHROMIUM) -> str:
    """Path of the Chromium the browser tests drive; when there is none, skip them, or fail
    them where a browser is required (:data:`REQUIRE_BROWSER_ENV`)."""
    if chromium.exists():
        return str(chromium)
    found = shutil.which("chromium")
    if found is not None:
        return found
    required = [name for name in REQUIRE_BROWSER_ENV if os.environ.get(name, "") not in ("", "0")]
    if required:
        pytest.fail(f"no Chromium at {chromium} nor on PATH, and {' and '.join(required)} "
                    "requires the browser tests: `make test` installs Debian's chromium as "
                    "root or with sudo")
    pytest.skip(f"no Chromium at {chromium}: `make test` installs Debian's chromium "
                "(apt-get install chromium) when it runs as root or with sudo")


def dpflex_command() -> list[str]:
    script = Path(sys.executable).with_name("dpflex")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dpflex.cli"]


ADMIN_EMAIL = "admin@example.org"
ADMIN_PASSWORD = "correct horse battery staple"


class Server:
    """A running ``dpflex serve`` subprocess with an admin of ``Local``
    (:data:`ADMIN_EMAIL`, :data:`ADMIN_PASSWORD`); ``client`` uses the admin's API key."""

    def __init__(self, folder: Path, **overrides: Any) -> None:
        self.folder = folder
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        settings = sqlite_settings(folder, frontend_dir=REPO / "frontend", **{**FAST, **overrides})
        # a copy of the test process's migrated template (what migrate.upgrade would make)
        copy_sqlite(migrated_sqlite_template(), folder / "dpflex.sqlite3")
        assert settings.database_url == f"sqlite:///{folder / 'dpflex.sqlite3'}"
        self.settings = settings
        self.key = create_key(settings, email=ADMIN_EMAIL, password=ADMIN_PASSWORD)
        env = settings_env(settings, host="127.0.0.1", port=self.port)
        self.log = open(folder / "server.log", "wb")  # noqa: SIM115 - closed in stop()
        self.process = subprocess.Popen([*dpflex_command(), "serve", "--log-level", "warning"],
                                        env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                        cwd=folder)
        try:
            wait_healthy(self.url, self.process)
        except RuntimeError as err:
            self.stop()
            raise RuntimeError(f"{err}: {self.read_log()}") from err
        # idle connections dropped after 1 s, well inside uvicorn's 5 s keep-alive: reusing
        # one the server was closing failed a poll in CI ("Server disconnected without
        # sending a response")
        self.client = httpx.Client(base_url=self.url, timeout=30, headers=bearer(self.key),
                                   limits=httpx.Limits(keepalive_expiry=1.0))

    def session_cookie(self, email: str = ADMIN_EMAIL, password: str = ADMIN_PASSWORD) -> str:
        """A new session of the user (POST /api/session): the cookie's value."""
        r = httpx.post(f"{self.url}/api/session", json={"email": email, "password": password},
                       timeout=30)
        r.raise_for_status()
        return str(r.cookies["dpflex_session"])

    def sign_in(self, context: Any, **user: str) -> None:
        """Give a browser context a signed-in session (its cookie, as the sign-in page
        would have set it)."""
        context.add_cookies([{"name": "dpflex_session", "value": self.session_cookie(**user),
                              "url": self.url, "httpOnly": True, "sameSite": "Lax"}])

    def read_log(self) -> str:
        self.log.flush()
        return (self.folder / "server.log").read_text(errors="replace")[-4000:]

    def stop(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close()
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
        self.log.close()


CSP_LISTENER = """document.addEventListener("securitypolicyviolation", (e) => {
  (window.__cspViolations = window.__cspViolations || []).push(
    `${e.effectiveDirective} blocked ${e.blockedURI || "inline"} ` +
    `at ${e.sourceFile}:${e.lineNumber}`);
});"""
"""An init script that records the page's Content-Security-Policy violations in
``window.__cspViolations``."""


def csp_violations(page: Any) -> list[str]:
    """The CSP violations of the page's current document so far."""
    return list(page.evaluate("() => window.__cspViolations || []"))


def screenshot(page: Any, name: str, *, full_page: bool = True) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=full_page)
    return path


@contextlib.contextmanager
def open_page(browser: Any, server: Server, viewport: dict[str, int],
              **options: Any) -> Iterator[Any]:
    """A page of a fresh context at ``viewport``; fails on any JavaScript error and on any
    Content-Security-Policy violation (reported in the console) of any page it opened.
    ``page.console`` holds every console message, ``page.viewport`` the viewport;
    ``options`` go to the browser context (e.g. ``timezone_id``)."""
    context = browser.new_context(viewport=viewport, base_url=server.url, accept_downloads=True,
                                  **options)
    context.add_init_script(CSP_LISTENER)
    server.sign_in(context)
    pg = context.new_page()
    errors: list[str] = []
    pg.console = []
    pg.viewport = viewport
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.on("console", lambda msg: pg.console.append(f"{msg.type}: {msg.text}"))
    pg.set_default_timeout(20_000)
    try:
        yield pg
    finally:
        context.close()
    violations = [m for m in pg.console if "Content Security Policy" in m]
    assert not errors, f"JavaScript errors on the page: {errors}"
    assert not violations, f"Content-Security-Policy violations: {violations}"
