"""A daily privacy target through the API: ``privacy.epsilon_per_day`` with ``delta``
instead of a per-step ``epsilon`` (exactly one), calibrated by the run service; the PLD
and basic figures per step, 24 h, 30 d and 365 d in ``POST /api/privacy/accounting``."""

from __future__ import annotations

import pytest

from dpflex.core.accounting import StepMechanism, calibrate_daily, composed_epsilon
from service_support import fleet_csv, profile_csv, run_body, upload_fleet, upload_profile

TARGET = {"mechanism": "laplace", "epsilon_per_day": 5.81, "delta": 1e-6,
          "sensitivity_kw": 3.0, "seed": 7}


@pytest.fixture
def inputs(client):
    fleet_id = upload_fleet(client, fleet_csv(4)).json()["id"]
    profile_id = upload_profile(client, profile_csv()).json()["id"]
    return fleet_id, profile_id


def test_accounting_shows_pld_and_basic_per_step_day_month_year(client):
    r = client.post("/api/privacy/accounting", json={
        "privacy": {"epsilon": 0.1, "sensitivity_kw": 3.0}, "steps": 432, "t_step_h": 1 / 6})
    assert r.status_code == 200, r.text
    out = r.json()
    acc = out["accounting"]
    # the figures the independent checker reads stay as they were
    assert acc["epsilon_per_day"] == pytest.approx(14.4)
    assert acc["epsilon_run_pure"] == pytest.approx(43.2)
    g = acc["guarantee"]
    step = StepMechanism("laplace", 30.0, 3.0)
    for horizon, steps in (("per_step", 1), ("per_24h", 144), ("per_30d", 4320),
                           ("per_365d", 52560)):
        assert g[horizon]["steps"] == steps
        assert g[horizon]["epsilon_pld"] == pytest.approx(
            composed_epsilon([(step, steps)], 1e-6), rel=1e-12)
        assert g[horizon]["epsilon_pld"] <= g[horizon]["epsilon_basic"]
    assert g["per_24h"]["epsilon_pld"] == pytest.approx(5.81, abs=0.01)
    assert acc["epsilon_per_day_pld"] == g["per_24h"]["epsilon_pld"]


def test_accounting_calibrates_a_daily_target(client):
    r = client.post("/api/privacy/accounting", json={
        "privacy": {k: v for k, v in TARGET.items() if k != "seed"}, "steps": 144,
        "t_step_h": 1 / 6})
    assert r.status_code == 200, r.text
    out = r.json()
    expected = calibrate_daily(5.81, 1e-6, 3.0, 144)
    assert out["noise_scale_kw"] == out["scale_kw"] == expected.noise_scale_kw
    assert out["epsilon_per_step"] == pytest.approx(3.0 / expected.noise_scale_kw)
    assert out["daily_target"]["epsilon_per_day"] == 5.81
    assert out["daily_target"]["achieved_epsilon_per_day"] <= 5.81
    assert out["accounting"]["guarantee"]["per_24h"]["epsilon_pld"] <= 5.81


def test_a_run_with_a_daily_target_stores_the_calibrated_spec(client, inputs):
    r = client.post("/api/runs", json=run_body(*inputs, privacy=TARGET))
    assert r.status_code == 202, r.text
    run = r.json()
    # the test profile has hourly steps: 24 per day
    expected = calibrate_daily(5.81, 1e-6, 3.0, 24)
    p = run["privacy"]
    assert p["scale_kw"] == p["noise_scale_kw"] == expected.noise_scale_kw
    assert p["epsilon"] == pytest.approx(3.0 / expected.noise_scale_kw, rel=1e-15)
    assert p["daily_target"]["epsilon_per_day"] == 5.81
    assert p["daily_target"]["steps_per_day_private"] == 24
    assert run["accounting"]["daily_target"] == p["daily_target"]


@pytest.mark.parametrize(("privacy", "field"), [
    ({"sensitivity_kw": 3.0}, "privacy.epsilon"),
    ({"epsilon": 0.1, "epsilon_per_day": 1.0, "delta": 1e-6, "sensitivity_kw": 3.0},
     "privacy.epsilon_per_day"),
    ({"epsilon_per_day": 1.0, "sensitivity_kw": 3.0}, "privacy.delta"),
    ({"epsilon_per_day": 1.0, "delta": 2e-3, "sensitivity_kw": 3.0}, "privacy.delta"),
    ({"epsilon_per_day": 0.0, "delta": 1e-6, "sensitivity_kw": 3.0}, "privacy.epsilon_per_day"),
    ({"epsilon_per_day": 2e6, "delta": 1e-6, "sensitivity_kw": 3.0}, "privacy.epsilon_per_day"),
    ({"epsilon_per_day": 1.0, "delta": 1e-6, "sensitivity_kw": 0.0}, "privacy.sensitivity_kw"),
])
def test_bad_targets_are_422_naming_the_field_and_nothing_is_stored(client, inputs, privacy,
                                                                    field):
    r = client.post("/api/runs", json=run_body(*inputs, privacy=privacy))
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field, r.json()
    assert client.get("/api/runs").json() == []
    preview = client.post("/api/privacy/accounting",
                          json={"privacy": privacy, "steps": 24, "t_step_h": 1.0})
    assert preview.status_code == 422 and preview.json()["field"] == field


def test_the_service_calibrates_over_the_private_steps_at_the_sources_location():
    from dpflex.core.privacy import DailyTargetRequest
    from dpflex.scenarios.measured import SERF_LATITUDE, SERF_LONGITUDE
    from dpflex.services.runs import resolve_privacy, stored_privacy
    from dpflex.storage.records import PRIVACY

    request = DailyTargetRequest(epsilon_per_day=1.0, delta=1e-6, sensitivity_kw=1.0)
    location = (SERF_LATITUDE, SERF_LONGITUDE)
    start = "2016-07-15T00:00:00+00:00"
    spec, accounting = resolve_privacy(request, start=start, steps=144, t_step_h=1 / 6,
                                       location=location)
    everywhere, _ = resolve_privacy(request, start=start, steps=144, t_step_h=1 / 6,
                                    location=None)
    assert everywhere.scale_kw == 50.0
    assert spec.daily_target is not None
    assert 90 <= spec.daily_target.steps_per_day_private < 144
    assert spec.scale_kw == calibrate_daily(
        1.0, 1e-6, 1.0, spec.daily_target.steps_per_day_private).noise_scale_kw < 50.0
    assert accounting["public_steps"] > 0
    assert accounting["guarantee"]["per_24h"]["epsilon_pld"] <= 1.0
    record = stored_privacy(spec, location)
    assert PRIVACY.decode(record).location == location
    assert PRIVACY.decode(record).spec() == spec  # the worker draws with the calibrated spec
