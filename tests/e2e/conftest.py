"""Browser tests: a real ``dpflex serve`` (embedded worker, temporary migrated SQLite) on
a free port, driven by Playwright through Debian's Chromium at 1280x800.

``playwright install`` cannot download browsers here; ``make test`` installs Debian's
``chromium`` when it is missing. Without it the tests skip, except where ``CI`` or
``DPFLEX_REQUIRE_BROWSER`` is set (.ci/run): there they fail. Screenshots go to
``test-artifacts/e2e/``.
"""

from __future__ import annotations

import contextlib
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
from service_support import fleet_csv, profile_csv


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


@pytest.fixture(scope="module")
def long_inputs(server: Server) -> dict[str, Any]:
    """40 buildings over 432 ten-minute steps: a MIQP run long enough to watch."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "forty homes"},
                   files={"file": ("forty.csv", fleet_csv(40), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": "three July days"},
                     files={"file": ("three_days.csv", profile_csv(40, days=3, t_step_min=10),
                                     "text/csv")}).json()
    return {"fleet": fleet, "profile": profile}


@contextlib.contextmanager
def open_page(browser: Any, server: Server, viewport: dict[str, int]) -> Iterator[Any]:
    """A page of a fresh context at ``viewport``; fails on any JavaScript error and on any
    Content-Security-Policy violation (reported in the console) of any page it opened.
    ``page.console`` holds every console message, ``page.viewport`` the viewport."""
    context = browser.new_context(viewport=viewport, base_url=server.url, accept_downloads=True)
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


@pytest.fixture
def page(browser: Any, server: Server) -> Iterator[Any]:
    """A page at 1280x800 (see :func:`open_page`)."""
    with open_page(browser, server, VIEWPORT) as pg:
        yield pg


@pytest.fixture
def sized_page(request: pytest.FixtureRequest, browser: Any, server: Server) -> Iterator[Any]:
    """A page at the viewport the test is parametrised with (indirect), e.g. 390x844."""
    with open_page(browser, server, request.param) as pg:
        yield pg
