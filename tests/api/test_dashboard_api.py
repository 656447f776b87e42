"""The dashboard's API additions: figures, privacy accounting, CSV templates, Plotly from
our own origin and the page URLs of the single-page app."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.config import Settings
from dpflex.core.privacy import PrivacySpec, privacy_accounting
from dpflex.io.fleet_csv import read_fleet_csv
from dpflex.io.profile_csv import read_profile_csv
from service_support import (
    bearer,
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"


def _succeeded_run(client: TestClient, *, n: int = 6, epsilon: float = 0.5,
                   controller: str = "greedy") -> dict:
    fleet = upload_fleet(client, fleet_csv(n)).json()
    profile = upload_profile(client, profile_csv(n)).json()
    body = run_body(fleet["id"], profile["id"], control={"controller": controller})
    body["privacy"]["epsilon"] = epsilon
    run = client.post("/api/runs", json=body).json()
    done = wait_for_status(client, run["id"])
    assert done["status"] == "succeeded", done
    return done


def test_run_figures_hold_real_traces_of_the_stored_run(client: TestClient) -> None:
    run = _succeeded_run(client)
    body = client.get(f"/api/runs/{run['id']}/figures").json()
    assert set(body["figures"]) == {"tracking", "forecast", "temperatures", "noise", "solver"}
    assert body["band_from_fleet"] is True
    ts = client.get(f"/api/runs/{run['id']}/timeseries.csv").text.splitlines()
    header = ts[0].split(",")
    first = dict(zip(header, ts[1].split(","), strict=True))
    tracking = {t["name"]: t for t in body["figures"]["tracking"]["data"]}
    assert tracking["fleet power"]["y"][0] == pytest.approx(float(first["fleet_power_kw"]),
                                                            abs=1e-4)
    assert len(tracking["fleet power"]["y"]) == run["progress"]["steps"]
    temps = body["figures"]["temperatures"]["data"]
    assert temps[1]["name"].startswith("comfort band")
    assert len([t for t in temps if t["name"].startswith("B") or t["name"][0].isalnum()]) >= 6
    forecast = {t["name"]: t for t in body["figures"]["forecast"]["data"]}
    fc_lines = client.get(f"/api/runs/{run['id']}/forecasts.csv").text.splitlines()
    first_fc = dict(zip(fc_lines[0].split(","), fc_lines[1].split(","), strict=True))
    assert first_fc["lead_steps"] == "0"  # the first row: issued at step 0 for step 0
    assert forecast["forecast, lead 0"]["y"][0] == pytest.approx(
        float(first_fc["pv_forecast_kw"]), abs=1e-4)
    assert len(forecast["PV actual"]["y"]) == run["progress"]["steps"]
    noise = {t["name"]: t for t in body["figures"]["noise"]["data"]}
    assert any(n.startswith("theoretical Laplace density") for n in noise)
    again = client.get(f"/api/runs/{run['id']}/figures", headers={"accept-encoding": "gzip"})
    assert again.headers["content-encoding"] == "gzip" and again.json() == body  # cached
    one = client.get(f"/api/runs/{run['id']}/figures/solver").json()
    assert one["name"] == "solver" and one["figure"]["data"][0]["type"] == "scatter"
    assert one["figure"]["data"][0]["name"] == "whole step time"


def test_figures_of_an_unfinished_or_unknown_run_are_plain_errors(
        idle_client: TestClient) -> None:
    fleet = upload_fleet(idle_client, fleet_csv()).json()
    profile = upload_profile(idle_client, profile_csv()).json()
    run = idle_client.post("/api/runs", json=run_body(fleet["id"], profile["id"])).json()
    r = idle_client.get(f"/api/runs/{run['id']}/figures")
    assert r.status_code == 409 and "queued" in r.json()["detail"]
    r = idle_client.get("/api/runs/999/figures")
    assert r.status_code == 404 and r.json()["detail"] == "run 999 does not exist"
    r = idle_client.get(f"/api/runs/{run['id']}/figures/nonsense")
    assert r.status_code == 422


def test_profile_figure_charts_pv_temperature_and_irradiance(client: TestClient) -> None:
    profile = upload_profile(client, profile_csv()).json()
    fig = client.get(f"/api/profiles/{profile['id']}/figure").json()["figure"]
    names = [t["name"] for t in fig["data"]]
    assert names == ["PV", "outdoor temperature", "irradiance (GHI)"]
    assert len(fig["data"][0]["y"]) == profile["steps"]
    assert max(fig["data"][0]["y"]) == pytest.approx(profile["pv_peak_kw"], abs=1e-4)
    assert client.get("/api/profiles/999/figure").status_code == 404


def test_compare_puts_runs_on_an_epsilon_axis(client: TestClient) -> None:
    a = _succeeded_run(client, epsilon=0.2)
    b = _succeeded_run(client, epsilon=1.0)
    r = client.get("/api/compare", params=[("run_ids", b["id"]), ("run_ids", a["id"])])
    assert r.status_code == 200, r.text
    body = r.json()
    assert [run["id"] for run in body["runs"]] == [b["id"], a["id"]]
    rmse = body["figure"]["data"][0]
    assert rmse["x"] == [0.2, 1.0]
    assert rmse["y"][0] == pytest.approx(a["metrics"]["rmse_all_kw"], abs=1e-4)
    scale = body["figure"]["data"][2]
    assert scale["y"] == pytest.approx([3.0 / 0.2, 3.0 / 1.0])
    r = client.get("/api/compare", params={"run_ids": 999})
    assert r.status_code == 404 and r.json()["field"] == "run_ids"
    assert client.get("/api/compare").status_code == 422


def test_compare_judges_runs_of_other_lengths_on_the_steps_they_share(
        client: TestClient) -> None:
    fleet = upload_fleet(client, fleet_csv(6)).json()
    profile = upload_profile(client, profile_csv(6)).json()
    ids = []
    for steps in (24, 12):
        body = run_body(fleet["id"], profile["id"], steps=steps)
        run = client.post("/api/runs", json=body).json()
        assert wait_for_status(client, run["id"])["status"] == "succeeded"
        ids.append(run["id"])
    r = client.get("/api/compare", params=[("run_ids", i) for i in ids])
    assert r.status_code == 200, r.text
    body = r.json()
    shared = body["shared_steps"]
    assert shared["steps"] == 12 and shared["all_steps_shared"] is False
    assert [p["steps"] for p in shared["per_run"]] == [24, 12]
    lines = client.get(f"/api/runs/{ids[0]}/timeseries.csv").text.splitlines()
    header = lines[0].split(",")
    err = [float(dict(zip(header, line.split(","), strict=True))["tracking_error_kw"])
           for line in lines[1:13]]
    want = (sum(e * e for e in err) / len(err)) ** 0.5
    assert shared["per_run"][0]["rmse_all_kw"] == pytest.approx(want, rel=1e-9)
    rmse = body["figure"]["data"][0]
    assert sorted(rmse["y"]) == pytest.approx(sorted(p["rmse_all_kw"]
                                                     for p in shared["per_run"]), abs=1e-4)
    assert "12 steps all of them share" in body["figure"]["layout"]["title"]["text"]


def test_compare_refuses_runs_that_share_no_step(client: TestClient) -> None:
    a = _succeeded_run(client)
    fleet = upload_fleet(client, fleet_csv(6)).json()
    later = profile_csv(6).replace("2016-07-", "2016-08-")
    profile = upload_profile(client, later, name="august").json()
    run = client.post("/api/runs", json=run_body(fleet["id"], profile["id"])).json()
    assert wait_for_status(client, run["id"])["status"] == "succeeded"
    r = client.get("/api/compare", params=[("run_ids", a["id"]), ("run_ids", run["id"])])
    assert r.status_code == 409, r.text
    assert r.json()["field"] == "run_ids"
    assert "share no step" in r.json()["detail"]


def test_accounting_endpoint_matches_the_core_accountant(client: TestClient) -> None:
    body = {"privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
            "steps": 432, "t_step_h": 1 / 6}
    r = client.post("/api/privacy/accounting", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    expected = privacy_accounting(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0), 432, 1 / 6)
    assert out["accounting"] == expected.as_dict()
    assert out["scale_kw"] == pytest.approx(30.0)
    assert out["seeded"] is False
    assert out["accounting"]["epsilon_per_day"] == pytest.approx(14.4)
    assert 11 < out["accounting"]["epsilon_run_approx"] < 12.5


def test_accounting_endpoint_labels_seeded_noise_and_rejects_bad_settings(
        client: TestClient) -> None:
    seeded = client.post("/api/privacy/accounting", json={
        "privacy": {"epsilon": 1, "sensitivity_kw": 3, "seed": 4}, "steps": 24,
        "t_step_h": 1}).json()
    assert seeded["seeded"] is True and "not private" in seeded["library"]
    bad = client.post("/api/privacy/accounting", json={
        "privacy": {"epsilon": -1, "sensitivity_kw": 3}, "steps": 24, "t_step_h": 1})
    assert bad.status_code == 422 and bad.json()["field"] == "privacy.epsilon"
    gauss = client.post("/api/privacy/accounting", json={
        "privacy": {"mechanism": "gaussian", "epsilon": 0.5, "sensitivity_kw": 3},
        "steps": 24, "t_step_h": 1})
    assert gauss.status_code == 422 and gauss.json()["field"] == "privacy.delta"



@pytest.mark.parametrize(("privacy", "field"), [
    ({"epsilon": 1e-300, "sensitivity_kw": 3}, "privacy.epsilon"),
    ({"epsilon": 5e-324, "sensitivity_kw": 3}, "privacy.epsilon"),
    ({"epsilon": 1e154, "sensitivity_kw": 3}, "privacy.epsilon"),
    ({"epsilon": 0.1, "sensitivity_kw": 1e300}, "privacy.sensitivity_kw"),
    ({"mechanism": "gaussian", "epsilon": 1e154, "sensitivity_kw": 3, "delta": 1e-6},
     "privacy.epsilon"),
])
def test_accounting_rejects_settings_whose_noise_would_overflow(client: TestClient, privacy,
                                                                field) -> None:
    r = client.post("/api/privacy/accounting", json={"privacy": privacy, "steps": 24,
                                                     "t_step_h": 1})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field and r.json()["error"] == "PrivacyParameterError"


def test_accounting_at_the_edges_of_the_accepted_ranges_answers(client: TestClient) -> None:
    for privacy, steps in (({"epsilon": 1e3, "sensitivity_kw": 1e-6}, 1_000_000),
                           ({"epsilon": 1e-3, "sensitivity_kw": 1e6}, 1_000_000),
                           ({"mechanism": "gaussian", "epsilon": 1e3, "sensitivity_kw": 1e6,
                             "delta": 1e-20}, 24)):
        r = client.post("/api/privacy/accounting", json={"privacy": privacy, "steps": steps,
                                                         "t_step_h": 1})
        assert r.status_code == 200, (privacy, r.text)


def test_csv_templates_pass_the_upload_validation(client: TestClient) -> None:
    fleet = client.get("/api/templates/fleet.csv")
    assert fleet.status_code == 200 and "attachment" in fleet.headers["content-disposition"]
    assert read_fleet_csv(fleet.content).size == 5
    profile = client.get("/api/templates/profile.csv")
    assert read_profile_csv(profile.content).steps == 24
    assert upload_fleet(client, fleet.content).status_code == 201
    assert upload_profile(client, profile.content).status_code == 201


@pytest.fixture
def page_client(settings: Settings, admin_key: str) -> Iterator[TestClient]:
    app = create_app(settings.model_copy(update={"frontend_dir": FRONTEND,
                                                 "embedded_worker": False}))
    with TestClient(app, headers=bearer(admin_key)) as c:
        yield c


def test_plotly_is_served_from_our_origin_compressed_and_cacheable(
        page_client: TestClient) -> None:
    r = page_client.get("/vendor/plotly.min.js", headers={"accept-encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-encoding"] == "gzip"
    assert r.headers["content-type"].startswith("text/javascript")
    assert b"plotly" in r.content[:2000].lower()  # httpx decodes the gzip body
    etag = r.headers["etag"]
    again = page_client.get("/vendor/plotly.min.js", headers={"if-none-match": etag})
    assert again.status_code == 304
    plain = page_client.get("/vendor/plotly.min.js", headers={"accept-encoding": "identity"})
    assert "content-encoding" not in plain.headers
    assert len(plain.content) > 1_000_000 and len(r.content) == len(plain.content)


@pytest.mark.parametrize("path", ["/", "/fleets", "/profiles", "/new-run", "/runs",
                                  "/compare", "/runs/12"])
def test_every_page_url_serves_the_app(page_client: TestClient, path: str) -> None:
    r = page_client.get(path)
    assert r.status_code == 200
    assert '<script type="module" src="/js/main.js">' in r.text
    assert '<link rel="preload" href="/vendor/plotly.min.js" as="script">' in r.text
    assert "cdn" not in r.text.lower()


HTML = "text/html,application/xhtml+xml,application/xml;q=0.9,*/*;q=0.8"


@pytest.mark.parametrize("path", ["/no-such-page", "/runs/12/extra", "/css/none.css"])
def test_an_unknown_page_opened_in_a_browser_gets_the_dashboards_not_found_page(
        page_client: TestClient, path: str) -> None:
    r = page_client.get(path, headers={"accept": HTML})
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("text/html")
    assert '<script type="module" src="/js/main.js">' in r.text


@pytest.mark.parametrize(("path", "accept"), [
    ("/api/no-such-thing", HTML), ("/api/runs/999999", HTML),
    ("/no-such-page", "application/json"), ("/js/none.js", "*/*")])
def test_api_and_script_404s_stay_json(page_client: TestClient, path: str,
                                       accept: str) -> None:
    r = page_client.get(path, headers={"accept": accept})
    assert r.status_code == 404
    assert r.headers["content-type"].startswith("application/json")
    assert r.json()["error"]
