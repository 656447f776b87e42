"""The live page's Start (docs/live.md, Starting a session) in real Chromium against a real
``dpflex serve``, at 1280x800 and 390x844 without sideways scrolling: a session scheduled
for tomorrow shows Start now and what it does; a click starts it (t_0 moves to the minute
under way) and the page shows it running, with no Start left. Screenshots:
test-artifacts/e2e/live-start-*.png."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from live_plant_support import LiveInputs, create_session, upload_inputs

VIEWPORTS = [pytest.param({"width": 1280, "height": 800}, id="1280x800"),
             pytest.param({"width": 390, "height": 844}, id="390x844")]
CUTOFF_OFFSET_S = 30.0
"""One-minute steps decided 30 s into the step: a start in a minute's first half begins
at the minute under way."""


@pytest.fixture(scope="module")
def inputs(server: Server, tmp_path_factory: pytest.TempPathFactory) -> LiveInputs:
    return upload_inputs(server, tmp_path_factory.mktemp("live-start"), n=3, name="start")


def _fits(page: Any, where: str) -> None:
    width = page.viewport["width"]
    scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll_width <= width, f"{where} scrolls sideways: {scroll_width} px > {width} px"


def _in_a_minutes_first_half() -> None:
    """Wait until the wall clock is 1 to 20 s into a minute (the cut-off 30 s in is
    ahead, with room for the click)."""
    while not 1 <= datetime.now(UTC).second <= 20:
        time.sleep(0.5)


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_start_now_starts_a_scheduled_session(sized_page: Any, server: Server,
                                              inputs: LiveInputs) -> None:
    page = sized_page
    size = f"{page.viewport['width']}x{page.viewport['height']}"
    tomorrow = (datetime.now(UTC) + timedelta(days=1)).replace(second=0, microsecond=0)
    session = create_session(server, inputs, step_minutes=1, steps=5, mode="shadow",
                             start_at=tomorrow.isoformat(), cutoff_offset_s=CUTOFF_OFFSET_S)
    sid = session["id"]
    assert session["status"] == "scheduled" and session["clock"]["wall_origin"] is None
    try:
        page.goto(f"/live/{sid}", wait_until="domcontentloaded")
        expect(page.locator("main")).to_have_attribute("data-state", "ready")
        expect(page.locator("#live-head .badge").first).to_have_text("scheduled")
        expect(page.locator("#live-step-now")).to_have_text("not started")
        start = page.locator("#live-start")
        expect(start).to_be_visible()
        expect(start).to_have_text("Start now")
        expect(page.locator("#live-start-hint")).to_contain_text("Nothing is spent by starting")
        _fits(page, f"/live/{sid} (scheduled)")
        screenshot(page, f"live-start-scheduled-{size}")

        _in_a_minutes_first_half()
        start.click()
        expect(page.locator("#live-head .badge").first).to_have_text("running")
        expect(page.locator("#live-start")).to_have_count(0)
        expect(page.locator("#live-step-now")).to_contain_text("of 5")
        got = server.client.get(f"/api/live/{sid}").json()
        assert got["status"] == "running", got
        started = datetime.fromisoformat(got["start_at"])
        assert started < tomorrow and started <= datetime.now(UTC), got["start_at"]
        _fits(page, f"/live/{sid} (started)")
        screenshot(page, f"live-start-running-{size}")
    finally:
        server.client.patch(f"/api/live/{sid}", json={"stop": True})
