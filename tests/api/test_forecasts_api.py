"""/api/profiles/{id}/forecast: the uploaded forecast is stored with the profile, refused
with 422 naming file, row and column (nothing stored), and used by runs asking for it."""

from __future__ import annotations

import pytest

from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import PrivacySpec
from dpflex.io.forecast_csv import read_forecast_csv
from dpflex.io.run_export import forecasts_csv
from dpflex.services.run_execution import execute_run
from service_support import (
    fleet_csv,
    profile_csv,
    run_body,
    small_fleet,
    small_profile,
    upload_fleet,
    upload_profile,
    wait_for_status,
)


def vendor_csv(*, bad: tuple[int, str, str] | None = None) -> str:
    """Forecasts issued at each step for it and the next two: 0.8 x the measured PV one
    day later would be cheating, so the day's own PV is shifted by one step and scaled."""
    p = small_profile()
    lines = ["issued_at,timestamp,pv_kw,ghi_w_m2"]
    for k in range(p.steps):
        for h in range(3):
            if k + h < p.steps:
                src = max(k + h - 1, 0)
                lines.append(f"{p.timestamp[k].isoformat()},{p.timestamp[k + h].isoformat()},"
                             f"{0.8 * float(p.pv_kw[src])!r},{float(p.ghi_w_m2[src])!r}")
    if bad is not None:
        row, column, value = bad
        header = lines[0].split(",")
        cells = lines[row].split(",")
        cells[header.index(column)] = value
        lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def _post(client, profile_id, text, name="vendor.csv"):
    return client.post(f"/api/profiles/{profile_id}/forecast",
                       files={"file": (name, text, "text/csv")})


@pytest.fixture
def inputs(client):
    fleet_id = upload_fleet(client, fleet_csv(6)).json()["id"]
    profile_id = upload_profile(client, profile_csv()).json()["id"]
    return fleet_id, profile_id


def test_an_uploaded_forecast_is_stored_served_back_and_used_by_a_run(client, inputs):
    fleet_id, profile_id = inputs
    text = vendor_csv()
    r = _post(client, profile_id, text)
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["rows"] == 24 * 3 - 3 and meta["file_name"] == "vendor.csv"
    assert client.get(f"/api/profiles/{profile_id}/forecast").json() == meta
    back = client.get(f"/api/profiles/{profile_id}/forecast.csv")
    assert back.status_code == 200
    stored = read_forecast_csv(back.text.encode(), profile=small_profile())
    want = read_forecast_csv(text.encode(), profile=small_profile())
    for name in ("issued_at_s", "target_s", "pv_kw", "ghi_w_m2"):
        assert stored.__getattribute__(name).tolist() == want.__getattribute__(name).tolist()

    body = run_body(fleet_id, profile_id, control={"controller": "greedy",
                                                   "forecast": "uploaded"})
    run = client.post("/api/runs", json=body)
    assert run.status_code == 202, run.text
    done = wait_for_status(client, run.json()["id"])
    assert done["status"] == "succeeded", done
    assert done["control"]["forecast"] == "uploaded"
    got = client.get(f"/api/runs/{done['id']}/forecasts.csv")
    assert got.status_code == 200 and got.headers["content-type"].startswith("text/csv")
    reference = execute_run(small_fleet(6), small_profile(),
                            PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
                            ControlSpec(controller="greedy", forecast="uploaded"),
                            uploaded=want)
    assert got.text == forecasts_csv(reference)
    manifest = client.get(f"/api/runs/{done['id']}/manifest.json").json()
    assert manifest["forecast"]["forecaster"] == "uploaded"
    assert manifest["data"]["forecast_file"]["sha256"] == meta["sha256"]
    assert done["links"]["forecasts_csv"] == f"/api/runs/{done['id']}/forecasts.csv"


@pytest.mark.parametrize(("bad", "row", "column"), [
    ((5, "pv_kw", "-3"), 5, "pv_kw"),
    ((9, "timestamp", "2016-07-11T00:30:00-05:00"), 9, "timestamp"),
    ((2, "issued_at", "yesterday"), 2, "issued_at"),
    ((7, "ghi_w_m2", "bright"), 7, "ghi_w_m2"),
])
def test_a_bad_forecast_is_422_naming_file_row_and_column_and_nothing_is_stored(
        client, inputs, bad, row, column):
    _, profile_id = inputs
    r = _post(client, profile_id, vendor_csv(bad=bad))
    assert r.status_code == 422, r.text
    err = r.json()
    assert (err["error"], err["file"], err["row"], err["column"]) == (
        "InvalidForecastError", "vendor.csv", row, column)
    assert client.get(f"/api/profiles/{profile_id}/forecast").status_code == 404
    # a bad re-upload leaves the stored forecast as it was
    assert _post(client, profile_id, vendor_csv()).status_code == 201
    before = client.get(f"/api/profiles/{profile_id}/forecast").json()
    assert _post(client, profile_id, vendor_csv(bad=bad)).status_code == 422
    assert client.get(f"/api/profiles/{profile_id}/forecast").json() == before


def test_a_run_asking_for_an_upload_that_is_not_there_is_422_on_control_forecast(client,
                                                                                 inputs):
    fleet_id, profile_id = inputs
    body = run_body(fleet_id, profile_id, control={"forecast": "uploaded"})
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422 and r.json()["field"] == "control.forecast", r.text
    assert client.get("/api/runs").json() == []
    r = client.post("/api/runs", json=run_body(fleet_id, profile_id,
                                               control={"forecast": "crystal-ball"}))
    assert r.status_code == 422


def test_the_forecast_goes_with_delete_and_with_its_profile(client, inputs):
    _, profile_id = inputs
    assert _post(client, profile_id, vendor_csv()).status_code == 201
    assert client.delete(f"/api/profiles/{profile_id}/forecast").status_code == 204
    assert client.get(f"/api/profiles/{profile_id}/forecast").status_code == 404
    assert client.delete(f"/api/profiles/{profile_id}/forecast").status_code == 404
    assert _post(client, profile_id, vendor_csv()).status_code == 201
    assert client.delete(f"/api/profiles/{profile_id}").status_code == 204
    assert client.get(f"/api/profiles/{profile_id}/forecast").status_code == 404
    assert _post(client, 999, vendor_csv()).status_code == 404
