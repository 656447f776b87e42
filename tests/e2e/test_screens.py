"""Screens that agree with the settings, in real Chromium against a
real ``dpflex serve``: every page at 1280x800 and 390x844 without sideways scrolling,
the nav and the new-run fields on screen; one labelled time rule (UTC); the dashboard's
own not-found page; no figures asked of an unfinished run; the solver panel naming both
limits, the absolute gap and what SCIP did; comfort parts that add up; the remaining
time from measured step times; a cancelled run's ledger; the epsilon warning; compare by
controller; plurals, errors said once, the steps the server accepts, PNG names.
Screenshots: test-artifacts/e2e/screens-*.png."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from dashboard_support import Server, open_page, screenshot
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
    screenshot(page, f"screens-runs-list-{_size(page.viewport)}")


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


UTC_STAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d UTC$")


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


def _kpi_numbers(page: Any, selector: str) -> list[float]:
    texts = page.locator(selector).all_inner_texts()
    return [float(t.split()[0].replace(",", "")) for t in texts]


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_solver_panel_names_both_limits_the_absolute_gap_and_what_scip_did(
        sized_page: Any, runs: dict[str, Any]) -> None:
    page = sized_page
    run = runs["miqp"]
    m, control = run["metrics"], run["control"]
    page.goto(f"/runs/{run['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    card = page.locator("#kpi-solver")
    expect(card).to_contain_text(
        f"SCIP by its work limit of {control['scip_work_limit']:,} nodes × sequences and its "
        f"clock cap {control['solve_time_limit_s']:g} s (it binds SCIP only")
    expect(card).to_contain_text("the heuristics by a work budget of 2e8 sequence evaluations")
    gap = page.locator("#kpi-gap")
    expect(gap.locator(".kpi-value")).to_have_text(re.compile(r"^median \d[\d.]* %$"))
    expect(gap).to_contain_text("p95")
    expect(gap).to_contain_text("objective units")
    expect(gap).to_contain_text(
        f"SCIP ran at {m['steps_scip_ran']} of {m['steps']} steps: it improved the heuristics' "
        f"plan at {m['steps_scip_improved']} step")
    expect(gap).to_contain_text(f"certified it optimal at {m['steps_scip_certified']} step")
    expect(gap).to_contain_text(
        f"optimal (proven within the {100 * control['mip_gap']:g} % gap setting) in all")
    switches = page.locator("#kpi-switches")
    expect(switches).to_contain_text(
        f"the most-switched unit switched {m['switches_per_unit_max']:,} times over the whole run")
    expect(switches.locator('[data-part="starts"]')).to_contain_text(
        "Starts per unit per day: mean ")
    expect(switches.locator('[data-part="spells"]')).to_contain_text(
        f"{m['spells_shorter_than_minimum']} shorter than the unit's minimum on/off time "
        "(no minimum on/off times set).")
    layout = page.evaluate("() => document.getElementById('chart-solver').layout")
    names = page.evaluate("() => document.getElementById('chart-solver').data.map(t => t.name)")
    assert names == ["whole step time",
                     f"SCIP clock cap {control['solve_time_limit_s']:g} s (binds SCIP only)",
                     "relative gap", "absolute gap"]
    tracking_end = page.evaluate(
        "() => document.getElementById('chart-tracking').data[2].x.slice(-1)[0]")
    assert layout["xaxis"]["range"][1] == tracking_end  # ends where the others end
    assert layout["title"]["text"].endswith(
        "heuristics: ≤ 2e8 evaluations per step<br>SCIP: "
        f"≤ {control['scip_work_limit']:g} nodes × sequences per step<br>"
        f"SCIP clock cap: {control['solve_time_limit_s']:g} s per step")
    page.locator("#solver").scroll_into_view_if_needed()
    screenshot(page, f"screens-solver-panel-{_size(page.viewport)}", full_page=False)


def test_a_greedy_runs_solver_panel_does_not_credit_scip(page: Any,
                                                         runs: dict[str, Any]) -> None:
    """Seen on the demo: a greedy run's step times were labelled "(heuristics and SCIP)"
    on the card and "whole step time (heuristics + SCIP)" on the chart; it runs no SCIP."""
    greedy, miqp = runs["greedy"], runs["miqp"]
    page.goto(f"/runs/{greedy['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    card = page.locator("#kpi-solver")
    expect(card).to_contain_text("per step (the greedy controller, no SCIP)")
    expect(card).not_to_contain_text("heuristics and SCIP")
    titles = page.evaluate("""() => document.getElementById('chart-solver').layout.annotations
        .map(a => a.text)""")
    assert "whole step time (greedy, no SCIP)" in titles, titles
    assert not any("SCIP)" in t and "heuristics" in t for t in titles), titles
    page.goto(f"/runs/{miqp['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    expect(page.locator("#kpi-solver")).to_contain_text("per step (heuristics and SCIP)")
    titles = page.evaluate("""() => document.getElementById('chart-solver').layout.annotations
        .map(a => a.text)""")
    assert "whole step time (heuristics + SCIP)" in titles, titles


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_solver_panels_title_is_whole_on_screen(
        sized_page: Any, runs: dict[str, Any]) -> None:
    """Every line of the solver panel's title lies inside the chart's SVG and the viewport
    (it was cut at the top, and its SCIP line ran off a phone), above the first panel's
    title."""
    page = sized_page
    page.goto(f"/runs/{runs['miqp']['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    page.locator("#solver").scroll_into_view_if_needed()
    svg = page.locator("#chart-solver .main-svg").first.bounding_box()
    title = page.locator("#chart-solver .gtitle")
    lines = title.locator("tspan.line")
    assert lines.count() >= 3, title.inner_html()
    first_panel = page.locator("#chart-solver .annotation", has_text="whole step time")
    panel_top = first_panel.bounding_box()["y"]
    width = page.viewport["width"]
    for box in [title.bounding_box()] + [lines.nth(i).bounding_box()
                                          for i in range(lines.count())]:
        assert box is not None
        assert svg["x"] <= box["x"] and box["x"] + box["width"] <= svg["x"] + svg["width"], (
            box, svg)
        assert svg["y"] <= box["y"] and box["y"] + box["height"] <= panel_top, (box, svg)
        assert 0 <= box["x"] and box["x"] + box["width"] <= width, (box, width)
    screenshot(page, f"screens-solver-title-{_size(page.viewport)}", full_page=False)


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_forecast_chart_spans_the_run_when_the_value_of_information_was_not_measured(
        sized_page: Any, runs: dict[str, Any]) -> None:
    """The "not measured" note sits in its own panel; placed on a panel without traces it
    fell back to the time axis at x = 0.5 ms, stretching it back to 1959."""
    page = sized_page
    run = runs["miqp"]
    assert not run["control"]["value_of_information"]
    page.goto(f"/runs/{run['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    ranges = page.evaluate("""() => ['chart-tracking', 'chart-forecast'].map(
        id => document.getElementById(id)._fullLayout.xaxis.range)""")
    assert ranges[1] == ranges[0], ranges  # the forecast's time axis is the run's
    note = page.locator("#chart-forecast .annotation", has_text="not measured")
    expect(note).to_be_visible()
    box, panel = note.bounding_box(), page.locator("#chart-forecast").bounding_box()
    # in the bottom row (on a phone it is wider than its panel, so only there)
    if page.viewport_size["width"] >= 1000:
        assert box["x"] > panel["x"] + panel["width"] / 2, (box, panel)
    assert box["y"] + box["height"] / 2 > panel["y"] + panel["height"] / 2, (box, panel)
    page.locator("#forecast").scroll_into_view_if_needed()
    screenshot(page, f"screens-forecast-panel-{_size(page.viewport)}", full_page=False)


def _overlap(a: dict[str, float], b: dict[str, float]) -> bool:
    return (a["x"] < b["x"] + b["width"] and b["x"] < a["x"] + a["width"]
            and a["y"] < b["y"] + b["height"] and b["y"] < a["y"] + a["height"])


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_forecast_panel_titles_do_not_overlap(sized_page: Any, runs: dict[str, Any]) -> None:
    """The forecast figure is built once for every screen: on a phone its panel titles ran
    into each other and into the time axis's title. Each panel title's box meets no
    other, nor the time axis's title and ticks, and lies on screen, as the figure's
    title does."""
    page = sized_page
    page.goto(f"/runs/{runs['miqp']['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    page.locator("#forecast").scroll_into_view_if_needed()
    chart = page.locator("#chart-forecast")
    titles = [chart.locator(".annotation", has_text=text).bounding_box()
              for text in ("PV: actual and forecast", "PV forecast error", "value of")]
    axis = [chart.locator(".g-xtitle").bounding_box(),
            *[t.bounding_box() for t in chart.locator(".xaxislayer-above").first
              .locator(".xtick").all()]]
    svg = chart.locator(".main-svg").first.bounding_box()
    width = page.viewport["width"]
    for i, box in enumerate(titles):
        assert box is not None
        assert 0 <= box["x"] and box["x"] + box["width"] <= min(width, svg["x"] + svg["width"])
        for other in titles[i + 1:] + axis:
            assert other is not None and not _overlap(box, other), (i, box, other)
    note = chart.locator(".annotation", has_text="not measured").bounding_box()
    bars = chart.locator(".nsewdrag[data-subplot='x2y2']").bounding_box()
    assert note["x"] >= bars["x"] + bars["width"], (note, bars)  # beside the bars, not on
    heading = chart.locator(".gtitle").bounding_box()
    assert svg["y"] <= heading["y"] and heading["x"] + heading["width"] <= width, heading
    assert all(not _overlap(heading, box) for box in titles)
    screenshot(page, f"screens-forecast-titles-{_size(page.viewport)}", full_page=False)


def test_the_comfort_card_parts_add_up_to_the_total(page: Any, runs: dict[str, Any]) -> None:
    for name in ("miqp", "greedy"):
        run = runs[name]
        m = run["metrics"]
        page.goto(f"/runs/{run['id']}")
        card = page.locator("#kpi-comfort")
        expect(card).to_be_visible()
        total = float(card.locator(".kpi-value").inner_text().split()[0])
        causes = _kpi_numbers(page, "#kpi-comfort [data-part=cause]")
        avoidable = _kpi_numbers(page, "#kpi-comfort [data-part=avoidable]")
        assert len(causes) == len(avoidable) == 2
        assert sum(causes) == pytest.approx(total, abs=2e-3)
        assert sum(avoidable) == pytest.approx(total, abs=2e-3)
        assert causes == pytest.approx([m["above_band_after_off_degh"],
                                        m["below_band_after_on_degh"]], abs=1e-3)
        expect(card).to_contain_text("Not caused by control, not counted")


def test_the_remaining_time_comes_from_the_measured_step_times(page: Any) -> None:
    page.goto("/runs")
    got = page.evaluate("""async () => {
        const m = await import("/js/progress.js");
        // 20 slow steps (1 s each) then 12 fast ones (0.1 s each), seen one poll per step
        const samples = [{step: 0, t: 0}];
        let t = 0;
        for (let k = 1; k <= 20; k++) { t += 1000; samples.push({step: k, t}); }
        for (let k = 21; k <= 32; k++) { t += 100; samples.push({step: k, t}); }
        const few = m.remainingFrom(samples.slice(0, 4), 100);
        const none = m.remainingFrom(samples.slice(0, 1), 100);
        const jumps = m.remainingFrom([{step: 0, t: 0}, {step: 40, t: 2000},
                                       {step: 50, t: 12000}], 10);
        return {all: m.remainingFrom(samples, 100), few, none, jumps,
                recent: m.RECENT_STEPS, rough: m.ROUGH_BELOW_STEPS};
    }""")
    assert got["recent"] == 30 and got["rough"] == 10
    # the last 30 steps (2 to 32) took 18 x 1 s + 12 x 0.1 s = 19.2 s: 0.64 s per step
    assert got["all"] == {"seconds": pytest.approx(64.0), "measured": 32, "rough": False}
    assert got["few"] == {"seconds": pytest.approx(100.0), "measured": 3, "rough": True}
    assert got["none"] == {"seconds": None, "measured": 0, "rough": True}
    # fewer than 30 steps since the sample before: the window reaches back to the first
    # sample, 50 steps in 12 s
    assert got["jumps"]["seconds"] == pytest.approx(2.4)
    assert got["jumps"]["measured"] == 50


def test_the_remaining_time_does_not_swing_with_uneven_steps(page: Any) -> None:
    """A 150-step run whose steps take 0.4 s, every seventh 3 s (a MIQP step that hits its
    limit), polled once a second as the run page does: once 10 steps are timed, the shown
    remaining time never jumps up by more than 20 % from one poll to the next nor halves,
    and it ends near 0; the unsmoothed per-poll figure of the last interval alone swings."""
    page.goto("/runs")
    got = page.evaluate("""async () => {
        const m = await import("/js/progress.js");
        const K = 150, done = [];
        let t = 0;
        for (let k = 1; k <= K; k++) { t += (k % 7 === 0 ? 3.0 : 0.4) * 1000; done.push(t); }
        const samples = [{step: 0, t: 0}], shown = [], lastOnly = [];
        let prev = null, prevAt = null;
        for (let now = 1000; now < t; now += 1000) {
            const step = done.filter((d) => d <= now).length;
            if (step === samples[samples.length - 1].step) continue;
            samples.push({step, t: now});
            const est = m.remainingFrom(samples, K - step);
            const dt = prevAt === null ? 0 : (now - prevAt) / 1000;
            const s = m.smoothRemaining(prev, est.seconds, dt);
            prev = s; prevAt = now;
            if (!est.rough) shown.push(s);
            const a = samples[samples.length - 2], b = samples[samples.length - 1];
            lastOnly.push((b.t - a.t) / 1000 / (b.step - a.step) * (K - step));
        }
        return {shown, lastOnly, total: t / 1000};
    }""")
    shown = got["shown"]
    assert len(shown) > 20
    for before, after in zip(shown, shown[1:], strict=False):
        assert after <= before * 1.2 + 0.5, (before, after, shown)
        assert after >= before * 0.5 - 1.0, (before, after, shown)
    assert shown[-1] < 0.1 * got["total"]
    last_only = got["lastOnly"][10:]
    assert max(b / a for a, b in zip(last_only, last_only[1:], strict=False) if a > 0) > 2


def test_durations_round_before_they_split_into_minutes_and_seconds(page: Any) -> None:
    """Seen on the demo while it ran: "about 2 min 60 s left" (179.6 s rounded its seconds
    after taking the minutes); every carry goes into the next unit."""
    page.goto("/runs")
    got = page.evaluate("""async () => {
        const m = await import("/js/util.js");
        return [9.94, 9.96, 42.4, 59.6, 61, 179.6, 3599.6, 3629, 3659.9, 7199.9]
            .map((s) => m.fmtDuration(s));
    }""")
    assert got == ["9.9 s", "10 s", "42 s", "1 min 00 s", "1 min 01 s", "3 min 00 s",
                   "1 h 00 min", "1 h 00 min", "1 h 01 min", "2 h 00 min"]


def test_the_remaining_time_is_timed_on_a_steady_clock(page: Any) -> None:
    """The wall clock the page knows (the server's, from Date headers to the second)
    jumps by up to a second between polls; the step times must not: 0.1 s per step, seen
    every 0.7 s with the wall clock jittering by +-450 ms, still gives 0.1 s per step."""
    page.goto("/runs")
    got = page.evaluate("""async () => {
        const m = await import("/js/progress.js");
        let fake = 1e6;
        const realNow = Date.now, realPerf = performance.now;
        Date.now = () => fake + (Math.round(fake / 700) % 2 ? 450 : -450);
        performance.now = () => fake;
        const out = [];
        try {
            for (let poll = 0; poll <= 20; poll++) {
                const run = {id: 987654, status: "running", started_at: null,
                             progress: {step: 7 * poll, steps: 1000}};
                out.push(m.timing({...run, started_at: new Date(1e6).toISOString()}).remaining);
                fake += 700;
            }
        } finally { Date.now = realNow; performance.now = realPerf; }
        return out;
    }""")
    # after the first poll every estimate is 0.1 s per step times the steps left
    for poll, remaining in enumerate(got[1:], start=1):
        assert remaining == pytest.approx(0.1 * (1000 - 7 * poll), rel=1e-6), (poll, got)


def test_a_cancelled_runs_page_says_what_was_computed_and_that_nothing_is_published(
        page: Any, server: Server, long_inputs: dict[str, Any]) -> None:
    c = server.client
    run_id = c.post("/api/runs", json={
        "fleet_id": long_inputs["fleet"]["id"], "profile_id": long_inputs["profile"]["id"],
        "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
        "control": {"controller": "miqp"}}).json()["id"]
    page.goto(f"/runs/{run_id}")
    expect(page.locator("#run-progress .steps")).to_contain_text(
        re.compile(r"step ([2-9]|\d\d+) of 432"), timeout=60_000)
    expect(page.locator("#run-progress .times")).to_contain_text("left")
    assert c.post(f"/api/runs/{run_id}/cancel").status_code in (200, 202)
    expect(page.locator(".run-header .badge")).to_have_text("cancelled", timeout=30_000)
    run = c.get(f"/api/runs/{run_id}").json()
    done = run["progress"]["step"]
    assert 0 < done < 432
    note = page.locator("#ledger-cancelled")
    expect(note).to_contain_text(f"cancelled at step {done} of 432 steps")
    expect(note).to_contain_text(f"the controller computed {done} step")
    expect(note).to_contain_text("nothing is published from a cancelled run")
    expect(page.locator("#privacy-ledger caption")).to_contain_text("nothing released")
    expect(page.locator("#cancelled-note")).to_contain_text(f"{done} step")
    # what it shows it kept: the tracking seen while it ran, said so, no promise of more
    expect(page.locator("#cancelled-note")).to_contain_text(
        "no results, figures or downloads are kept (only the tracking seen while it ran")
    expect(page.locator("#live-rmse")).to_contain_text(
        re.compile(r"^Tracking until the run was cancelled: \d+ of 432 steps"))
    expect(page.locator("#live-rmse")).to_contain_text("the run has no final figures")
    expect(page.locator("#chart-live .gtitle")).to_have_text(
        f"Tracking until it was cancelled at step {done} of 432")
    expect(page.locator("#chart-live")).to_have_attribute(
        "aria-label", re.compile(rf"^Tracking until it was cancelled at step {done} of 432: "))
    text = page.locator("main").inner_text()
    assert "nothing stored" not in text and "final figures come" not in text
    screenshot(page, "screens-run-cancelled-ledger-1280x800")


def test_a_run_cancelled_while_queued_says_nothing_was_computed(
        page: Any, server: Server, long_inputs: dict[str, Any]) -> None:
    """Seen on the demo: a run cancelled while queued said "Cancelled at step 0 of 432: 0
    steps computed; ... (only the tracking seen while it ran, below)", with nothing below."""
    c = server.client
    body = {"fleet_id": long_inputs["fleet"]["id"], "profile_id": long_inputs["profile"]["id"],
            "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
            "control": {"controller": "miqp"}}
    busy = c.post("/api/runs", json=body).json()["id"]  # keeps the one worker busy
    queued = c.post("/api/runs", json=body).json()["id"]
    try:
        assert c.post(f"/api/runs/{queued}/cancel").status_code == 200  # queued: at once
        page.goto(f"/runs/{queued}")
        expect(page.locator(".run-header .badge")).to_have_text("cancelled")
        expect(page.locator("#cancelled-note")).to_have_text(
            "Cancelled before its first step: nothing was computed, kept or published.")
        expect(page.locator("#ledger-cancelled")).to_contain_text(
            "cancelled before its first step: nothing was computed and nothing was released")
        text = page.locator("main").inner_text()
        assert "0 steps computed" not in text and "while it ran" not in text
        screenshot(page, "screens-run-cancelled-queued-1280x800")
    finally:
        c.post(f"/api/runs/{busy}/cancel")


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
    screenshot(page, f"screens-new-run-epsilon-warning-{_size(page.viewport)}", full_page=False)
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
