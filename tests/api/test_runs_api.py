"""/api/runs: queue, run, progress, cancel, exports identical to the CLI's, errors."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.core.controllers import ControlSpec
from dpflex.core.privacy import PrivacySpec, privacy_accounting
from dpflex.io.run_export import buildings_csv, timeseries_csv
from dpflex.services.run_execution import execute_run
from service_support import (
    bearer,
    fleet_csv,
    profile_csv,
    run_body,
    small_fleet,
    small_profile,
    upload_fleet,
    upload_profile,
    wait_for_status,
)


def _untimed(metrics: dict) -> dict:
    """Metrics without the wall-clock ones."""
    return {k: v for k, v in metrics.items() if "time" not in k and k != "wall_s"}


@pytest.fixture
def inputs(client):
    fleet_id = upload_fleet(client, fleet_csv(6)).json()["id"]
    profile_id = upload_profile(client, profile_csv()).json()["id"]
    return fleet_id, profile_id


def test_a_run_is_queued_with_its_accounting_then_succeeds_with_cli_identical_exports(
        client, inputs):
    fleet_id, profile_id = inputs
    r = client.post("/api/runs", json=run_body(fleet_id, profile_id))
    assert r.status_code == 202, r.text
    queued = r.json()
    assert queued["status"] in ("queued", "running", "succeeded")
    expected_accounting = privacy_accounting(
        PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7), 24, 1.0).as_dict()
    assert queued["accounting"] == expected_accounting
    assert queued["progress"]["steps"] == 24
    assert queued["privacy"]["seeded"] is True
    done = wait_for_status(client, queued["id"])
    assert done["status"] == "succeeded", done
    assert done["progress"] == {"step": 24, "steps": 24, "fraction": 1.0}
    assert done["attempts"] == 1 and done["error"] is None
    assert done["metrics"]["steps"] == 24

    reference = execute_run(small_fleet(6), small_profile(),
                            PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=7),
                            ControlSpec(controller="greedy"))
    ts = client.get(f"/api/runs/{queued['id']}/timeseries.csv")
    assert ts.status_code == 200 and ts.headers["content-type"].startswith("text/csv")
    assert ts.text == timeseries_csv(reference)
    assert client.get(f"/api/runs/{queued['id']}/buildings.csv").text == buildings_csv(reference)
    manifest = client.get(f"/api/runs/{queued['id']}/manifest.json")
    assert manifest.headers["content-type"].startswith("application/json")
    stored = json.loads(manifest.text)
    assert _untimed(stored["metrics"]) == _untimed(reference.manifest["metrics"])
    assert stored["privacy"]["accounting"] == expected_accounting
    assert stored["data"]["fleet"]["id"] == fleet_id
    assert done["metrics"] == stored["metrics"]


def test_a_run_of_the_first_steps_only(client, inputs):
    run = client.post("/api/runs", json=run_body(*inputs, steps=5)).json()
    assert run["progress"]["steps"] == 5 and run["accounting"]["steps"] == 5
    assert wait_for_status(client, run["id"])["status"] == "succeeded"
    lines = client.get(f"/api/runs/{run['id']}/timeseries.csv").text.splitlines()
    assert len(lines) == 1 + 5


def test_a_run_with_a_deadline_records_which_path_decided_each_step(client, inputs):
    body = run_body(*inputs, steps=4, control={"controller": "miqp", "deadline_s": 0})
    run = client.post("/api/runs", json=body)
    assert run.status_code == 202, run.text
    assert run.json()["control"]["deadline_s"] == 0
    assert wait_for_status(client, run.json()["id"])["status"] == "succeeded"
    manifest = client.get(f"/api/runs/{run.json()['id']}/manifest.json").json()
    assert manifest["control"]["deadline_s"] == 0
    # a deadline of 0 s leaves the MIQP no time: every step falls back (no earlier plan at
    # the first step, so the greedy stack there)
    assert manifest["metrics"]["steps_deadline_greedy"] >= 1
    assert (manifest["metrics"]["steps_deadline_greedy"]
            + manifest["metrics"]["steps_deadline_previous_plan"]) == 4


def test_runs_keep_their_results_when_the_fleet_and_profile_are_deleted(client, inputs):
    run = client.post("/api/runs", json=run_body(*inputs)).json()
    wait_for_status(client, run["id"])
    before = client.get(f"/api/runs/{run['id']}/buildings.csv").text
    assert client.delete(f"/api/fleets/{inputs[0]}").status_code == 204
    assert client.delete(f"/api/profiles/{inputs[1]}").status_code == 204
    after = client.get(f"/api/runs/{run['id']}").json()
    assert after["fleet_id"] is None and after["status"] == "succeeded"
    assert client.get(f"/api/runs/{run['id']}/buildings.csv").text == before


@pytest.mark.parametrize(
    ("patch", "status", "field"),
    [
        ({"privacy": {"epsilon": 0, "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": -1, "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": 0.1, "sensitivity_kw": 0}}, 422, "privacy.sensitivity_kw"),
        ({"privacy": {"epsilon": 1e-300, "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": 5e-324, "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": 1e154, "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": 0.1, "sensitivity_kw": 1e300}}, 422, "privacy.sensitivity_kw"),
        ({"privacy": {"epsilon": 1e-6, "sensitivity_kw": 1e6}}, 422, "privacy.epsilon"),
        ({"privacy": {"mechanism": "gaussian", "epsilon": 0.1, "sensitivity_kw": 3,
                      "delta": 5e-324}}, 422, "privacy.delta"),
        ({"control": {"solve_time_limit_s": 1e9}}, 422, "control.solve_time_limit_s"),
        ({"control": {"step_work_limit": 10**12}}, 422, "control.step_work_limit"),
        ({"control": {"scip_work_limit": 0}}, 422, "control.scip_work_limit"),
        ({"control": {"forecast": "tomorrow"}}, 422, "control.forecast"),
        ({"privacy": {"mechanism": "gaussian", "epsilon": 0.1, "sensitivity_kw": 3}}, 422,
         "privacy.delta"),
        ({"privacy": {"mechanism": "cauchy", "epsilon": 0.1, "sensitivity_kw": 3}}, 422,
         "privacy.mechanism"),
        ({"privacy": {"epsilon": "lots", "sensitivity_kw": 3}}, 422, "privacy.epsilon"),
        ({"privacy": {"epsilon": 0.1}}, 422, "privacy.sensitivity_kw"),
        ({"control": {"horizon_steps": 0}}, 422, "control.horizon_steps"),
        ({"control": {"min_on_minutes_default": 241}}, 422, "control.min_on_minutes_default"),
        ({"control": {"min_off_minutes_default": -1}}, 422,
         "control.min_off_minutes_default"),
        ({"control": {"controller": "pid"}}, 422, "control.controller"),
        ({"control": {"controller": "miqp", "deadline_s": -1}}, 422, "control.deadline_s"),
        ({"control": {"solve_time_limit_s": -1}}, 422, "control.solve_time_limit_s"),
        ({"control": {"unknown": 1}}, 422, "control.unknown"),
        ({"steps": 1}, 422, "steps"),
        ({"steps": 25}, 422, "steps"),
        ({"fleet_id": 9999}, 404, "fleet_id"),
        ({"profile_id": 9999}, 404, "profile_id"),
    ],
)
def test_it_rejects_bad_run_requests_naming_the_field(client, inputs, patch, status, field):
    r = client.post("/api/runs", json=run_body(*inputs) | patch)
    assert r.status_code == status, r.text
    assert r.json()["field"] == field, r.json()
    assert client.get("/api/runs").json() == []


def test_a_nan_epsilon_is_rejected(client, inputs):
    body = json.dumps(run_body(*inputs)).replace('"epsilon": 0.5', '"epsilon": NaN')
    r = client.post("/api/runs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "privacy.epsilon", r.text


def test_cancelling_a_queued_run_is_immediate_and_final_states_conflict(idle_client):
    client = idle_client
    fleet_id = upload_fleet(client, fleet_csv(3)).json()["id"]
    profile_id = upload_profile(client, profile_csv()).json()["id"]
    run = client.post("/api/runs", json=run_body(fleet_id, profile_id)).json()
    assert client.get(f"/api/runs/{run['id']}").json()["status"] == "queued"
    for path in ("timeseries.csv", "buildings.csv", "manifest.json"):
        r = client.get(f"/api/runs/{run['id']}/{path}")
        assert r.status_code == 409 and "queued" in r.json()["detail"]
    assert client.delete(f"/api/runs/{run['id']}").status_code == 409
    r = client.post(f"/api/runs/{run['id']}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert client.post(f"/api/runs/{run['id']}/cancel").status_code == 200
    assert [x["id"] for x in client.get("/api/runs?status=cancelled").json()] == [run["id"]]
    assert client.get("/api/runs?status=queued").json() == []
    assert client.get("/api/runs?status=bogus").status_code == 422
    assert client.delete(f"/api/runs/{run['id']}").status_code == 204
    assert client.get(f"/api/runs/{run['id']}").status_code == 404


def test_cancelling_a_running_run_stops_it_before_the_next_step(settings, admin_key):
    # a run long enough to be caught running: 400 buildings x 288 five-minute steps
    with TestClient(create_app(settings), headers=bearer(admin_key)) as client:
        fleet_id = upload_fleet(client, fleet_csv(400)).json()["id"]
        profile_id = upload_profile(client, profile_csv(400, 1, 5)).json()["id"]
        run = client.post("/api/runs", json=run_body(fleet_id, profile_id)).json()
        running = wait_for_status(client, run["id"], ("running", "succeeded"))
        if running["status"] == "succeeded":  # pragma: no cover - a very fast machine
            pytest.skip("the run finished before it could be cancelled")
        r = client.post(f"/api/runs/{run['id']}/cancel")
        assert r.status_code in (200, 202), r.text
        done = wait_for_status(client, run["id"])
        assert done["status"] == "cancelled", done
        assert done["progress"]["step"] < 288
        assert client.get(f"/api/runs/{run['id']}/buildings.csv").status_code == 409
        r = client.post(f"/api/runs/{run['id']}/cancel")
        assert r.status_code == 200
        finished = client.post("/api/runs", json=run_body(fleet_id, profile_id, steps=3)).json()
        wait_for_status(client, finished["id"])
        r = client.post(f"/api/runs/{finished['id']}/cancel")
        assert r.status_code == 409 and r.json()["error"] == "ConflictError"


def test_unknown_run_ids_are_404(client):
    for path in ("", "/timeseries.csv", "/buildings.csv", "/manifest.json"):
        r = client.get(f"/api/runs/424242{path}")
        assert r.status_code == 404 and r.json()["error"] == "NotFoundError"
    assert client.post("/api/runs/424242/cancel").status_code == 404
    assert client.delete("/api/runs/424242").status_code == 404


def test_a_queued_run_answers_with_its_location(idle_client):
    fleet = upload_fleet(idle_client, fleet_csv()).json()["id"]
    profile = idle_client.post("/api/profiles", files={
        "file": ("p.csv", profile_csv(), "text/csv")}).json()["id"]
    r = idle_client.post("/api/runs", json=run_body(fleet, profile))
    assert r.status_code == 202
    assert r.headers["location"] == f"/api/runs/{r.json()['id']}"
    assert idle_client.get(r.headers["location"]).json()["id"] == r.json()["id"]
