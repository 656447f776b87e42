"""The admins' pages and the site-time switch, in real Chromium against a real
``dpflex serve``, at 1280x800 and 390x844 without sideways scrolling: /users lists,
creates, re-roles and deletes the organisation's users; /audit pages the log newest
first and filters it by action and actor; anyone else sees no nav entry and an "admins
only" page; the header's switch shows run, runs-list, profile and violation times, and the
time axes of the run's and the profile's charts, at the site's UTC offset (labelled
"(site)"), remembered across page loads, and back in UTC.
Screenshots: test-artifacts/e2e/admin-*.png, site-time-*.png."""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from service_support import fleet_csv, profile_csv, wait_for_status

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]
PASSWORD = "a long enough password"
OPERATOR = "operator@example.org"
SITE_OFFSET = timedelta(hours=2)
"""The profile of these tests is at UTC+02:00: neither the server's UTC nor the browser's
Asia/Tokyo (UTC+09:00), so a time shown in either zone would be caught."""


def _size(viewport: dict[str, int]) -> str:
    return f"{viewport['width']}x{viewport['height']}"


@pytest.fixture(scope="module")
def site(server: Server) -> dict[str, Any]:
    """A fleet, a 24-step profile at UTC+02:00 and a finished greedy run on it; an
    operator who signed in a few times (entries for the audit log)."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "six homes"},
                   files={"file": ("fleet.csv", fleet_csv(6), "text/csv")}).json()
    text = profile_csv(6)
    assert "-05:00" in text
    profile = c.post("/api/profiles", data={"name": "a day in Berlin"}, files={
        "file": ("berlin.csv", text.replace("-05:00", "+02:00"), "text/csv")}).json()
    assert profile["utc_offset_minutes"] == 120, profile
    made = c.post("/api/runs", json={
        "fleet_id": fleet["id"], "profile_id": profile["id"],
        "privacy": {"mechanism": "laplace", "epsilon": 0.5, "sensitivity_kw": 3.0},
        "control": {"controller": "greedy"}})
    assert made.status_code == 202, made.text
    run = wait_for_status(c, made.json()["id"])
    assert run["status"] == "succeeded", run
    assert c.post("/api/users", json={"email": OPERATOR, "role": "operator",
                                      "password": PASSWORD}).status_code == 201
    for _ in range(3):
        httpx.post(f"{server.url}/api/session", json={"email": OPERATOR, "password": PASSWORD},
                   timeout=30).raise_for_status()
    return {"fleet": fleet, "profile": profile, "run": run}


def _fits(page: Any, where: str) -> None:
    """No sideways scroll; the nav and the time-zone switch on screen."""
    width = page.viewport["width"]
    scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll_width <= width, f"{where} scrolls sideways: {scroll_width} px > {width} px"
    for node in [*page.locator("header nav a:visible").all(), page.locator("#time-zone")]:
        box = node.bounding_box()
        assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, (
            f"{node.inner_text()} off screen on {where}: {box}")


def _goto(page: Any, url: str) -> None:
    """Open ``url``; what a test waits for next is the view's own state (the page's
    "load" also waits for plotly.min.js, which a loaded 2-core machine took over 20 s to
    serve)."""
    page.goto(url, wait_until="domcontentloaded")


def _time_axes(page: Any, chart_id: str) -> dict[str, Any]:
    """The titles of the time axes of a drawn chart, and the first x of its first trace."""
    return page.evaluate(
        """(id) => {
            const node = document.getElementById(id);
            const titles = Object.entries(node.layout)
                .filter(([k, v]) => /^xaxis\\d*$/.test(k) && v.title && v.title.text
                        && v.title.text.startsWith('time'))
                .map(([, v]) => v.title.text);
            const first = node.data.find((t) => Array.isArray(t.x) && typeof t.x[0] === 'string');
            return { titles, first: first ? first.x[0] : null };
        }""", chart_id)


def _site(iso: str) -> str:
    shown = datetime.fromisoformat(iso).astimezone(UTC) + SITE_OFFSET
    return shown.strftime("%Y-%m-%d %H:%M") + " UTC+02:00 (site)"


def _utc(iso: str) -> str:
    return datetime.fromisoformat(iso).astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_an_admin_lists_creates_reroles_and_deletes_users(
        sized_page: Any, server: Server, site: dict[str, Any]) -> None:
    page = sized_page
    email = f"new-{_size(page.viewport)}@example.org"
    _goto(page, "/users")
    expect(page.locator("main")).to_have_attribute("data-state", "ready")
    expect(page.locator("header nav a[data-nav='users']")).to_be_visible()
    expect(page.locator("header nav a[data-nav='audit']")).to_be_visible()
    me = page.locator("#users-table tr[data-email='admin@example.org']")
    expect(me).to_contain_text("(you)")
    expect(me.locator("select")).to_be_disabled()
    operator = page.locator(f"#users-table tr[data-email='{OPERATOR}']")
    last = server.client.get("/api/audit", params={"action": "sign_in", "actor": OPERATOR}
                             ).json()[0]["created_at"]
    expect(operator.locator(".last-sign-in")).to_have_text(_utc(last))

    page.fill("#user-email", email)
    page.select_option("#user-role", "operator")
    page.fill("#user-password", "short")
    page.click("#user-form button[type=submit]")  # the browser's own check: 10 characters
    expect(page.locator(f"#users-table tr[data-email='{email}']")).to_have_count(0)
    page.fill("#user-password", PASSWORD)
    page.click("#user-form button[type=submit]")
    expect(page.locator("#user-created-note")).to_contain_text(f"Created {email} (operator)")
    row = page.locator(f"#users-table tr[data-email='{email}']")
    expect(row.locator(".last-sign-in")).to_have_text("never")
    expect(row.locator(".state")).to_have_text("password set")
    _fits(page, "/users")
    screenshot(page, f"admin-users-{_size(page.viewport)}")

    page.fill("#user-email", email)  # the same e-mail again: the server's 409, said
    page.fill("#user-password", PASSWORD)
    page.click("#user-form button[type=submit]")
    expect(page.locator("#user-error")).to_contain_text("this one is taken")

    row.locator("select").select_option("viewer")
    expect(row.locator("select")).to_be_enabled()
    users = {u["email"]: u for u in server.client.get("/api/users").json()}
    assert users[email]["role"] == "viewer"
    delete = row.get_by_role("button", name=f"Delete user {email}")
    delete.click()
    expect(delete).to_have_text("Confirm delete")
    delete.click()
    expect(page.locator(f"#users-table tr[data-email='{email}']")).to_have_count(0)
    assert email not in server.client.get("/api/users").text


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_audit_log_pages_newest_first_and_filters_by_action_and_actor(
        sized_page: Any, server: Server, site: dict[str, Any]) -> None:
    page = sized_page
    _goto(page, "/audit?limit=4")
    expect(page.locator("#audit-count")).to_contain_text(re.compile(r"entries 1–4 of \d+"))
    rows = page.locator("#audit-table tr[data-entry]")
    first = [int(x) for x in rows.evaluate_all("rows => rows.map(r => r.dataset.entry)")]
    newest = server.client.get("/api/audit", params={"limit": 4}).json()  # reads add none
    assert first == [e["id"] for e in newest], (first, newest)
    assert first == sorted(first, reverse=True)
    expect(rows.first.locator(".when")).to_have_text(
        datetime.fromisoformat(newest[0]["created_at"]).astimezone(UTC)
        .strftime("%Y-%m-%d %H:%M:%S UTC"))
    expect(rows.first.locator(".actor")).to_have_text(newest[0]["actor"])
    page.click("#audit-pager .pager-next")
    expect(page.locator("#audit-count")).to_contain_text(re.compile(r"entries 5–8 of \d+"))
    second = [int(x) for x in page.locator("#audit-table tr[data-entry]").evaluate_all(
        "rows => rows.map(r => r.dataset.entry)")]
    assert max(second) < min(first)
    assert "offset=4" in page.url

    page.select_option("#audit-action", "sign_in")
    shown = page.locator("#audit-table")
    expect(shown).to_have_attribute("data-shown", re.compile("action=sign_in"))
    actions = set(page.locator("#audit-table tr[data-entry]").evaluate_all(
        "rows => rows.map(r => r.dataset.action)"))
    assert actions == {"sign_in"}, actions
    page.fill("#audit-actor", "OPERATOR@")
    expect(shown).to_have_attribute("data-shown", re.compile("actor=OPERATOR"))
    actors = set(page.locator("#audit-table td.actor").all_inner_texts())
    assert actors == {OPERATOR}, actors
    page.select_option("#audit-action", "upload")
    expect(page.locator("#audit-count")).to_have_text("no entry matches")
    expect(page.locator("#audit-table")).to_contain_text("No entry matches these filters.")
    page.select_option("#audit-action", "")
    page.fill("#audit-actor", "")
    expect(page.locator("#audit-table")).to_have_attribute("data-shown", "?limit=4&offset=0")
    # what the admin did through the API: the upload names the profile in its detail
    _goto(page, "/audit?action=upload")
    details = page.locator("#audit-table td.detail")
    expect(details.filter(has_text="name: a day in Berlin")).to_have_count(1)
    _fits(page, "/audit")
    screenshot(page, f"admin-audit-{_size(page.viewport)}")


@pytest.mark.parametrize("viewport", [DESKTOP, PHONE], ids=["1280x800", "390x844"])
def test_anyone_but_an_admin_sees_no_admin_entry_and_an_admins_only_page(
        browser: Any, server: Server, site: dict[str, Any], viewport: dict[str, int]) -> None:
    context = browser.new_context(viewport=viewport, base_url=server.url)
    errors: list[str] = []
    try:
        server.sign_in(context, email=OPERATOR, password=PASSWORD)
        page = context.new_page()
        page.viewport = viewport
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.set_default_timeout(20_000)
        for url, title in (("/users", "Users"), ("/audit", "Audit log")):
            _goto(page, url)
            expect(page.locator("main")).to_have_attribute("data-state", "ready")
            expect(page.locator("main h1")).to_have_text(title)
            expect(page.locator("#admins-only")).to_contain_text("Admins only.")
            expect(page.locator("#admins-only")).to_contain_text(f"{OPERATOR} (operator)")
            expect(page.locator("#audit-table, #users-table")).to_have_count(0)
            expect(page.locator("header nav a[data-nav='runs']")).to_be_visible()
            expect(page.locator("header nav a[data-nav='users']")).to_be_hidden()
            expect(page.locator("header nav a[data-nav='audit']")).to_be_hidden()
            _fits(page, url)
        screenshot(page, f"admin-only-{_size(viewport)}")
    finally:
        context.close()
    assert not errors, errors


@pytest.mark.parametrize("viewport", [DESKTOP, PHONE], ids=["1280x800", "390x844"])
def test_the_site_time_switch_shows_the_sites_offset_labelled_and_remembers_it(
        browser: Any, server: Server, site: dict[str, Any], viewport: dict[str, int]) -> None:
    from dashboard_support import open_page

    run, profile = site["run"], site["profile"]
    with open_page(browser, server, viewport, timezone_id="Asia/Tokyo") as page:
        _goto(page, "/runs")
        created = page.locator(f"tr[data-run='{run['id']}'] td").nth(5)
        expect(created).to_have_text(_utc(run["created_at"]))
        switch = page.locator("#time-zone")
        expect(switch).to_have_text("Times: UTC")
        expect(switch).to_have_attribute("aria-pressed", "false")
        switch.click()
        expect(switch).to_have_text("Times: site")
        expect(switch).to_have_attribute("aria-pressed", "true")
        created = page.locator(f"tr[data-run='{run['id']}'] td").nth(5)
        expect(created).to_have_text(_site(run["created_at"]))
        _fits(page, "/runs (site time)")
        screenshot(page, f"site-time-runs-{_size(viewport)}")

        _goto(page, f"/runs/{run['id']}")  # a new page load: the choice is remembered
        expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
        expect(page.locator("#time-zone")).to_have_text("Times: site")
        expect(page.locator(".run-meta")).to_contain_text(f"created {_site(run['created_at'])}")
        expect(page.locator("#chart-zone-note")).to_have_count(0)  # the charts agree now
        start = datetime.fromisoformat(profile["start"])
        for chart in ("tracking", "temperatures", "noise", "forecast", "solver"):
            axes = _time_axes(page, f"chart-{chart}")
            assert axes["titles"] == ["time (UTC+02:00, site)"], (chart, axes)
            # the first step at the site's wall-clock time, as the profile's file wrote it
            assert axes["first"] == start.strftime("%Y-%m-%d %H:%M:%S"), (chart, axes)
        expect(page.locator("#chart-tracking")).to_have_attribute("data-time-axes", "site")
        page.locator("#chart-tracking").scroll_into_view_if_needed()
        screenshot(page, f"site-time-run-chart-{_size(viewport)}", full_page=False)
        _fits(page, "run page (site time)")
        screenshot(page, f"site-time-run-{_size(viewport)}", full_page=False)

        _goto(page, f"/profiles?chart={profile['id']}")
        row = page.locator("#profile-list tr", has_text="a day in Berlin").first
        assert start.utcoffset() == SITE_OFFSET
        chart = page.locator("#profile-chart")
        expect(chart).to_have_attribute("data-time-axes", "site")
        axes = _time_axes(page, "profile-chart")
        assert axes["titles"] == ["time (UTC+02:00, site)"], axes
        assert axes["first"] == start.strftime("%Y-%m-%d %H:%M:%S"), axes
        expect(page.locator("#profile-ledger")).to_have_attribute("data-time-axes", "site")
        screenshot(page, f"site-time-profile-{_size(viewport)}")
        # a profile's timestamps are shown at their own offset, as the file wrote them
        expect(row).to_contain_text(start.strftime("%Y-%m-%d %H:%M") + " UTC+02:00 (site)")
        expect(row).to_contain_text(_site(profile["end"]))
        expect(row.locator(".site-offset")).to_have_text("UTC+02:00")
        _fits(page, "/profiles (site time)")

        page.locator("#time-zone").click()  # and back to UTC, on the page shown
        expect(page.locator("#time-zone")).to_have_text("Times: UTC")
        expect(page.locator("#profile-chart")).to_have_attribute("data-time-axes", "utc")
        assert _time_axes(page, "profile-chart")["titles"] == ["time (UTC)"]
        row = page.locator("#profile-list tr", has_text="a day in Berlin").first
        expect(row).to_contain_text(_utc(profile["start"]))
        expect(row.locator(".site-offset")).to_have_text("UTC+02:00")
        _goto(page, f"/runs/{run['id']}")
        expect(page.locator(".run-meta")).to_contain_text(f"created {_utc(run['created_at'])}")
        expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
        for chart in ("tracking", "temperatures", "noise", "forecast", "solver"):
            axes = _time_axes(page, f"chart-{chart}")
            assert axes["titles"] == ["time (UTC)"], (chart, axes)
            assert axes["first"] == start.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S"), axes


def test_the_pages_lists_are_the_servers(page: Any, server: Server) -> None:
    """The audit page's action filter, the runs page's filters, the users page's roles and
    the new-run form's selects offer exactly the core's names (GET /api/meta), in order."""
    from dpflex.core.enumerations import enumerations

    names = enumerations()
    assert server.client.get("/api/meta").json() == names

    def options(selector: str) -> list[str]:
        return [v for v in page.locator(f"{selector} option").evaluate_all(
            "options => options.map(o => o.value)") if v != ""]

    _goto(page, "/audit")
    expect(page.locator("#audit-action option").nth(1)).to_be_attached()
    assert options("#audit-action") == names["audit_actions"]
    _goto(page, "/runs")
    expect(page.locator("#filter-status option").nth(1)).to_be_attached()
    assert options("#filter-status") == names["run_statuses"]
    assert options("#filter-controller") == names["controllers"]
    assert options("#filter-forecaster") == names["forecasters"]
    _goto(page, "/users")
    expect(page.locator("#user-role option").nth(1)).to_be_attached()
    assert options("#user-role") == names["roles"]
    _goto(page, "/new-run")
    expect(page.locator("#run-controller option").nth(1)).to_be_attached()
    assert options("#run-controller") == names["controllers"]
    assert options("#run-mechanism") == names["mechanisms"]
    assert sorted(options("#run-forecast")) == sorted(names["forecasters"])
    assert options("#run-forecast")[-1] == "perfect"  # the oracle last
