"""GET /api/runs: filters (status, fleet, profile, controller, forecaster), sort (created,
duration, RMSE), paging with the total in X-Total-Count, 422 on bad values, and only the
caller's organisation's runs."""

from __future__ import annotations

from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from dpflex.api.app import create_app
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import RunRow
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
)

#: (fleet index, controller, forecast, status, duration [s], RMSE [kW]) of the runs made
RUNS = [
    (0, "greedy", "perfect", "succeeded", 30.0, 2.0),
    (0, "miqp", "persistence", "succeeded", 10.0, 0.5),
    (1, "greedy", "persistence", "failed", 20.0, None),
    (1, "miqp", "perfect", "succeeded", 40.0, 1.0),
    (0, "greedy", "clearsky-persistence", "queued", None, None),
]


@pytest.fixture
def world(settings):
    """The runs of RUNS in Local (through the API, then given their status, times and
    metrics in the database), and one run of another organisation."""
    key = create_key(settings)
    with TestClient(
        create_app(settings.model_copy(update={"embedded_worker": False})), headers=bearer(key)
    ) as client:
        fleets = [upload_fleet(client, fleet_csv(3)).json()["id"] for _ in range(2)]
        profile = upload_profile(client, profile_csv(3)).json()["id"]
        ids = []
        for fleet, controller, forecast, *_ in RUNS:
            r = client.post(
                "/api/runs",
                json=run_body(
                    fleets[fleet],
                    profile,
                    steps=3,
                    control={"controller": controller, "forecast": forecast},
                ),
            )
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        other_key = create_key(settings, email="b@example.org", org="Other")
        other_client = TestClient(client.app, headers=bearer(other_key))
        of = upload_fleet(other_client, fleet_csv(3)).json()["id"]
        op = upload_profile(other_client, profile_csv(3)).json()["id"]
        other_run = other_client.post("/api/runs", json=run_body(of, op, steps=3)).json()["id"]
        db = Database.from_settings(settings)
        start = utcnow() - timedelta(hours=1)
        with db.write() as s:
            for run_id, (_, _, _, status, duration_s, rmse) in zip(ids, RUNS, strict=True):
                values = {"status": status}
                if duration_s is not None:
                    values |= {
                        "started_at": start,
                        "finished_at": start + timedelta(seconds=duration_s),
                    }
                if rmse is not None:
                    values["metrics"] = {"rmse_all_kw": rmse, "steps": 3}
                s.execute(update(RunRow).where(RunRow.id == run_id).values(**values))
        db.dispose()
        yield client, ids, fleets, profile, other_run


def _ids(client, query: str) -> list[int]:
    r = client.get(f"/api/runs{query}")
    assert r.status_code == 200, r.text
    return [x["id"] for x in r.json()]


def test_filters_select_the_runs_of_a_status_fleet_profile_controller_forecaster(world):
    client, ids, fleets, profile, _ = world
    assert _ids(client, "") == ids[::-1]
    assert _ids(client, "?status=succeeded") == [ids[3], ids[1], ids[0]]
    assert _ids(client, f"?fleet_id={fleets[1]}") == [ids[3], ids[2]]
    assert _ids(client, f"?profile_id={profile}") == ids[::-1]
    assert _ids(client, "?controller=miqp") == [ids[3], ids[1]]
    assert _ids(client, "?forecaster=persistence") == [ids[2], ids[1]]
    assert _ids(client, f"?controller=greedy&fleet_id={fleets[0]}&forecaster=perfect") == [ids[0]]
    assert _ids(client, "?forecaster=ml") == []


def test_sort_by_duration_and_rmse_with_unknown_values_last(world):
    client, ids, *_ = world
    assert _ids(client, "?sort=duration&order=asc") == [ids[1], ids[2], ids[0], ids[3], ids[4]]
    assert _ids(client, "?sort=duration") == [ids[3], ids[0], ids[2], ids[1], ids[4]]
    # the runs without an RMSE (failed, queued) come last, newest first
    assert _ids(client, "?sort=rmse&order=asc") == [ids[1], ids[3], ids[0], ids[4], ids[2]]
    assert _ids(client, "?sort=rmse&order=desc") == [ids[0], ids[3], ids[1], ids[4], ids[2]]
    assert _ids(client, "?sort=created&order=asc") == ids
    runs = {r["id"]: r for r in client.get("/api/runs").json()}
    assert runs[ids[0]]["duration_s"] == pytest.approx(30.0)
    assert runs[ids[4]]["duration_s"] is None


def test_pages_carry_the_total_of_all_pages(world):
    client, ids, *_ = world
    r = client.get("/api/runs?limit=2&offset=0")
    assert r.headers["x-total-count"] == "5"
    assert [x["id"] for x in r.json()] == [ids[4], ids[3]]
    r = client.get("/api/runs?limit=2&offset=4")
    assert [x["id"] for x in r.json()] == [ids[0]]
    assert r.headers["x-total-count"] == "5"
    r = client.get("/api/runs?limit=1&status=succeeded&sort=rmse&order=asc")
    assert [x["id"] for x in r.json()] == [ids[1]] and r.headers["x-total-count"] == "3"
    assert client.get("/api/runs?offset=99").json() == []
    assert client.get("/api/runs?offset=99").headers["x-total-count"] == "5"


@pytest.mark.parametrize(
    "query",
    [
        "?status=done",
        "?controller=pid",
        "?forecaster=oracle",
        "?sort=name",
        "?order=up",
        "?limit=0",
        "?limit=1001",
        "?offset=-1",
        "?fleet_id=0",
        "?profile_id=abc",
        "?sort=rmse&order=sideways",
    ],
)
def test_bad_query_values_are_refused_with_422(world, query):
    client, *_ = world
    r = client.get(f"/api/runs{query}")
    assert r.status_code == 422, (query, r.text)


def test_another_organisations_runs_are_never_listed_nor_counted(world):
    client, ids, fleets, _, other_run = world
    assert other_run not in _ids(client, "?limit=1000")
    assert client.get("/api/runs").headers["x-total-count"] == "5"
    # filtering by another organisation's fleet finds nothing
    with TestClient(
        client.app,
        headers=bearer(create_key(client.app.state.settings, email="b@example.org", org="Other")),
    ) as other:
        assert _ids(other, "") == [other_run]
        assert _ids(other, f"?fleet_id={fleets[0]}") == []
        assert other.get(f"/api/runs?fleet_id={fleets[0]}").headers["x-total-count"] == "0"
