"""The fleets page's "Fit a fleet from thermostat telemetry" form in real Chromium
against a real ``dpflex serve``, at 1280x800 and 390x844 without sideways scrolling: a
telemetry file and a stored profile fitted by the worker, the progress to N of N, the
report table, and one building's measured and simulated temperatures drawn on click."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import Server
from dpflex.core.fit.synthetic import simulate_telemetry
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.profile_csv import profile_to_csv
from dpflex.io.telemetry_csv import telemetry_to_csv
from dpflex.scenarios.measured import measured_profile

VIEWPORTS = [pytest.param({"width": 1280, "height": 800}, id="1280x800"),
             pytest.param({"width": 390, "height": 844}, id="390x844")]


@functools.lru_cache(maxsize=1)
def _inputs() -> tuple[str, str, tuple[str, ...]]:
    """Two buildings over 6 hot July days; the second unit never runs."""
    profile = measured_profile(weather_site="greensboro", start="07-08", days=6,
                               t_step_min=5, n_buildings=2).profile
    fleet = generate_fleet(2, seed=5, spread=0.15)
    telemetry = simulate_telemetry(fleet, profile, seed=2, hvac_disabled=[False, True])
    return telemetry_to_csv(telemetry), profile_to_csv(profile), fleet.building_id


@pytest.fixture(scope="module")
def weather(server: Server) -> dict[str, Any]:
    _, profile, _ = _inputs()
    response = server.client.post("/api/profiles", data={"name": "six hot days"},
                                  files={"file": ("hot.csv", profile, "text/csv")})
    assert response.status_code == 201
    return dict(response.json())


@pytest.mark.parametrize("sized_page", VIEWPORTS, indirect=True)
def test_a_fleet_is_fitted_from_telemetry_and_a_building_drawn(
        sized_page: Any, weather: dict[str, Any], tmp_path: Path) -> None:
    page = sized_page
    telemetry, _, ids = _inputs()
    path = tmp_path / "telemetry.csv"
    path.write_text(telemetry)
    # hang guards on a loaded 2-core machine, not speed claims
    page.set_default_timeout(120_000)
    page.set_default_navigation_timeout(120_000)
    page.goto("/fleets")
    expect(page.locator(f"#fit-profile option[value='{weather['id']}']")).to_have_count(1)
    page.select_option("#fit-profile", str(weather["id"]))
    page.set_input_files("#fit-file", str(path))
    page.get_by_role("button", name="Fit fleet").click()
    expect(page.locator(".fit-status")).to_contain_text("2 of 2 buildings fitted")
    expect(page.locator(".fit-status")).to_contain_text("succeeded")
    table = page.locator("table.fit-report")
    expect(table.locator("tbody tr")).to_have_count(2)
    idle = table.locator(f"tr[data-building='{ids[1]}']")
    expect(idle).to_contain_text("poorly identified")
    expect(idle).to_contain_text("no HVAC cycling")
    expect(table.locator(f"tr[data-building='{ids[0]}']")).to_contain_text("usable")
    expect(table.locator("thead")).to_contain_text("R [°C/kW]")
    page.get_by_role("button", name=f"Show the fit of building {ids[0]}").click()
    chart = page.locator("#fit-chart")
    expect(chart).to_have_attribute("data-traces", "2")
    expect(chart.locator(".xtitle")).to_have_text("time since the first sample [h]")
    expect(chart.locator(".ytitle")).to_have_text("indoor temperature [°C]")
    width = page.viewport_size["width"]
    scroll = page.evaluate("() => document.scrollingElement.scrollWidth")
    assert scroll <= width, f"the page scrolls sideways: {scroll} px > {width} px"
    page.screenshot(path=str(tmp_path / f"fleet-fit-{width}.png"), full_page=True)
