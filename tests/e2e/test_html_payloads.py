"""HTML in names stays text on every page, charts included, in real Chromium.

A fleet and a profile are uploaded with names that are HTML payloads and run; a second
fleet holds building ids that are HTML (written straight into the database, as data
stored before ids were validated would be) and is run too. Every page that shows them
(the lists, the new-run form, the run pages with their Plotly legends and titles, the
compare page) must show the payload as text, create no element from it, run none of it
(``window.__pwned`` stays undefined) and raise no Content-Security-Policy violation (the
``page`` fixture fails the test on any)."""

from __future__ import annotations

import hashlib
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server, csp_violations, screenshot
from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS, Fleet
from dpflex.storage import fleets as fleet_repo
from dpflex.storage.accounts import local_organisation_id as local_org
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from payloads import HTML_NAMES
from service_support import fleet_csv, profile_csv, run_body, small_fleet, wait_for_status

IMG, LINK = HTML_NAMES["img"], HTML_NAMES["link"]
LEGACY_IDS = (LINK, IMG, "<b>bold</b>", "b4", "b5", "b6")
STEPS = 6

INJECTED = """() => Array.from(document.querySelectorAll(
    'img[src="x"], [href*="evil"], [*|href*="evil"], b, [onerror]')).map(e => e.outerHTML)"""


def _store_legacy_fleet(server: Server) -> int:
    """A fleet whose building ids are HTML, stored through the repository (the upload
    refuses such ids)."""
    base = small_fleet(len(LEGACY_IDS))
    fleet = Fleet(LEGACY_IDS, *(getattr(base, c) for c in FLEET_NUMERIC_COLUMNS))
    db = Database.from_settings(server.settings)
    try:
        with db.write() as session:
            row = fleet_repo.create_fleet(session=session, name="legacy ids", fleet=fleet,
                                          organisation_id=local_org(session=session),
                                          sha256=hashlib.sha256(b"legacy").hexdigest(),
                                          now=utcnow())
            return int(row.id)
    finally:
        db.dispose()


@pytest.fixture(scope="module")
def hostile(server: Server) -> dict[str, Any]:
    c = server.client
    fleet = c.post("/api/fleets", data={"name": IMG},
                   files={"file": ("f.csv", fleet_csv(6), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": LINK},
                     files={"file": ("p.csv", profile_csv(6), "text/csv")}).json()
    assert fleet["name"] == IMG and profile["name"] == LINK  # names are free text
    legacy = _store_legacy_fleet(server)
    runs = []
    for fleet_id in (fleet["id"], legacy):
        run = c.post("/api/runs", json=run_body(fleet_id, profile["id"], steps=STEPS)).json()
        assert wait_for_status(c, run["id"])["status"] == "succeeded"
        runs.append(run["id"])
    return {"fleet": fleet, "profile": profile, "legacy": legacy, "runs": runs}


def _assert_inert(page: Any) -> None:
    assert page.evaluate("() => window.__pwned") is None
    assert page.evaluate(INJECTED) == []
    assert csp_violations(page) == []


def test_names_stay_text_in_the_lists_and_the_new_run_form(page: Any, hostile: dict) -> None:
    page.goto("/fleets")
    expect(page.locator("#fleet-list")).to_contain_text(IMG)
    _assert_inert(page)
    page.goto("/profiles")
    expect(page.locator("#profile-list")).to_contain_text(LINK)
    page.get_by_role("button", name=f"Chart of profile {LINK}").click()
    chart = page.locator("#profile-chart")
    expect(chart).to_have_attribute("data-traces", "3")
    expect(chart.locator(".gtitle")).to_have_text(
        f"Profile {LINK}: {hostile['profile']['steps']} steps of 60 min")
    _assert_inert(page)
    screenshot(page, "payload-profiles")
    page.goto("/runs")
    for run_id in hostile["runs"]:
        expect(page.locator(f"tr[data-run='{run_id}']")).to_contain_text(LINK)
    expect(page.locator(f"tr[data-run='{hostile['runs'][0]}']")).to_contain_text(IMG)
    _assert_inert(page)
    page.goto(f"/new-run?fleet={hostile['fleet']['id']}&profile={hostile['profile']['id']}")
    expect(page.locator("#run-fleet option:checked")).to_contain_text(IMG)
    expect(page.locator("#run-profile option:checked")).to_contain_text(LINK)
    _assert_inert(page)


def test_names_and_ids_stay_text_on_the_run_pages_and_in_their_chart_legends(
        page: Any, hostile: dict) -> None:
    named, legacy = hostile["runs"]
    page.goto(f"/runs/{named}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    expect(page.locator("main")).to_contain_text(f"{IMG} (6 buildings) · {LINK}")
    _assert_inert(page)
    page.goto(f"/runs/{legacy}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    legend = page.locator("#chart-temperatures .legendtext")
    for building_id in LEGACY_IDS:
        expect(legend.filter(has_text=building_id)).to_have_count(1)
    expect(page.locator("#chart-temperatures svg a")).to_have_count(0)
    _assert_inert(page)
    screenshot(page, "payload-run-page")


def test_names_stay_text_on_the_compare_page(page: Any, hostile: dict) -> None:
    first, second = hostile["runs"]
    page.goto(f"/compare?runs={first},{second}")
    expect(page.locator("#chart-compare")).to_have_attribute("data-traces", "3")
    expect(page.locator("#compare-table")).to_contain_text(IMG)
    expect(page.locator("#compare-table")).to_contain_text(LINK)
    _assert_inert(page)
    screenshot(page, "payload-compare")
