"""Screens that agree with the settings, in real Chromium against a real ``dpflex serve``:
every page at 1280x800 and 390x844 without sideways scrolling, the nav and the new-run
fields on screen; one labelled time rule (UTC); the dashboard's own not-found page; no
figures asked of an unfinished run; the epsilon warning; compare by controller; plurals,
errors said once, the steps the server accepts, PNG names. Screenshots: test-
artifacts/e2e/screens-*.png."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import (
    DESKTOP,
    VIEWPORTS,
    Server,
    open_page,
    screenshot,
    size_name,
)
from service_support import fleet_csv


def _pages(runs: dict[str, Any]) -> list[tuple[str, str]]:
    miqp, greedy = runs["miqp"]["id"], runs["greedy"]["id"]
    return [("runs", "/runs"), ("run-page", f"/runs/{miqp}"), ("new-run", "/new-run"),
            ("fleets", "/fleets"), ("profiles", "/profiles"),
            ("compare", f"/compare?runs={miqp},{greedy}"), ("account", "/account"),
            ("not-found", "/no-such-page")]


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
            expect(page.locator("#chart-compare")).to_have_attribute("data-traces", "6")
        if name == "account":
            expect(page.locator("#keys-table tbody tr")).to_have_count(4)
        scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
        assert scroll_width <= width, f"{url} scrolls sideways: {scroll_width} px > {width} px"
        for link in page.locator("header nav a:visible").all():  # hidden: not for this user
            box = link.bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, (
                f"nav link {link.inner_text()} off screen on {url}: {box}")
        screenshot(page, f"screens-{name}-{size_name(page.viewport)}")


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


def test_the_new_run_boxes_stay_clear_of_the_sticky_privacy_panel(
        page: Any, runs: dict[str, Any]) -> None:
    # at 1280 px a fieldset grew to its long select's width and ran under the panel
    page.goto("/new-run")
    expect(page.locator("main")).to_have_attribute("data-state", "ready")
    panel = page.locator(".live").bounding_box()
    assert panel is not None
    for box in page.locator("#new-run-form fieldset").all():
        edge = box.bounding_box()
        assert edge is not None and edge["x"] + edge["width"] <= panel["x"], (
            f"a new-run box ends at {edge['x'] + edge['width']:.0f} px, under the privacy "
            f"panel that starts at {panel['x']:.0f} px")
    # the forecaster's help text was cut to "'perfect' shows what a" under the panel
    hint = page.locator("#run-forecast-hint")
    expect(hint).to_have_text(
        "Realistic forecasters see only the past; 'perfect' shows what an oracle would do.")
    box = hint.bounding_box()
    assert box is not None and box["x"] + box["width"] <= panel["x"], box
    assert hint.evaluate("(e) => e.scrollWidth <= e.clientWidth && "
                         "e.scrollHeight <= e.clientHeight"), "the hint is clipped"


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_runs_list_keeps_status_rmse_and_whole_action_labels_on_screen(
        sized_page: Any, runs: dict[str, Any]) -> None:
    page = sized_page
    width = page.viewport["width"]
    page.goto("/runs")
    expect(page.locator("table.runs tbody tr")).to_have_count(2)
    for selector in ("td[data-label=status]", "td.rmse", "td.row-actions a",
                     "td.row-actions button"):
        for cell in page.locator(f"table.runs tbody {selector}").all():
            box = cell.bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, (
                f"{selector} is off screen at {width} px: {box}")
    labels = "table.runs td.row-actions a, table.runs td.row-actions button"
    for label in page.locator(labels).all():
        whole = label.evaluate("(e) => e.scrollWidth <= e.clientWidth")
        assert whole, f"the action label {label.inner_text()!r} is cut at {width} px"
    screenshot(page, f"screens-runs-list-{size_name(page.viewport)}")


@pytest.mark.parametrize("sized_page", [VIEWPORTS[0]], indirect=True)
def test_an_unknown_address_shows_the_dashboards_not_found_page(sized_page: Any) -> None:
    page = sized_page
    response = page.goto("/no-such-page")
    assert response is not None and response.status == 404
    expect(page.locator("main h1")).to_have_text("Page not found")
    expect(page.locator("main")).to_contain_text("Go to the runs")
    expect(page.locator("header nav")).to_be_visible()


def test_a_missing_fleet_says_so_like_a_missing_run_with_a_way_back(page: Any) -> None:
    """Seen on the demo: /fleets/99 said "This page could not be shown" (the router's
    catch-all) where /runs/999 says "Run #999", the reason and a link back."""
    page.goto("/fleets/999999")
    expect(page.locator("main")).to_have_attribute("data-state", "ready")
    expect(page.locator("main h1")).to_have_text("Fleet 999999")
    expect(page.locator("main .error-detail")).to_contain_text("fleet 999999 does not exist")
    expect(page.get_by_role("link", name="Back to the fleets")).to_have_attribute("href", "/fleets")
    assert "could not be shown" not in page.locator("main").inner_text()
    page.goto("/runs/999999")
    expect(page.locator("main h1")).to_have_text("Run #999999")
    expect(page.get_by_role("link", name="Back to the runs")).to_be_visible()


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


def _utc(iso: str) -> str:
    from datetime import UTC, datetime

    return datetime.fromisoformat(iso).astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")


def test_every_time_is_shown_in_utc_and_says_so(browser: Any, server: Server,
                                                runs: dict[str, Any]) -> None:
    # a browser far from UTC: a time in the browser's zone would show 5 hours off
    with open_page(browser, server, DESKTOP, timezone_id="America/Chicago") as page:
        run = runs["miqp"]
        page.goto(f"/runs/{run['id']}")
        expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
        expect(page.locator(".run-meta")).to_contain_text(f"created {_utc(run['created_at'])}")
        for chart in ("chart-tracking", "chart-temperatures", "chart-noise", "chart-solver"):
            titles = page.evaluate(
                """(id) => Object.entries(document.getElementById(id).layout)
                    .filter(([k, v]) => /^xaxis\\d*$/.test(k) && v.title && v.title.text)
                    .map(([, v]) => v.title.text)""", chart)
            assert "time (UTC)" in titles, (chart, titles)
        first_x = page.evaluate("() => document.getElementById('chart-tracking').data[2].x[0]")
        profile = runs["profile"]
        assert first_x.replace(" ", "T")[:16] == _utc(profile["start"])[:16].replace(" ", "T")
        page.goto("/runs")
        created = page.locator(f"tr[data-run='{run['id']}'] td").nth(5)
        expect(created).to_have_text(_utc(run["created_at"]))
        expect(page.locator(".updated")).to_contain_text(re.compile(r"\d\d:\d\d:\d\d UTC"))
        page.goto("/profiles")
        row = page.locator("#profile-list tr", has_text="one July day").first
        expect(row).to_contain_text(_utc(profile["start"]))
        expect(row).to_contain_text(_utc(profile["end"]))
        page.goto("/fleets")
        expect(page.locator("#fleet-list tr", has_text="six homes").first).to_contain_text(
            _utc(runs["fleet"]["created_at"]))
        screenshot(page, "screens-times-utc-1280x800", full_page=False)


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_a_large_epsilon_is_warned_about_and_never_badged_private(
        sized_page: Any, runs: dict[str, Any]) -> None:
    page = sized_page
    page.goto(f"/new-run?fleet={runs['fleet']['id']}&profile={runs['profile']['id']}")
    badge = page.locator("#protection-badge")
    for epsilon, text, words in (
            ("0.1", "private", "e^ε = 1.11 times"),
            ("3", "weak protection", "Weak protection: ε = 3 per step is above 1"),
            ("1000", "no meaningful protection", "e^ε = 10^434 times")):
        page.fill("#run-epsilon", epsilon)
        expect(badge).to_have_text(text)
        expect(page.locator("#protection-live")).to_contain_text(words)
    screenshot(page, f"screens-new-run-epsilon-warning-{size_name(page.viewport)}", full_page=False)
    greedy = runs["greedy"]  # epsilon 20 per step
    assert greedy["accounting"]["protection"] == "none"
    page.goto(f"/runs/{greedy['id']}")
    expect(page.locator("#privacy .badge-line .badge")).to_have_text("no meaningful protection")
    expect(page.locator("#protection-note")).to_have_text(greedy["accounting"]["protection_note"])
    expect(page.locator(".run-meta")).to_contain_text("no meaningful protection")
    assert page.locator("#privacy .badge-ok").count() == 0
    page.goto("/runs")
    expect(page.locator(f"tr[data-run='{greedy['id']}'] td").nth(1)).to_contain_text(
        "no meaningful protection")


def test_compare_draws_a_trace_per_controller_with_readable_ticks(
        page: Any, runs: dict[str, Any]) -> None:
    miqp, greedy = runs["miqp"]["id"], runs["greedy"]["id"]
    page.goto(f"/compare?runs={miqp},{greedy}")
    chart = page.locator("#chart-compare")
    expect(chart).to_have_attribute("data-traces", "6")
    traces = page.evaluate(
        "() => document.getElementById('chart-compare').data.map(t => [t.name, t.x])")

    def group(run: dict[str, Any]) -> str:
        forecast = run["control"].get("forecast")
        return run["control"]["controller"] + (f" + {forecast}" if forecast else "")

    assert [f"RMSE, all steps · {group(runs['miqp'])}", [0.5]] in traces
    assert [f"RMSE, all steps · {group(runs['greedy'])}", [20]] in traces
    ticks = page.evaluate("""() => [...document.querySelectorAll('#chart-compare .xtick text')]
        .map(t => t.textContent)""")
    assert ticks[:2] == ["0.5", "20"], ticks
    picker = page.locator("#compare-chooser")
    expect(picker.locator("label", has_text=f"#{miqp} ")).to_contain_text("miqp")
    expect(picker.locator("label", has_text=f"#{greedy} ")).to_contain_text("greedy")
    expect(page.locator("#compare-table")).to_contain_text(
        re.compile(r"greedy( \+ \S+ forecast)?, horizon"))
    screenshot(page, "screens-compare-by-controller-1280x800")


def test_counts_are_pluralised_and_pngs_are_named_after_the_run(
        page: Any, runs: dict[str, Any], tmp_path: Any) -> None:
    run = runs["miqp"]
    page.goto(f"/runs/{run['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    # 1 h steps: "1 step", never "1 steps"
    expect(page.locator("#privacy-ledger")).to_contain_text("1 step × ε, basic composition")
    assert "1 steps" not in page.locator("main").inner_text()
    page.locator("#chart-tracking").hover()
    with page.expect_download() as download:
        page.locator("#chart-tracking .modebar-btn[data-title^='Download plot']").click()
    assert download.value.suggested_filename == f"run_{run['id']}_tracking.png"
    page.goto("/fleets")
    one = tmp_path / "one_column.csv"
    one.write_text("building_id\nB1\n")
    page.set_input_files("#fleet-file", str(one))
    expect(page.locator(".preview-table caption")).to_contain_text("1 data row, 1 column")


def test_the_new_run_form_refuses_steps_the_server_refuses_and_says_an_error_once(
        page: Any, runs: dict[str, Any]) -> None:
    profile = runs["profile"]
    page.goto(f"/new-run?fleet={runs['fleet']['id']}&profile={profile['id']}")
    for steps in ("1", "2.5", str(profile["steps"] + 1)):
        page.fill("#run-steps", steps)
        expect(page.locator("#privacy-live-error")).to_contain_text(
            f"whole number in [2, {profile['steps']}]")
        # nothing is being checked: neither the ledger ("–", not "…") nor the badge says it is
        expect(page.locator("#ledger-day")).to_have_text("–")
        expect(page.locator("#protection-badge")).to_have_text("not checked: see below")
    page.fill("#run-steps", "2")
    expect(page.locator("#privacy-live-error")).to_have_count(0)
    expect(page.locator("#ledger-run-pure")).to_have_text("0.2")  # 2 steps x 0.1
    page.fill("#run-steps", "")
    page.fill("#run-epsilon", "1e-9")  # the server refuses it (epsilon in [1e-6, 1e3])
    page.get_by_role("button", name="Launch run").click()
    expect(page.locator("#run-epsilon-error")).to_be_visible()
    detail = page.locator("#run-epsilon-error").inner_text()
    assert detail
    expect(page.locator("#launch-error")).to_have_text("Not launched: see the marked field.")
    assert page.locator("#new-run-form").inner_text().count(detail) == 1


def test_the_privacy_preview_says_when_the_server_refuses_epsilon_and_says_it_once(
        page: Any, runs: dict[str, Any]) -> None:
    """Seen on the demo: epsilon 1e9 (the server takes [1e-6, 1e3]) left the preview
    "checking ε…" and "Checking what publishing this run would spend…" for good, with the
    server's reason below it, and after Launch the same reason again at the field."""
    page.goto(f"/new-run?fleet={runs['fleet']['id']}&profile={runs['profile']['id']}")
    expect(page.locator("#protection-badge")).to_have_text("private")
    page.fill("#run-epsilon", "1e9")
    expect(page.locator("#protection-badge")).to_have_text("refused")
    expect(page.locator("#accounting-error")).to_have_text(
        "Not checked: the server refuses this epsilon (see the marked field).")
    expect(page.locator("#run-epsilon-error")).to_contain_text("1000")
    expect(page.locator("#run-epsilon")).to_have_attribute("aria-invalid", "true")
    expect(page.locator("#release-live")).to_have_text("")
    detail = page.locator("#run-epsilon-error").inner_text()
    page.get_by_role("button", name="Launch run").click()
    expect(page.locator("#launch-error")).to_have_text("Not launched: see the marked field.")
    expect(page.locator("#run-epsilon-error")).to_have_text(detail)
    assert page.locator("main").inner_text().count(detail) == 1
    # accepted again: the mark goes, the preview checks and badges it
    page.fill("#run-epsilon", "1000")
    expect(page.locator("#protection-badge")).to_have_text("no meaningful protection")
    expect(page.locator("#run-epsilon-error")).to_be_hidden()
    expect(page.locator("#run-epsilon")).not_to_have_attribute("aria-invalid", "true")
    screenshot(page, "screens-preview-refused-epsilon")


def test_one_building_one_cell_and_one_skipped_row_are_singular(
        page: Any, server: Server, tmp_path: Any) -> None:
    """The new-run pickers, the upload preview's skipped rows and the server's CSV error
    count in the singular for one."""
    lone = server.client.post("/api/fleets", data={"name": "one home"},
                              files={"file": ("one.csv", fleet_csv(1), "text/csv")}).json()
    page.goto("/new-run")
    expect(page.locator(f"#run-fleet option[value='{lone['id']}']")).to_have_text(
        f"one home (id {lone['id']}, 1 building)")
    lines = fleet_csv(9).strip().splitlines()  # header and 9 rows; row 10 has one cell
    bad = tmp_path / "ten_rows.csv"
    bad.write_text("\n".join([*lines, "B10"]) + "\n")
    page.goto("/fleets")
    page.set_input_files("#fleet-file", str(bad))
    page.get_by_role("button", name="Upload fleet").click()
    error = page.locator(".error-box")
    expect(error).to_contain_text("the row has 1 cell but the header has")
    expect(page.locator(".preview-table tr.gap")).to_have_text("… 1 row …")  # row 9
    assert re.search(r"\b1 (cells|rows|buildings)\b", page.locator("main").inner_text()) is None
