"""A run at a PV source's site forecasts with that site: ``auto``'s night rule (and the
clear-sky candidates) see the location the release's public instants use."""

from __future__ import annotations

from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.privacy import PrivacySpec
from dpflex.scenarios.measured import measured_profile
from dpflex.services.run_execution import execute_run

GOLDEN = (39.742, -105.18)


def _night_rule(public_location: tuple[float, float] | None) -> dict:
    profile = measured_profile(weather_site="greensboro", start="07-01", days=1,
                               t_step_min=60, n_buildings=4).profile
    out = execute_run(generate_fleet(4, seed=1), profile,
                      PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=2),
                      ControlSpec(controller="greedy", forecast="auto"),
                      public_location=public_location)
    settings = out.manifest["forecast"]["settings"]
    assert settings["name"] == "auto"
    return settings["night_rule"]


def test_the_pv_sources_site_reaches_the_night_rule():
    rule = _night_rule(GOLDEN)
    assert rule["location"] == {"latitude": GOLDEN[0], "longitude": GOLDEN[1]}
    assert rule["status"]["pv_kw"] != "no location"
    assert rule["night_steps_in_run"] > 0


def test_without_a_site_the_night_rule_says_so():
    rule = _night_rule(None)
    assert rule["location"] is None
    assert rule["status"] == {"pv_kw": "no location", "ghi_w_m2": "no location"}
