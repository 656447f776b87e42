"""The operator dashboard in real Chromium against a real ``dpflex serve``: uploads by
file picker and drag-and-drop, a bad CSV's error at its row and column, a run from the
form watched to 100 %, its charts drawn with real traces, a second run cancelled, a
CSV downloaded, two runs compared. Screenshots: test-artifacts/e2e/*.png."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server, screenshot
from dpflex.core.forecast import FORECASTERS
from dpflex.io.run_export import TIMESERIES_COLUMNS
from service_support import fleet_csv, profile_csv, run_body

N_BUILDINGS = 6
STEPS = 24  # measured_profile(days=1, t_step_min=60)


def _bad_fleet_csv() -> str:
    lines = fleet_csv(N_BUILDINGS).splitlines()
    header = lines[0].split(",")
    col = header.index("hvac_power_kw")
    cells = lines[2].split(",")  # data row 2
    cells[col] = "-5.6"
    lines[2] = ",".join(cells)
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def inputs(server: Server) -> dict[str, Any]:
    """A fleet and a 24-step profile stored through the API (for the run tests)."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "six homes"},
                   files={"file": ("fleet.csv", fleet_csv(N_BUILDINGS), "text/csv")})
    profile = c.post("/api/profiles", data={"name": "one July day"},
                     files={"file": ("day.csv", profile_csv(N_BUILDINGS), "text/csv")})
    assert fleet.status_code == profile.status_code == 201
    return {"fleet": fleet.json(), "profile": profile.json()}


def test_a_bad_fleet_csv_shows_the_servers_error_at_its_row_and_column(
        page: Any, tmp_path: Path) -> None:
    bad = tmp_path / "bad_fleet.csv"
    bad.write_text(_bad_fleet_csv())
    page.goto("/fleets")
    page.set_input_files("#fleet-file", str(bad))
    expect(page.locator(".preview-table")).to_be_visible()
    expect(page.locator(".upload-status")).to_contain_text(f"{N_BUILDINGS} data rows")
    page.get_by_role("button", name="Upload fleet").click()
    error = page.locator(".error-box")
    expect(error).to_be_visible()
    expect(error).to_contain_text("did not accept")
    expect(error).to_contain_text("row 2")
    expect(error).to_contain_text('column "hvac_power_kw"')
    cell = page.locator(".preview-table td.bad")
    expect(cell).to_have_count(1)
    expect(cell).to_have_text("-5.6")
    expect(page.locator(".preview-table th.bad")).to_have_text("hvac_power_kw")
    screenshot(page, "fleets-bad-csv-error")
    expect(page.locator("#fleet-list")).not_to_contain_text("bad_fleet")


def test_a_fleet_without_a_column_names_it_once(page: Any, tmp_path: Path) -> None:
    lines = fleet_csv(3).splitlines()
    header = lines[0].split(",")
    drop = header.index("cop")
    bad = tmp_path / "no_cop.csv"
    bad.write_text("\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != drop)
                             for line in lines) + "\n")
    page.goto("/fleets")
    page.set_input_files("#fleet-file", str(bad))
    page.get_by_role("button", name="Upload fleet").click()
    error = page.locator(".error-box")
    expect(error).to_contain_text("the header row: missing column: 'cop'")
    assert 'column "cop"' not in error.inner_text()  # was: column "cop": missing column: 'cop'


def test_a_fleet_uploaded_by_file_picker_is_listed_and_can_be_deleted(
        page: Any, tmp_path: Path) -> None:
    good = tmp_path / "picker_fleet.csv"
    good.write_text(fleet_csv(N_BUILDINGS))
    page.goto("/fleets")
    page.set_input_files("#fleet-file", str(good))
    page.fill("#fleet-name", "picked fleet")
    page.get_by_role("button", name="Upload fleet").click()
    expect(page.locator(".upload-status")).to_contain_text('Uploaded "picked fleet"')
    row = page.locator("#fleet-list tr", has_text="picked fleet")
    expect(row).to_contain_text(str(N_BUILDINGS))
    expect(page.get_by_role("link", name="Download a fleet CSV template")).to_have_attribute(
        "href", "/api/templates/fleet.csv")
    screenshot(page, "fleets")
    delete = row.get_by_role("button", name=re.compile("Delete fleet"))
    delete.click()
    expect(delete).to_have_text("Confirm delete")
    delete.click()
    expect(page.locator("#fleet-list")).not_to_contain_text("picked fleet")


def test_a_profile_dropped_on_the_page_is_uploaded_and_charted(page: Any) -> None:
    page.goto("/profiles")
    transfer = page.evaluate_handle(
        """(text) => { const dt = new DataTransfer();
            dt.items.add(new File([text], "dropped_day.csv", {type: "text/csv"}));
            return dt; }""", profile_csv(N_BUILDINGS))
    page.dispatch_event(".dropzone", "drop", {"dataTransfer": transfer})
    expect(page.locator(".preview-table caption")).to_contain_text(f"{STEPS} data rows")
    page.get_by_role("button", name="Upload profile").click()
    expect(page.locator(".upload-status")).to_contain_text('Uploaded "dropped_day"')
    expect(page.locator("#profile-list")).to_contain_text("dropped_day")
    chart = page.locator("#profile-chart")
    expect(chart).to_have_attribute("data-traces", "3")
    names = page.evaluate("() => document.getElementById('profile-chart').data.map(t => t.name)")
    assert names == ["PV", "outdoor temperature", "irradiance (GHI)"]
    expect(chart.locator(".ytitle").first).to_have_text("PV [kW]")
    screenshot(page, "profiles")


def _chart(page: Any, chart_id: str) -> list[dict[str, Any]]:
    return page.evaluate(
        """(id) => document.getElementById(id).data.map(
            t => ({name: t.name, n: (t.y || []).length,
                   finite: (t.y || []).filter(v => v !== null && isFinite(v)).length}))""",
        chart_id)


def test_a_run_from_the_form_reaches_100_percent_and_draws_its_charts(
        page: Any, server: Server, inputs: dict[str, Any]) -> None:
    fleet, profile = inputs["fleet"], inputs["profile"]
    page.goto(f"/new-run?fleet={fleet['id']}&profile={profile['id']}")
    page.fill("#run-epsilon", "0.5")
    page.fill("#run-sensitivity", "3")
    expect(page.locator("#scale-b")).to_have_text("6 kW")  # b = 3 kW / 0.5
    expect(page.locator("#ledger-day")).to_have_text("12")  # 24 steps x 0.5
    expect(page.locator("#ledger-run-pure")).to_have_text("12")
    expect(page.locator("#ledger-run-approx")).not_to_have_text("…")
    approx = float(page.locator("#ledger-run-approx").inner_text())
    assert 0 < approx <= 12
    page.check("#run-seeded")
    page.fill("#run-seed", "11")
    expect(page.locator("#privacy-live")).to_contain_text("NOT private")
    page.fill("#run-sweep", "1")
    page.select_option("#run-controller", "miqp")
    # the forecaster picker offers every forecaster and starts on the product default
    expect(page.locator("#run-forecast")).to_have_value("auto")
    options = page.evaluate(
        "() => [...document.querySelectorAll('#run-forecast option')].map(o => o.value)")
    assert sorted(options) == sorted(FORECASTERS)
    page.select_option("#run-forecast", "ml")
    page.check("#run-voi")
    screenshot(page, "new-run")
    page.get_by_role("button", name="Launch run").click()
    expect(page).to_have_url(re.compile(r"/runs$"))
    runs = server.client.get("/api/runs").json()
    ids = sorted(r["id"] for r in runs if r["fleet_id"] == fleet["id"])[-2:]
    for run_id in ids:
        bar = page.locator(f"tr[data-run='{run_id}'] [role=progressbar]")
        expect(bar).to_have_attribute("aria-valuenow", "100", timeout=45_000)
        expect(page.locator(f"tr[data-run='{run_id}']")).to_contain_text(
            f"step {STEPS} of {STEPS} · 100 %")
        expect(page.locator(f"tr[data-run='{run_id}']")).to_have_attribute(
            "data-status", "succeeded")
    screenshot(page, "runs-done")

    first = ids[0]
    page.get_by_role("link", name=f"#{first}").click()
    expect(page).to_have_url(re.compile(rf"/runs/{first}$"))
    expect(page.locator("main")).to_have_attribute("data-charts", "drawn")
    tracking = {t["name"]: t for t in _chart(page, "chart-tracking")}
    for name in ("flexibility envelope", "PV P_PV", "fleet power"):
        assert tracking[name]["finite"] == STEPS, tracking
    assert any(n.startswith("reference") for n in tracking)
    temps = _chart(page, "chart-temperatures")
    assert temps[1]["name"].startswith("comfort band")
    assert sum(1 for t in temps if t["finite"] == STEPS) >= N_BUILDINGS + 2
    noise = {t["name"] for t in _chart(page, "chart-noise")}
    assert "theoretical Laplace density (b = 6 kW)" in noise
    assert any(n.startswith("histogram of 24 draws") for n in noise)
    forecast = {t["name"]: t for t in _chart(page, "chart-forecast")}
    assert forecast["PV actual"]["finite"] == STEPS
    assert forecast["forecast, lead 0"]["finite"] == STEPS
    assert "tracking RMSE, all steps" in forecast  # the value of information was measured
    expect(page.locator("#forecast-note")).to_contain_text("ml")
    run_body = server.client.get(f"/api/runs/{first}").json()
    assert run_body["control"]["forecast"] == "ml"
    assert run_body["control"]["value_of_information"] is True
    solver = _chart(page, "chart-solver")
    assert solver[0]["finite"] == STEPS
    expect(page.locator("#kpi-rmse-all .kpi-value")).to_contain_text("kW")
    expect(page.locator("#privacy-ledger")).to_contain_text("whole run, pure")
    expect(page.locator("#privacy")).to_contain_text("NOT private")
    for title in ("power [kW]", "indoor temperature [°C]", "density [1/kW]", "step time [s]"):
        expect(page.locator("svg text", has_text=title).first).to_be_visible()
    screenshot(page, "run-page")
    screenshot(page, "run-page-1280x800", full_page=False)

    with page.expect_download() as download:
        page.get_by_role("link", name=f"run_{first}_timeseries.csv").click()
    text = Path(download.value.path()).read_text()
    lines = text.splitlines()
    assert lines[0] == ",".join(TIMESERIES_COLUMNS)
    assert len(lines) == STEPS + 1

    page.goto(f"/compare?runs={ids[0]},{ids[1]}")
    chart = page.locator("#chart-compare")
    expect(chart).to_have_attribute("data-traces", "3")
    rmse = page.evaluate("() => document.getElementById('chart-compare').data[0].x")
    assert rmse == [0.5, 1.0]
    expect(page.locator("#compare-table")).to_contain_text(f"run #{ids[1]}")
    expect(page.locator(".compare-status")).to_contain_text(
        f"judged on the {STEPS} steps all these runs share")
    expect(page.locator("#compare-table")).to_contain_text("RMSE, shared steps [kW]")
    screenshot(page, "compare")


def test_a_second_run_is_cancelled_from_the_runs_list_while_it_runs(
        page: Any, server: Server, long_inputs: dict[str, Any]) -> None:
    # 40 buildings over 432 steps with the MIQP take tens of seconds: time to cancel
    big, long = long_inputs["fleet"], long_inputs["profile"]
    page.goto(f"/new-run?fleet={big['id']}&profile={long['id']}")
    page.select_option("#run-controller", "miqp")
    page.get_by_role("button", name="Launch run").click()
    expect(page).to_have_url(re.compile(r"/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    expect(page.locator("#run-progress [role=progressbar]")).to_be_visible()
    page.goto("/runs")
    row = page.locator(f"tr[data-run='{run_id}']")
    expect(row).to_have_attribute("data-status", "running", timeout=30_000)
    expect(row.locator(".steps")).to_contain_text(re.compile(r"step ([2-9]|\d\d+) of 432"))
    expect(row).to_contain_text("left")  # estimated remaining time
    screenshot(page, "runs-live-progress")
    row.get_by_role("button", name=f"Cancel run {run_id}").click()
    # one click only arms it (like Delete and Revoke); it stays armed across the refreshes
    confirm = row.get_by_role("button", name=f"Confirm cancel (Cancel run {run_id})")
    expect(confirm).to_have_text("Confirm cancel")
    page.wait_for_timeout(1500)  # more than one refresh of the list (it polls every second)
    expect(confirm).to_be_visible()
    assert server.client.get(f"/api/runs/{run_id}").json()["cancel_requested"] is False
    confirm.click()
    expect(row).to_have_attribute("data-status", "cancelled", timeout=30_000)
    step = int(re.search(r"step (\d+) of 432", row.locator(".steps").inner_text()).group(1))
    assert 0 < step < 432
    screenshot(page, "runs-cancelled")
    assert server.client.get(f"/api/runs/{run_id}").json()["status"] == "cancelled"


@pytest.mark.parametrize("sized_page", [pytest.param({"width": 1280, "height": 800},
                                                     id="1280x800"),
                                        pytest.param({"width": 390, "height": 844},
                                                     id="390x844")], indirect=True)
def test_cancel_on_the_run_page_asks_once_more(sized_page: Any, server: Server,
                                               long_inputs: dict[str, Any]) -> None:
    page = sized_page
    run = server.client.post("/api/runs", json=run_body(
        long_inputs["fleet"]["id"], long_inputs["profile"]["id"],
        control={"controller": "miqp"})).json()
    page.goto(f"/runs/{run['id']}")
    button = page.locator("#cancel-run")
    button.click()
    expect(button).to_have_text("Confirm cancel")
    size = f"{page.viewport['width']}x{page.viewport['height']}"
    screenshot(page, f"run-cancel-confirm-{size}")
    assert server.client.get(f"/api/runs/{run['id']}").json()["cancel_requested"] is False
    button.click()
    expect(page.locator(".run-header h1 .badge")).to_have_text(re.compile("cancel"),
                                                             timeout=30_000)
    assert server.client.get(f"/api/runs/{run['id']}").json()["cancel_requested"] is True


@pytest.mark.parametrize("sized_page", [pytest.param({"width": 1280, "height": 800},
                                                     id="1280x800"),
                                        pytest.param({"width": 390, "height": 844},
                                                     id="390x844")], indirect=True)
def test_uploading_the_same_fleet_again_says_which_fleet_has_it(
        sized_page: Any, tmp_path: Path) -> None:
    page = sized_page
    size = f"{page.viewport['width']}x{page.viewport['height']}"
    same = tmp_path / f"same_{size}.csv"
    same.write_text(fleet_csv(7, seed=int(page.viewport["width"])))
    page.goto("/fleets")
    status = page.locator(".upload-status")
    for name in (f"first {size}", f"again {size}"):
        page.set_input_files("#fleet-file", str(same))
        page.fill("#fleet-name", name)
        page.get_by_role("button", name="Upload fleet").click()
        expect(status).to_contain_text(f'Uploaded "{name}"')
    expect(status).to_contain_text(f"('first {size}') has the same content")
    expect(status).not_to_have_attribute("data-duplicate-of", "")
    screenshot(page, f"fleet-duplicate-{size}")


def _tab_to(page: Any, selector: str, limit: int = 40) -> None:
    for _ in range(limit):
        page.keyboard.press("Tab")
        if page.evaluate("(sel) => document.activeElement?.matches(sel) ?? false", selector):
            return
    raise AssertionError(f"Tab never reached {selector}")


def test_the_pages_can_be_used_with_the_keyboard(page: Any, inputs: dict[str, Any]) -> None:
    page.goto("/runs")
    page.keyboard.press("Tab")
    expect(page.locator(".skip-link")).to_be_focused()
    _tab_to(page, "nav a[href='/fleets']")
    page.keyboard.press("Enter")
    expect(page).to_have_url(re.compile(r"/fleets$"))
    expect(page.locator("nav a[href='/fleets']")).to_have_attribute("aria-current", "page")
    _tab_to(page, "#fleet-file")
    _tab_to(page, "a[href='/api/templates/fleet.csv']")
    page.goto(f"/new-run?fleet={inputs['fleet']['id']}&profile={inputs['profile']['id']}")
    _tab_to(page, "#run-epsilon")
    page.keyboard.press("Control+A")
    page.keyboard.type("0.25")
    expect(page.locator("#scale-b")).to_have_text("12 kW")  # 3 kW / 0.25
    expect(page.locator("#ledger-day")).to_have_text("6")  # 24 steps x 0.25
    _tab_to(page, "#launch")
    page.select_option("#run-mechanism", "gaussian")  # sigma and zCDP figures from the server
    expect(page.locator("#run-delta")).to_be_enabled()
    expect(page.locator("#scale-b")).to_have_text(re.compile(r"^\d+(\.\d+)? kW$"))
    expect(page.locator("#ledger-run-pure")).to_have_text("none")
    expect(page.locator("#ledger-run-approx")).to_have_text(re.compile(r"^\d"))
