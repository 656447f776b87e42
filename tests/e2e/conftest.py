"""Browser tests: a real ``dpflex serve`` (embedded worker, temporary migrated SQLite) on
a free port, driven by Playwright through Debian's Chromium at 1280x800.

``playwright install`` cannot download browsers here; ``make test`` installs Debian's
``chromium`` when it is missing. Without it the tests skip, except where ``CI`` or
``DPFLEX_REQUIRE_BROWSER`` is set (.ci/run): there they fail. Screenshots go to
``test-artifacts/e2e/``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from dashboard_support import (
    CHROMIUM_ARGS,
    CSP_LISTENER,
    VIEWPORT,
    Server,
    chromium_executable,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server(tmp_path_factory.mktemp("e2e-server"))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    executable = chromium_executable()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser: Any, server: Server) -> Iterator[Any]:
    """A page of a fresh context; the test fails on any JavaScript error and on any
    Content-Security-Policy violation (reported in the console) of any page it opened."""
    context = browser.new_context(viewport=VIEWPORT, base_url=server.url, accept_downloads=True)
    context.add_init_script(CSP_LISTENER)
    pg = context.new_page()
    errors: list[str] = []
    violations: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.on("console", lambda msg: violations.append(msg.text)
          if "Content Security Policy" in msg.text else None)
    pg.set_default_timeout(20_000)
    try:
        yield pg
    finally:
        context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"
    assert not violations, f"Content-Security-Policy violations: {violations}"
