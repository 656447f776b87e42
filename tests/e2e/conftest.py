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

import httpx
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


SCREEN_BUILDINGS = 6
"""Buildings of the fleet of :func:`runs`."""


def wait_finished(client: httpx.Client, run_id: int) -> dict[str, Any]:
    """The run once it has ended (within 60 s)."""
    import time

    for _ in range(600):
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return dict(run)
        time.sleep(0.1)
    raise AssertionError(f"run {run_id} did not finish: {run}")


@pytest.fixture(scope="module")
def runs(server: Server) -> dict[str, Any]:
    """A fleet, a 24-step profile and two finished runs of different controllers (miqp at
    epsilon 0.5, greedy at 20), and three API keys with long labels (the screen tests)."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "six homes"},
                   files={"file": ("fleet.csv", fleet_csv(SCREEN_BUILDINGS), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": "one July day"},
                     files={"file": ("day.csv", profile_csv(SCREEN_BUILDINGS), "text/csv")}).json()
    made = {}
    for name, controller, epsilon in (("miqp", "miqp", 0.5), ("greedy", "greedy", 20.0)):
        r = c.post("/api/runs", json={
            "fleet_id": fleet["id"], "profile_id": profile["id"],
            "privacy": {"mechanism": "laplace", "epsilon": epsilon, "sensitivity_kw": 3.0},
            "control": {"controller": controller}})
        assert r.status_code == 202, r.text
        made[name] = r.json()["id"]
    for n in range(3):  # the account page's keys table, with long labels
        key = c.post("/api/keys", json={"scope": "read",
                                         "label": f"nightly export script number {n}"})
        assert key.status_code == 201, key.text
    out: dict[str, Any] = {"fleet": fleet, "profile": profile}
    for name, run_id in made.items():
        run = wait_finished(c, run_id)
        assert run["status"] == "succeeded", run
        out[name] = run
    return out
