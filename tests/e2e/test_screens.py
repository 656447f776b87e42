"""Screens that agree with the settings (issue 12, section 2), in real Chromium against a
real ``dpflex serve``: every page at 1280x800 and 390x844 without sideways scrolling,
the nav on screen, the new-run fields on screen. Screenshots: test-artifacts/e2e/*.png."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from service_support import fleet_csv, profile_csv

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]
N_BUILDINGS = 6


def _wait_finished(client: httpx.Client, run_id: int) -> dict[str, Any]:
    import time

    for _ in range(600):
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return dict(run)
        time.sleep(0.1)
    raise AssertionError(f"run {run_id} did not finish: {run}")


@pytest.fixture(scope="module")
def runs(server: Server) -> dict[str, Any]:
    """A fleet, a 24-step profile and two finished runs of different controllers."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "six homes"},
                   files={"file": ("fleet.csv", fleet_csv(N_BUILDINGS), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": "one July day"},
                     files={"file": ("day.csv", profile_csv(N_BUILDINGS), "text/csv")}).json()
    made = {}
    for name, controller, epsilon in (("miqp", "miqp", 0.5), ("greedy", "greedy", 1.0)):
        r = c.post("/api/runs", json={
            "fleet_id": fleet["id"], "profile_id": profile["id"],
            "privacy": {"mechanism": "laplace", "epsilon": epsilon, "sensitivity_kw": 3.0},
            "control": {"controller": controller}})
        assert r.status_code == 202, r.text
        made[name] = r.json()["id"]
    out: dict[str, Any] = {"fleet": fleet, "profile": profile}
    for name, run_id in made.items():
        run = _wait_finished(c, run_id)
        assert run["status"] == "succeeded", run
        out[name] = run
    return out


def _size(viewport: dict[str, int]) -> str:
    return f"{viewport['width']}x{viewport['height']}"


def _pages(runs: dict[str, Any]) -> list[tuple[str, str]]:
    miqp, greedy = runs["miqp"]["id"], runs["greedy"]["id"]
    return [("runs", "/runs"), ("run-page", f"/runs/{miqp}"), ("new-run", "/new-run"),
            ("fleets", "/fleets"), ("profiles", "/profiles"),
            ("compare", f"/compare?runs={miqp},{greedy}"), ("not-found", "/no-such-page")]


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_no_page_scrolls_sideways_and_the_nav_stays_on_screen(
        sized_page: Any, runs: dict[str, Any]) -> None:
    page = sized_page
    width = page.viewport["width"]
    for name, url in _pages(runs):
        page.goto(url)
        expect(page.locator("main")).to_have_attribute("data-state", "ready")
        if name == "run-page":
            expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
        if name == "compare":
            expect(page.locator("#chart-compare")).to_have_attribute("data-traces", "3")
        scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
        assert scroll_width <= width, f"{url} scrolls sideways: {scroll_width} px > {width} px"
        for link in page.locator("header nav a").all():
            box = link.bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, (
                f"nav link {link.inner_text()} off screen on {url}: {box}")
        screenshot(page, f"screens-{name}-{_size(page.viewport)}")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_new_run_fields_are_on_screen(sized_page: Any, runs: dict[str, Any]) -> None:
    page = sized_page
    width = page.viewport["width"]
    page.goto("/new-run")
    expect(page.locator("main")).to_have_attribute("data-state", "ready")
    for selector in ("#run-fleet", "#run-profile", "#run-steps", "#run-epsilon",
                     "#run-sensitivity", "#launch"):
        box = page.locator(selector).bounding_box()
        assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, (
            f"{selector} is off screen at {width} px: {box}")


@pytest.mark.parametrize("sized_page", [VIEWPORTS[0]], indirect=True)
def test_an_unknown_address_shows_the_dashboards_not_found_page(sized_page: Any) -> None:
    page = sized_page
    response = page.goto("/no-such-page")
    assert response is not None and response.status == 404
    expect(page.locator("main h1")).to_have_text("Page not found")
    expect(page.locator("main")).to_contain_text("Go to the runs")
    expect(page.locator("header nav")).to_be_visible()


@pytest.mark.parametrize("sized_page", [VIEWPORTS[0]], indirect=True)
def test_a_running_run_is_followed_without_asking_for_figures_it_does_not_have(
        sized_page: Any, server: Server, long_inputs: dict[str, Any]) -> None:
    page = sized_page
    c = server.client
    run_id = c.post("/api/runs", json={
        "fleet_id": long_inputs["fleet"]["id"], "profile_id": long_inputs["profile"]["id"],
        "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
        "control": {"controller": "miqp"}}).json()["id"]
    asked: list[str] = []
    page.on("request", lambda req: asked.append(req.url) if "/figures" in req.url else None)
    answers: list[int] = []
    page.on("response", lambda resp: answers.append(resp.status) if "/api/" in resp.url else None)
    page.goto(f"/runs/{run_id}")
    expect(page.locator("#run-progress .steps")).to_contain_text(
        re.compile(r"step ([3-9]|\d\d+) of 432"), timeout=60_000)
    screenshot(page, "screens-run-running-1280x800")
    assert c.post(f"/api/runs/{run_id}/cancel").status_code in (200, 202)
    expect(page.locator(".run-header .badge")).to_have_text("cancelled", timeout=30_000)
    screenshot(page, "screens-run-cancelled-1280x800")
    assert asked == [], f"the page asked for figures of an unfinished run: {asked}"
    assert 409 not in answers
    assert not [m for m in page.console if "409" in m], page.console
