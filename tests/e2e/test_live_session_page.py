"""The live session pages (/live, /live/{id}) in real Chromium against a real ``dpflex
serve`` and a real ``dpflex plant``, at 1280x800 and 390x844 without sideways scrolling:
the list and the create form; one session's now and next step, units, steps, budget,
the tracking chart, alarms and command log, refreshed as it runs; shadow / dispatch and
stop. Screenshots: test-artifacts/e2e/live-*.png."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from live_plant_support import plant_then_session, steps_of, upload_inputs, wait_until

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]


def _size(viewport: dict[str, int]) -> str:
    return f"{viewport['width']}x{viewport['height']}"


@pytest.fixture(scope="module")
def live(server: Server, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A session in dispatch mode at 20x (a 10-minute step in 30 s) with a plant started
    first (its readings arrive well before each cut-off, half a step after the boundary);
    it runs while the tests that need no decided step do (the form's, first in the file)."""
    folder = tmp_path_factory.mktemp("live-page")
    inputs = upload_inputs(server, folder, n=6, name="page")
    plant, session = plant_then_session(server, inputs, folder, steps=60, clock={"speed": 20},
                                        cutoff_offset_s=300.0)
    try:
        yield {"session": session, "inputs": inputs}
    finally:
        plant.terminate()
        plant.wait(timeout_s=60)
        server.client.patch(f"/api/live/{session['id']}", json={"stop": True})


@pytest.fixture(scope="module")
def live_decided(server: Server, live: dict[str, Any]) -> dict[str, Any]:
    """:func:`live` once two of its steps are decided."""
    wait_until("two decided steps", lambda: len(
        [r for r in steps_of(server, live["session"]["id"]) if r["status"] == "decided"]) >= 2)
    return live


def _fits(page: Any, where: str) -> None:
    width = page.viewport["width"]
    scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll_width <= width, f"{where} scrolls sideways: {scroll_width} px > {width} px"


def _goto(page: Any, url: str) -> None:
    page.goto(url, wait_until="domcontentloaded")
    expect(page.locator("main")).to_have_attribute("data-state", "ready")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_form_creates_a_session_that_switches_mode_and_stops(sized_page: Any, server: Server,
                                                                 live: dict[str, Any]) -> None:
    page = sized_page
    inputs = live["inputs"]
    _goto(page, "/live")
    page.select_option("#live-fleet", str(inputs.fleet["id"]))
    page.select_option("#live-source", str(inputs.source["id"]))
    page.fill("#live-epsilon", "8")
    page.select_option("#live-mode", "shadow")
    page.fill("#live-step", "15")
    page.fill("#live-speed", "30")
    _fits(page, "/live (form)")
    page.click("#live-create")
    expect(page.locator("main h1")).to_contain_text("Live session #")
    sid = int(page.url.rstrip("/").rsplit("/", 1)[1])
    made = server.client.get(f"/api/live/{sid}").json()
    assert made["mode"] == "shadow" and made["step_minutes"] == 15, made
    expect(page.locator("#live-head")).to_contain_text("shadow")
    page.click("#live-mode-switch")
    expect(page.locator("#live-head")).to_contain_text("dispatch")
    assert server.client.get(f"/api/live/{sid}").json()["mode"] == "dispatch"
    page.click("#live-stop")
    page.click("#live-stop")  # the second click confirms
    expect(page.locator("#live-head .badge").first).to_have_text("stopped")
    assert server.client.get(f"/api/live/{sid}").json()["status"] == "stopped"
    expect(page.locator("#live-mode-switch")).to_be_disabled()
    _fits(page, f"/live/{sid} (stopped)")
    screenshot(page, f"live-stopped-{_size(page.viewport)}")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_a_running_session_shows_its_state_chart_and_commands(
        sized_page: Any, server: Server, live_decided: dict[str, Any]) -> None:
    page = sized_page
    sid = live_decided["session"]["id"]
    _goto(page, "/live")
    expect(page.locator("header nav a[data-nav='live']")).to_have_attribute("aria-current", "page")
    row = page.locator(f"#live-table tr[data-session='{sid}']")
    expect(row).to_contain_text("running")
    expect(row).to_contain_text("20× the wall clock")
    _fits(page, "/live")
    screenshot(page, f"live-list-{_size(page.viewport)}")

    row.locator("a").click()
    expect(page.locator("main h1")).to_contain_text(f"Live session #{sid}")
    expect(page.locator("#live-step-now")).to_contain_text("of 60")
    expect(page.locator("#live-step-next")).to_contain_text("cut-off")
    expect(page.locator("#live-kpi-units")).to_contain_text("6 fresh · 0 stale · 0 offline")
    expect(page.locator("#live-kpi-steps .kpi-value")).not_to_have_text("0")
    expect(page.locator("#live-kpi-budget .kpi-value")).to_contain_text("ε")
    expect(page.locator("#chart-live-tracking")).to_have_attribute("data-traces", "2")
    expect(page.locator("#live-commands-table tbody tr").first).to_be_visible()
    expect(page.locator("#live-no-alarms")).to_be_visible()
    # it refreshes while shown: more commands arrive with the next step
    before = page.locator("#live-commands-table caption").inner_text()
    expect(page.locator("#live-commands-table caption")).not_to_have_text(before, timeout=60_000)
    _fits(page, f"/live/{sid}")
    screenshot(page, f"live-session-{_size(page.viewport)}")
