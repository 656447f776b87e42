"""Browser tests of publishing (Chromium): the run page shows what a release would spend,
Publish shows the public link once, the public page opens in a fresh context with no
session (the chart drawn, no CSP violation, no private column), revoking it makes the
link 404; the profile page draws its PV source's ledger and its upload form offers the
sources, the new-run form says what a release would spend, and an admin sets a source's
sensitivity and the budget on the Account page."""

from __future__ import annotations

import re
import time
from typing import Any

import pytest

from dashboard_support import CSP_LISTENER, VIEWPORT, Server, screenshot
from release_support import (
    PRIVATE_NAMES,
    composed,
    secret_fleet_csv,
)
from service_support import profile_csv


@pytest.fixture(scope="module")
def released_run(server: Server) -> dict[str, Any]:
    c = server.client
    fleet = c.post(
        "/api/fleets",
        data={"name": "Confidential fleet name"},
        files={"file": ("f.csv", secret_fleet_csv(), "text/csv")},
    ).json()
    profile = c.post(
        "/api/profiles",
        data={"name": "Confidential profile name"},
        files={"file": ("p.csv", profile_csv(4), "text/csv")},
    ).json()
    r = c.post(
        "/api/runs",
        json={
            "fleet_id": fleet["id"],
            "profile_id": profile["id"],
            "control": {"controller": "greedy"},
            "privacy": {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0},
        },
    )
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    deadline = time.monotonic() + 120
    while c.get(f"/api/runs/{run_id}").json()["status"] != "succeeded":
        assert time.monotonic() < deadline
        time.sleep(0.1)
    return {"run_id": run_id, "profile_id": profile["id"]}


def test_publish_from_the_run_page_open_it_without_a_session_and_revoke(
    page: Any, browser: Any, server: Server, released_run: dict[str, Any]
) -> None:
    # before the source has a sensitivity nothing can be published
    page.goto(f"/runs/{released_run['run_id']}#publish")
    page.wait_for_selector("#release-preview[data-state=ready]")
    assert "an admin sets its sensitivity" in page.inner_text("#release-blocked")
    # the admin sets the default source's sensitivity and the budget on the Account page
    page.goto("/account")
    page.wait_for_selector("#sources-panel[data-state=ready]")
    assert "sensitivity not set" in page.inner_text("#source-list")
    row = page.locator("#source-list li").first
    row.locator("input[id$='-dq']").fill("3")
    row.locator("input[id$='-lat']").fill("39.74")
    row.locator("input[id$='-lon']").fill("-105.18")
    row.locator("button[type=submit]").click()
    page.wait_for_selector("#source-list:has-text('ΔQ 3 kW')")
    assert "39.74°, -105.18°" in page.inner_text("#source-list")
    page.fill("#source-name", "Roof B")
    page.fill("#source-dq", "5")
    page.click("#source-form button[type=submit]")
    page.wait_for_selector("#source-list:has-text('Roof B')")
    page.wait_for_selector("#budget-panel[data-state=ready]")
    assert "No budget is set" in page.inner_text("#budget-now")
    assert "24-hour window" in page.inner_text("#budget-explanation")
    page.fill("#budget-epsilon", str(composed(2)))
    page.click("#budget-form button[type=submit]")
    shown = f"{composed(2):,.4f}".rstrip("0").rstrip(".")  # the page's fmt(x, 4)
    page.wait_for_selector(f"#budget-now:has-text('Budget: ε {shown}')")
    screenshot(page, "account_sources")

    page.goto(f"/runs/{released_run['run_id']}#publish")
    page.wait_for_selector("#release-preview[data-state=ready]")
    spend = page.inner_text("#release-spend")
    assert "in any 24 hours (PLD at δ" in spend and "would remain" in spend, spend
    assert "“Default”" in spend, spend
    page.click("#publish-run")  # the first click asks, naming the spend
    confirm = page.inner_text("#publish-run")
    assert confirm.startswith("Confirm: publish, spending up to ε") and "“Default”" in confirm
    assert page.locator("#release-url").count() == 0
    assert page.locator("#release-table [data-release]").count() == 0
    page.click("#publish-run")
    link = page.wait_for_selector("#release-url")
    url = link.get_attribute("href")
    assert url and "/public/releases/" in url
    page.wait_for_selector("#release-table [data-release]")
    # publishing the same run again would spend nothing
    page.wait_for_selector("#release-spend:has-text('spends nothing')")
    assert "Already published: release" in page.inner_text("#release-already")
    page.click("#publish-run")
    assert "same draw, spends nothing" in page.inner_text("#publish-run")
    screenshot(page, "release_run_page")
    page.click("[data-audit]")
    page.wait_for_selector("#release-audit-chart[data-traces='3']")
    # the scope sentence and the first panel's title never print on each other
    audit_chart = page.locator("#release-audit-chart")
    scope_box = audit_chart.locator(".annotation", has_text="Only the released").bounding_box()
    panel_box = audit_chart.locator(".annotation", has_text="sampled and realised").bounding_box()
    assert scope_box and panel_box
    assert (scope_box["y"] + scope_box["height"] <= panel_box["y"]
            or panel_box["y"] + panel_box["height"] <= scope_box["y"]), (scope_box, panel_box)
    assert "Only the released reference" in page.inner_text("#release-audit-scope")

    # anyone with the link, no session, in a fresh context
    context = browser.new_context(viewport=VIEWPORT)
    context.add_init_script(CSP_LISTENER)
    public = context.new_page()
    errors: list[str] = []
    console: list[str] = []
    public.on("pageerror", lambda exc: errors.append(str(exc)))
    public.on("console", lambda msg: console.append(msg.text))
    try:
        answer = public.goto(url)
        assert answer is not None and answer.status == 200
        public.wait_for_selector("#release-chart[data-drawn='1']", timeout=20_000)
        # the title hangs below the mode bar (PNG export, zoom; 28 px from the top)
        svg_box = public.locator("#release-chart .main-svg").first.bounding_box()
        title_box = public.locator("#release-chart .gtitle").bounding_box()
        assert svg_box and title_box and title_box["y"] >= svg_box["y"] + 28, (svg_box,
                                                                                 title_box)
        text = public.inner_text("body")
        for fact in ("ε per step", "ε per hour", "ε per day", "Laplace", "PV source",
                     "Default", "basic composition"):
            assert fact in text, fact
        html = public.content()
        for name in PRIVATE_NAMES:
            assert name not in html, name
        assert context.cookies() == []
        # its times follow the dashboard's rule: UTC, labelled (no raw ISO with an offset)
        steps_row = public.get_by_role("row", name=re.compile(r"^Steps ")).inner_text()
        assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC to \d{4}-\d\d-\d\d \d\d:\d\d UTC",
                         steps_row), steps_row
        screenshot(public, "release_public_page")
        assert not errors, errors
        assert not [m for m in console if "Content Security Policy" in m]
        assert public.evaluate("() => window.__cspViolations || []") == []

        # profile page: its source's ledger chart, one release; the upload offers sources
        page.goto(f"/profiles?chart={released_run['profile_id']}")
        page.wait_for_selector("#profile-ledger[data-releases='1']")
        assert "1 release on PV source “Default”" in page.inner_text("#profile-ledger-words")
        page.wait_for_selector("#profile-source[data-state=ready]")
        options = page.locator("#profile-source option").all_inner_texts()
        assert options == ["Default (ΔQ 3 kW, default)", "Roof B (ΔQ 5 kW)"], options
        assert page.input_value("#profile-source") == page.locator(
            "#profile-source option").first.get_attribute("value")

        # new-run form: what a release of this run would spend
        page.goto(f"/new-run?profile={released_run['profile_id']}")
        page.wait_for_selector("#privacy-live[data-accounting=ready]")
        page.wait_for_selector("#release-live:has-text('If published')")

        # revoke: the link is gone
        page.goto(f"/runs/{released_run['run_id']}#publish")
        page.wait_for_selector("[data-revoke-release]")
        page.click("[data-revoke-release]")
        page.click("[data-revoke-release]")  # the confirming second click
        page.wait_for_selector("#release-table .badge-cancelled")
        gone = public.goto(url)
        assert gone is not None and gone.status == 404
        assert public.inner_text("h1") == "No such release"  # a page, not raw JSON
        # the draw stays spent: publishing it again still spends nothing
        page.wait_for_selector("#release-spend:has-text('spends nothing')")
    finally:
        context.close()
