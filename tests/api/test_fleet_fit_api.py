"""POST /api/fleets/fit: a job (run by the embedded worker) that fits the telemetry's
buildings with a stored profile's weather and stores the fleet with its fit report; bad
input is 422 with nothing stored."""

from __future__ import annotations

import functools
import time

from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.core.fit.synthetic import simulate_telemetry
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.profile_csv import profile_to_csv
from dpflex.io.telemetry_csv import telemetry_to_csv
from dpflex.scenarios.measured import measured_profile
from service_support import bearer, create_key, run_body, upload_profile, wait_for_status


@functools.lru_cache(maxsize=1)
def _inputs() -> tuple[str, str, tuple[str, ...]]:
    """Three buildings over 7 hot July days; the third unit never runs."""
    profile = measured_profile(weather_site="greensboro", start="07-08", days=7,
                               t_step_min=5, n_buildings=3).profile
    fleet = generate_fleet(3, seed=21, spread=0.15)
    telemetry = simulate_telemetry(fleet, profile, seed=4, hvac_disabled=[False, False, True])
    return telemetry_to_csv(telemetry), profile_to_csv(profile), fleet.building_id


def _post(client, telemetry: str | bytes, profile_id: object, **fields: str):
    return client.post("/api/fleets/fit", data={"profile_id": str(profile_id), **fields},
                       files={"file": ("telemetry.csv", telemetry, "text/csv")})


def _wait(client, fit_id: int, timeout_s: float = 120.0) -> dict:
    """Poll until the job ends (a hang guard, not a performance threshold)."""
    deadline = time.monotonic() + timeout_s
    while True:
        body = client.get(f"/api/fleets/fit/{fit_id}").json()
        if body["status"] in ("succeeded", "failed"):
            return body
        assert time.monotonic() < deadline, body
        time.sleep(0.05)


def test_a_fit_job_stores_the_fleet_with_its_report_and_the_fleet_runs(client):
    telemetry, profile, ids = _inputs()
    profile_id = upload_profile(client, profile).json()["id"]
    response = _post(client, telemetry, profile_id, name="fitted")
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["status"] in ("queued", "running", "succeeded")
    assert job["progress"]["buildings"] == 3
    done = _wait(client, job["id"])
    assert done["status"] == "succeeded", done
    assert done["progress"] == {"buildings_fitted": 3, "buildings": 3}
    report = done["report"]
    rows = {b["building_id"]: b for b in report["buildings"]}
    assert rows[ids[2]]["verdict"] == "poorly identified" and not rows[ids[2]]["in_fleet"]
    assert rows[ids[0]]["series"]["measured_c"]
    fleet = client.get(f"/api/fleets/{done['fleet_id']}").json()
    assert fleet["buildings"] == 2 and fleet["name"] == "fitted"
    assert fleet["fit_report"]["kept"] == list(ids[:2])
    assert "series" not in fleet["fit_report"]["buildings"][0]
    assert all(f["fit_report"] is None for f in client.get("/api/fleets").json())
    run = client.post("/api/runs", json=run_body(done["fleet_id"], profile_id, steps=6))
    assert run.status_code == 202, run.text
    assert wait_for_status(client, run.json()["id"])["status"] == "succeeded"


def test_bad_telemetry_is_422_naming_row_and_column_and_stores_nothing(client):
    telemetry, profile, _ = _inputs()
    profile_id = upload_profile(client, profile).json()["id"]
    lines = telemetry.splitlines()
    cells = lines[3].split(",")
    cells[2] = "296.15"
    lines[3] = ",".join(cells)
    response = _post(client, "\n".join(lines) + "\n", profile_id)
    assert response.status_code == 422
    body = response.json()
    assert (body["row"], body["column"], body["file"]) == (3, "temp_indoor_c", "telemetry.csv")
    assert client.get("/api/fleets").json() == []
    assert client.get("/api/fleets/fit/1").status_code == 404


def test_the_fleet_is_named_after_the_file_by_default(client):
    telemetry, profile, _ = _inputs()
    profile_id = upload_profile(client, profile).json()["id"]
    job = _post(client, telemetry, profile_id).json()
    assert job["name"] == "telemetry"


def test_an_unknown_profile_or_missing_power_is_422(client):
    telemetry, profile, _ = _inputs()
    assert _post(client, telemetry, 999).status_code in (404, 422)
    profile_id = upload_profile(client, profile).json()["id"]
    response = _post(client, telemetry, profile_id, hvac_power_kw="-1")
    assert response.status_code == 422 and response.json()["field"] == "hvac_power_kw"
    header = telemetry.splitlines()[0].split(",")
    keep = [i for i, c in enumerate(header) if c != "hvac_power_kw"]
    stripped = "\n".join(",".join(line.split(",")[i] for i in keep)
                         for line in telemetry.splitlines()) + "\n"
    response = _post(client, stripped, profile_id)
    assert response.status_code == 422 and response.json()["field"] == "hvac_power_kw"
    assert client.get("/api/fleets/fit/1").status_code == 404


def test_fitting_needs_the_operate_scope(settings, client):
    telemetry, profile, _ = _inputs()
    profile_id = upload_profile(client, profile).json()["id"]
    viewer = create_key(settings, email="viewer@example.org", role="viewer")
    with TestClient(create_app(settings.model_copy(update={"embedded_worker": False})),
                    headers=bearer(viewer)) as c:
        assert _post(c, telemetry, profile_id).status_code == 403
