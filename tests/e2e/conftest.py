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
    VIEWPORT,
    Server,
    chromium_executable,
    open_page,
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
    from playwright.sync_api import expect, sync_playwright

    # a hang guard, not a speed claim: Playwright's 5 s default for expect() failed a chart
    # drawing on a 2-core machine at load 20 (CI); actions already wait 20 s
    expect.set_options(timeout=30_000)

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
