"""Navigating the dashboard, in real Chromium against a real ``dpflex serve``, at 1280x800
and 390x844 without sideways scrolling: every view names the page (``document.title``
from its main heading) and a navigation (a link, the nav, back) takes the focus to that
heading, while a redraw in place (the time-zone switch) leaves the focus where it is; an
answer that a later request replaced never reaches the page: leaving a run for another
aborts its request still on its way, and so does a filter changed before the list came.
Screenshots: test-artifacts/e2e/navigation-*.png."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from service_support import fleet_csv, profile_csv, wait_for_status

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]


def _size(viewport: dict[str, int]) -> str:
    return f"{viewport['width']}x{viewport['height']}"


@pytest.fixture(scope="module")
def runs(server: Server) -> list[dict[str, Any]]:
    """Two finished greedy runs of a small fleet on a day's profile."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "six homes"},
                   files={"file": ("fleet.csv", fleet_csv(6), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": "one day"},
                     files={"file": ("day.csv", profile_csv(6), "text/csv")}).json()
    done = []
    for epsilon in (0.5, 1.0):
        made = c.post("/api/runs", json={
            "fleet_id": fleet["id"], "profile_id": profile["id"],
            "privacy": {"mechanism": "laplace", "epsilon": epsilon, "sensitivity_kw": 3.0},
            "control": {"controller": "greedy"}})
        assert made.status_code == 202, made.text
        done.append(wait_for_status(c, made.json()["id"]))
    assert all(r["status"] == "succeeded" for r in done), done
    return done


def _fits(page: Any, where: str) -> None:
    width = page.viewport["width"]
    scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll_width <= width, f"{where} scrolls sideways: {scroll_width} px > {width} px"


def _focused(page: Any) -> dict[str, str]:
    return page.evaluate("""() => { const a = document.activeElement;
        return { tag: a.tagName.toLowerCase(), id: a.id, text: a.textContent.trim(),
                 inMain: Boolean(a.closest('main')) }; }""")


def _wait_failed(page: Any, request: Any) -> str | None:
    """The request's failure once Playwright has reported it (a hang guard, no threshold)."""
    for _ in range(400):
        if request.failure:
            break
        page.wait_for_timeout(25)
    return request.failure


def _expect_page(page: Any, title: str) -> None:
    """The view named ``title`` is shown: its heading, the document's title, the focus."""
    expect(page.locator("main")).to_have_attribute("data-state", "ready")
    expect(page).to_have_title(f"{title} · dpflex")
    heading = page.locator("main h1").first
    expect(heading).to_be_focused()
    expect(heading).to_contain_text(title)


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_every_navigation_names_the_page_and_moves_the_focus_to_its_heading(
        sized_page: Any, runs: list[dict[str, Any]]) -> None:
    page = sized_page
    first = runs[0]["id"]
    page.goto("/runs", wait_until="domcontentloaded")
    expect(page.locator("#runs-table tr[data-run]").first).to_be_visible()
    expect(page).to_have_title("Runs · dpflex")
    assert _focused(page)["tag"] == "body"  # a page load leaves the focus to the browser

    for nav, title in (("fleets", "Fleets"), ("profiles", "Profiles"), ("compare", "Compare runs"),
                       ("account", "Account"), ("new-run", "New run"), ("runs", "Runs")):
        page.click(f"header nav a[data-nav='{nav}']")
        _expect_page(page, title)
        _fits(page, nav)
        if nav == "fleets":
            screenshot(page, f"navigation-fleets-{_size(page.viewport)}", full_page=False)

    page.click(f"#runs-table a[href='/runs/{first}']")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    expect(page).to_have_title(f"Run #{first} · dpflex")  # the heading's name, not its badge
    expect(page.locator("main h1")).to_be_focused()
    _fits(page, "run page")
    screenshot(page, f"navigation-run-{_size(page.viewport)}", full_page=False)

    page.go_back()  # back is a navigation too
    _expect_page(page, "Runs")
    page.go_forward()
    expect(page).to_have_title(f"Run #{first} · dpflex")
    expect(page.locator("main h1")).to_be_focused()

    page.click("#time-zone")  # a redraw in place: the focus stays on the switch
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    assert _focused(page)["id"] == "time-zone"
    expect(page).to_have_title(f"Run #{first} · dpflex")
    page.click("#time-zone")

    page.evaluate("() => { history.pushState({}, '', '/no-such-page'); "
                  "dispatchEvent(new PopStateEvent('popstate')); }")
    _expect_page(page, "Page not found")


def test_leaving_a_run_for_another_aborts_its_answer_still_on_its_way(
        page: Any, runs: list[dict[str, Any]]) -> None:
    slow, fast = runs[0]["id"], runs[1]["id"]
    held: list[Any] = []
    asked: list[str] = []
    page.on("request", lambda r: asked.append(r.url))

    def hold(route: Any) -> None:
        if not held:  # the first answer of the slow run is held back
            held.append(route)
            return
        route.continue_()

    page.route(re.compile(rf"/api/runs/{slow}$"), hold)
    page.goto("/runs", wait_until="domcontentloaded")
    page.click(f"#runs-table a[href='/runs/{slow}']")
    for _ in range(400):  # hang guard: the handler runs as Playwright dispatches events
        if held:
            break
        page.wait_for_timeout(25)
    assert len(held) == 1
    page.go_back()  # quickly on to the other run, through the list
    page.click(f"#runs-table a[href='/runs/{fast}']")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")

    # the slow run's request was aborted when its page was left: its answer, let through
    # now (last), has nothing left to answer
    assert _wait_failed(page, held[0].request) == "net::ERR_ABORTED"
    try:
        held[0].continue_()
    except Exception:  # noqa: BLE001  Playwright may refuse to continue an aborted request
        pass
    page.evaluate("() => new Promise((done) => requestAnimationFrame(() => done()))")
    expect(page.locator("main h1")).to_contain_text(f"Run #{fast}")
    expect(page).to_have_title(f"Run #{fast} · dpflex")
    assert page.url.endswith(f"/runs/{fast}")
    assert not [u for u in asked if f"/api/runs/{slow}/" in u], asked  # nothing more of it


def test_a_filter_changed_before_the_list_came_aborts_the_older_ask(
        page: Any, runs: list[dict[str, Any]]) -> None:
    held: list[Any] = []

    def hold(route: Any) -> None:
        if "status=failed" in route.request.url and not held:
            held.append(route)
            return
        route.continue_()

    page.route(re.compile(r"/api/runs\?"), hold)
    page.goto("/runs", wait_until="domcontentloaded")
    table = page.locator("#runs-table")
    expect(table).to_have_attribute("data-shown", re.compile("sort=created"))
    page.select_option("#filter-status", "failed")
    for _ in range(400):
        if held:
            break
        page.wait_for_timeout(25)
    assert len(held) == 1
    page.select_option("#filter-status", "succeeded")
    expect(table).to_have_attribute("data-shown", re.compile("status=succeeded"))
    assert _wait_failed(page, held[0].request) == "net::ERR_ABORTED"
    try:
        held[0].continue_()
    except Exception:  # noqa: BLE001  Playwright may refuse to continue an aborted request
        pass
    page.evaluate("() => new Promise((done) => requestAnimationFrame(() => done()))")
    expect(table).to_have_attribute("data-shown", re.compile("status=succeeded"))
    statuses = set(table.locator("tr[data-run]").evaluate_all(
        "rows => rows.map(r => r.dataset.status)"))
    assert statuses == {"succeeded"}, statuses
    assert "status=succeeded" in page.url
