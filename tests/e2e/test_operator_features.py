"""What operators of peer tools expect, in real Chromium against a
real ``dpflex serve``, at 1280x800 and 390x844 without sideways scrolling: run again
with a prefilled form; the runs list filtered, sorted, paged and picked for compare; the
fleet's buildings table and a run's band excursions with one building's trace; the
tracking chart drawn live while a run runs. Screenshots go to each test's tmp dir."""

from __future__ import annotations

import csv
import io
import re
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import expect

from dashboard_support import Server
from service_support import fleet_csv, profile_csv

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}
VIEWPORTS = [pytest.param(DESKTOP, id="1280x800"), pytest.param(PHONE, id="390x844")]


def _wait_finished(client: httpx.Client, run_id: int) -> dict[str, Any]:
    for _ in range(1200):
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("queued", "running"):
            return dict(run)
        time.sleep(0.1)
    raise AssertionError(f"run {run_id} did not finish: {run}")


def _size(page: Any) -> str:
    return f"{page.viewport['width']}x{page.viewport['height']}"


def _shot(page: Any, tmp_path: Path, name: str) -> Path:
    path = tmp_path / f"{name}-{_size(page)}.png"
    page.screenshot(path=str(path), full_page=True)
    assert path.stat().st_size > 0
    return path


def _no_sideways_scroll(page: Any) -> None:
    width = page.viewport["width"]
    scroll_width = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll_width <= width, f"{page.url} scrolls sideways: {scroll_width} px > {width} px"


def _hot_fleet_csv(n: int) -> str:
    """``fleet_csv(n)`` with every other building starting 2 °C above its band."""
    rows = list(csv.DictReader(io.StringIO(fleet_csv(n))))
    for row in rows[1::2]:
        row["temp_initial_c"] = repr(float(row["temp_max_c"]) + 2.0)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


@pytest.fixture(scope="module")
def made(server: Server) -> dict[str, Any]:
    """Two fleets (the second of 60 buildings, half of them starting too hot), one
    8-step profile and five finished runs of both controllers and several forecasters."""
    c = server.client
    small = c.post(
        "/api/fleets",
        data={"name": "four homes"},
        files={"file": ("four.csv", fleet_csv(4), "text/csv")},
    ).json()
    big = c.post(
        "/api/fleets",
        data={"name": "sixty homes"},
        files={"file": ("sixty.csv", _hot_fleet_csv(60), "text/csv")},
    ).json()
    profile = c.post(
        "/api/profiles",
        data={"name": "July day"},
        files={"file": ("day.csv", profile_csv(4), "text/csv")},
    ).json()
    specs = [
        (small, "greedy", "perfect", 0.5, None),
        (small, "miqp", "persistence", 1.0, 11),
        (big, "greedy", "persistence", 0.2, None),
        (big, "miqp", "clearsky-persistence", 0.7, None),
        (small, "greedy", "day-persistence", 2.0, None),
    ]
    ids = []
    for fleet, controller, forecast, epsilon, seed in specs:
        privacy: dict[str, Any] = {
            "mechanism": "laplace",
            "epsilon": epsilon,
            "sensitivity_kw": 3.0,
        }
        if seed is not None:
            privacy["seed"] = seed
        r = c.post(
            "/api/runs",
            json={
                "fleet_id": fleet["id"],
                "profile_id": profile["id"],
                "steps": 8,
                "privacy": privacy,
                "control": {
                    "controller": controller,
                    "forecast": forecast,
                    "horizon_steps": 3,
                    "robust_margin": controller == "greedy",
                },
            },
        )
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    runs = [_wait_finished(c, i) for i in ids]
    assert all(r["status"] == "succeeded" for r in runs), runs
    return {"small": small, "big": big, "profile": profile, "runs": runs}


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_run_again_opens_the_form_filled_with_the_runs_settings(
    sized_page: Any, server: Server, made: dict[str, Any], tmp_path: Path
) -> None:
    page = sized_page
    seeded = made["runs"][1]  # miqp, persistence, epsilon 1.0, seed 11, horizon 3
    page.goto(f"/runs/{seeded['id']}")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    page.locator("#run-again").click()
    page.wait_for_url(f"**/new-run?from={seeded['id']}")
    expect(page.locator("#clone-note")).to_contain_text(f"Settings of run #{seeded['id']}")
    expect(page.locator("#run-fleet")).to_have_value(str(made["small"]["id"]))
    expect(page.locator("#run-profile")).to_have_value(str(made["profile"]["id"]))
    expect(page.locator("#run-steps")).to_have_value("8")
    expect(page.locator("#run-epsilon")).to_have_value("1")
    expect(page.locator("#run-sensitivity")).to_have_value("3")
    expect(page.locator("#run-seeded")).to_be_checked()
    expect(page.locator("#run-seed")).to_have_value("11")
    expect(page.locator("#run-controller")).to_have_value("miqp")
    expect(page.locator("#run-forecast")).to_have_value("persistence")
    expect(page.locator("#run-horizon")).to_have_value("3")
    expect(page.locator("#clone-note")).to_contain_text(
        "planning band tightened by the learned forecast error: off")  # words, not field names
    expect(page.locator("#clone-note")).not_to_contain_text("robust_margin")
    _no_sideways_scroll(page)
    _shot(page, tmp_path, "run-again-form")
    page.locator("#run-epsilon").fill("0.9")
    page.locator("#launch").click()
    page.wait_for_url(re.compile(r".*/runs/\d+$"))
    new_id = int(page.url.rsplit("/", 1)[1])
    assert new_id != seeded["id"]
    new = _wait_finished(server.client, new_id)
    assert new["privacy"]["epsilon"] == 0.9 and new["privacy"]["seed"] == 11
    assert new["fleet_id"] == seeded["fleet_id"] and new["progress"]["steps"] == 8
    changed = {k for k in seeded["control"] if new["control"][k] != seeded["control"][k]}
    assert changed == set(), changed  # every control setting carried over, robust_margin too
    # an unseeded run is cloned unseeded: its noise is drawn afresh
    page.goto(f"/new-run?from={made['runs'][2]['id']}")
    expect(page.locator("#clone-note")).to_be_visible()
    expect(page.locator("#run-seeded")).not_to_be_checked()
    expect(page.locator("#run-seed")).to_be_disabled()
    expect(page.locator("#run-fleet")).to_have_value(str(made["big"]["id"]))
    expect(page.locator("#run-controller")).to_have_value("greedy")


def _row_ids(page: Any) -> list[int]:
    return [
        int(x)
        for x in page.eval_on_selector_all(
            "#runs-table tbody tr", "rows => rows.map(r => r.dataset.run)"
        )
    ]


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_runs_list_filters_sorts_pages_and_picks_runs_to_compare(
    sized_page: Any, server: Server, made: dict[str, Any], tmp_path: Path
) -> None:
    page = sized_page
    runs = made["runs"]
    page.goto("/runs?limit=2")
    expect(page.locator("#runs-count")).to_contain_text(re.compile(r"runs 1–2 of \d+"))
    total = int(server.client.get("/api/runs").headers["x-total-count"])
    expect(page.locator("#runs-count")).to_have_text(f"runs 1–2 of {total}")
    page.locator("#runs-pager .pager-next").click()
    expect(page.locator("#runs-count")).to_have_text(f"runs 3–4 of {total}")
    assert "offset=2" in page.url
    # every run on the server (other tests, e.g. "Run again", add runs): the filters are
    # checked against the unfiltered list
    runs = server.client.get("/api/runs", params={"limit": 1000}).json()
    assert {r["id"] for r in made["runs"]} <= {r["id"] for r in runs}
    page.goto("/runs")
    page.locator("#filter-controller").select_option("greedy")
    page.locator("#filter-fleet").select_option(str(made["small"]["id"]))
    want = [
        r["id"]
        for r in server.client.get(
            "/api/runs", params={"controller": "greedy", "fleet_id": made["small"]["id"]}
        ).json()
    ]
    assert set(want) == {
        r["id"]
        for r in runs
        if r["control"]["controller"] == "greedy" and r["fleet_id"] == made["small"]["id"]
    }
    expect(page.locator("#runs-count")).to_have_text(f"runs 1–{len(want)} of {len(want)}")
    assert _row_ids(page) == want
    assert "controller=greedy" in page.url
    page.locator("#filter-controller").select_option("")
    page.locator("#filter-fleet").select_option("")
    page.locator("#filter-forecaster").select_option("persistence")
    persistence = server.client.get("/api/runs", params={"forecaster": "persistence"}).json()
    assert len(persistence) >= 2
    expect(page.locator("#runs-table")).to_have_attribute(
        "data-shown", re.compile(r"forecaster=persistence")
    )
    assert _row_ids(page) == [r["id"] for r in persistence]
    page.locator("#filter-forecaster").select_option("")
    page.locator("#sort-by").select_option("rmse")
    page.locator("#sort-order").select_option("asc")
    expect(page.locator("#runs-table tbody tr").first.locator("td.rmse")).not_to_have_text("–")
    expect(page.locator("#runs-table")).to_have_attribute(
        "data-shown", re.compile(r"sort=rmse&order=asc")
    )
    shown = page.locator("#runs-table tbody td.rmse").all_inner_texts()
    values = [float(t.replace(",", "")) for t in shown if t != "–"]
    assert values == sorted(values) and len(values) >= len(made["runs"])
    durations = page.locator("#runs-table tbody td.duration").all_inner_texts()
    assert all(re.fullmatch(r"[\d.]+ s|\d+ min \d\d s", d) for d in durations[: len(values)])
    expect(page.locator("#runs-table thead")).to_contain_text("RMSE [kW]")
    _no_sideways_scroll(page)
    _shot(page, tmp_path, "runs-list-sorted")
    picks = [made["runs"][0]["id"], made["runs"][3]["id"]]
    for run_id in picks:
        page.locator(f"tr[data-run='{run_id}'] input.pick").check()
    expect(page.locator("#compare-picked")).to_have_text("Compare selected (2)")
    page.locator("#compare-picked").click()
    page.wait_for_url(re.compile(r".*/compare\?runs="))
    assert sorted(int(x) for x in page.url.split("runs=")[1].split(",")) == sorted(picks)
    expect(page.locator("#chart-compare")).to_have_attribute("data-traces", re.compile(r"\d+"))
    _no_sideways_scroll(page)
    _shot(page, tmp_path, "runs-compare-picked")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_fleet_page_pages_its_buildings_and_a_run_shows_who_left_the_band(
    sized_page: Any, server: Server, made: dict[str, Any], tmp_path: Path
) -> None:
    page = sized_page
    big = made["big"]
    page.goto("/fleets")
    page.locator(f"#fleet-list tr[data-id='{big['id']}'] a", has_text="Buildings").click()
    page.wait_for_url(f"**/fleets/{big['id']}")
    expect(page.locator("#buildings-pager .pager-text")).to_have_text("1–50 of 60")
    expect(page.locator("table.buildings tbody tr")).to_have_count(50)
    expect(page.locator("table.buildings thead")).to_contain_text("R [°C/kW]")
    expect(page.locator("table.buildings thead")).to_contain_text("HVAC power [kW]")
    expect(page.locator("table.buildings thead")).to_contain_text("band min [°C]")
    # compressor protection columns: not given in this fleet, the organisation's default
    expect(page.locator("table.buildings thead")).to_contain_text("min on [min]")
    expect(page.locator("table.buildings thead")).to_contain_text("initially on [0/1]")
    expect(page.locator("table.buildings tbody tr").first.locator("td").last).to_have_text("–")
    _no_sideways_scroll(page)
    _shot(page, tmp_path, "fleet-buildings")
    page.locator("#buildings-pager .pager-next").click()
    expect(page.locator("#buildings-pager .pager-text")).to_have_text("51–60 of 60")
    expect(page.locator("table.buildings tbody tr")).to_have_count(10)
    expect(page.locator("table.buildings tbody tr").first).to_have_attribute(
        "data-building", "b0051"
    )

    run = made["runs"][3]  # 60 buildings: more than the temperature chart draws one by one
    api = server.client.get(f"/api/runs/{run['id']}/violations?limit=20").json()
    assert api["buildings_outside"] >= 30  # half started 2 °C too hot
    page.goto(f"/runs/{run['id']}#buildings")
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    expect(page.locator("#violations-summary")).to_contain_text(
        f"{api['buildings_outside']} buildings of 60 left the band"
    )
    expect(page.locator("table.violations tbody tr")).to_have_count(20)
    first = api["rows"][0]
    row = page.locator(f"table.violations tr[data-building='{first['building_id']}']")
    expect(row).to_contain_text(f"{first['violation_degh']:.3f}".rstrip("0").rstrip("."))
    expect(page.locator("#violations-pager .pager-text")).to_have_text(
        f"1–20 of {api['buildings_outside']}"
    )
    row.locator("button").click()
    trace = page.locator("#chart-building")
    expect(trace).to_have_attribute("data-drawn", first["building_id"])
    expect(trace).to_have_attribute("data-traces", "4")
    _no_sideways_scroll(page)
    trace.scroll_into_view_if_needed()
    # its title is whole on screen (in one line it ran off a phone)
    svg = trace.locator(".main-svg").first.bounding_box()
    title = trace.locator(".gtitle")
    expect(title).to_contain_text(f"Building {first['building_id']}")
    lines = title.locator("tspan.line")
    for box in [title.bounding_box()] + [lines.nth(i).bounding_box()
                                          for i in range(lines.count())]:
        assert box is not None
        assert svg["x"] <= box["x"] and box["x"] + box["width"] <= svg["x"] + svg["width"], (
            box, svg)
        assert svg["y"] <= box["y"], (box, svg)
    _shot(page, tmp_path, "run-buildings-trace")


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_the_tracking_chart_grows_while_the_run_runs(
    sized_page: Any, server: Server, long_inputs: dict[str, Any], tmp_path: Path
) -> None:
    page = sized_page
    c = server.client
    run_id = c.post(
        "/api/runs",
        json={
            "fleet_id": long_inputs["fleet"]["id"],
            "profile_id": long_inputs["profile"]["id"],
            "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
            "control": {"controller": "miqp"},
        },
    ).json()["id"]
    try:
        page.goto(f"/runs/{run_id}")
        box = page.locator("#live-tracking")
        expect(box).to_have_attribute("data-steps", re.compile(r"^\d+$"), timeout=60_000)
        expect(page.locator("#chart-live")).to_have_attribute("data-traces", "3")
        first = int(box.get_attribute("data-steps") or 0)
        # redrawn with the progress: more steps drawn, without reloading the page
        page.wait_for_function(
            "(n) => Number(document.getElementById('live-tracking').dataset.steps) > n",
            arg=first,
            timeout=60_000,
        )
        drawn = page.evaluate("() => document.getElementById('chart-live').data[2].x.length")
        assert drawn > first
        expect(page.locator("#live-rmse")).to_contain_text(re.compile(r"RMSE [\d.]+ kW"))
        live = c.get(f"/api/runs/{run_id}/live").json()
        assert live["status"] == "running" and live["steps_done"] >= drawn
        _no_sideways_scroll(page)
        _shot(page, tmp_path, "run-live-tracking")
    finally:
        c.post(f"/api/runs/{run_id}/cancel")
    expect(page.locator(".run-header .badge")).to_have_text("cancelled", timeout=30_000)
    expect(page.locator("#chart-live")).to_have_attribute("data-traces", "3")
