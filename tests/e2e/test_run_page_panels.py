"""The run page's panels, in real Chromium against a real ``dpflex serve``: the solver
panel naming both limits, the absolute gap and what SCIP did; the forecast panels;
comfort parts that add up; the remaining time from measured step times; a cancelled
run's ledger. Screenshots: test-artifacts/e2e/screens-*.png."""

from __future__ import annotations

import re
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import (
    VIEWPORTS,
    Server,
    screenshot,
    size_name,
)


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
    screenshot(page, f"screens-solver-panel-{size_name(page.viewport)}", full_page=False)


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
    screenshot(page, f"screens-solver-title-{size_name(page.viewport)}", full_page=False)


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
    screenshot(page, f"screens-forecast-panel-{size_name(page.viewport)}", full_page=False)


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
    screenshot(page, f"screens-forecast-titles-{size_name(page.viewport)}", full_page=False)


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
