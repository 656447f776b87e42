"""Health, demo, upload limit (413), the dashboard placeholder and static files, OpenAPI."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from dpflex.storage.migrate import SchemaOutdatedError
from service_support import bearer, create_key, fleet_csv, migrated_settings, upload_fleet


def test_health_reports_database_and_queue(client, backend):
    r = client.get("/api/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["database"] == "ok"
    assert body["queue"] == ("sqlite ok" if backend == "sqlite" else "redis ok")


def test_the_demo_is_loaded_once_and_suggests_a_run(idle_client):
    client = idle_client
    first = client.post("/api/demo")
    assert first.status_code == 200, first.text
    body = first.json()
    assert body["created"] is True
    assert body["fleet"]["name"] == "demo fleet" and body["fleet"]["buildings"] == 100
    assert body["profile"]["name"] == "demo profile" and body["profile"]["steps"] == 432
    assert body["privacy"] == {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0}
    again = client.post("/api/demo").json()
    assert again["created"] is False
    assert (again["fleet"]["id"], again["profile"]["id"]) == (body["fleet"]["id"],
                                                              body["profile"]["id"])
    assert len(client.get("/api/fleets").json()) == 1
    assert len(client.get("/api/profiles").json()) == 1
    run = client.post("/api/runs", json=body["run_request"])
    assert run.status_code == 202 and run.json()["accounting"]["epsilon_per_day"] == \
        pytest.approx(14.4)


@pytest.fixture
def small_limit_client(backend, tmp_path):
    with migrated_settings(backend, tmp_path, upload_limit_mb=0.01) as settings, \
            TestClient(create_app(settings), headers=bearer(create_key(settings))) as client:
        yield client


def test_a_body_above_the_upload_limit_is_413_and_nothing_is_stored(small_limit_client):
    client = small_limit_client
    big = fleet_csv(200)  # about 40 kB > 10 kB
    assert len(big.encode()) > 0.01 * 1024 * 1024
    r = upload_fleet(client, big)
    assert r.status_code == 413, r.text
    assert r.json()["error"] == "UploadTooLargeError" and "upload limit" in r.json()["detail"]

    def chunks():  # no Content-Length: the limit is enforced while the body streams
        data = b'{"name": "x", "buildings": [' + b" " * 20000 + b"]}"
        for i in range(0, len(data), 1000):
            yield data[i:i + 1000]

    r = client.post("/api/fleets", content=chunks(),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    assert client.get("/api/fleets").json() == []
    assert upload_fleet(client, fleet_csv(3)).status_code == 201


@pytest.mark.parametrize("path", ["/api/runs", "/api/privacy/accounting", "/api/fleets",
                                  "/api/profiles"])
def test_a_chunked_body_above_the_limit_is_413_on_every_route(small_limit_client, path):
    client = small_limit_client

    def chunks():  # no Content-Length: JSON that only passes the limit while it streams
        data = b'{"privacy": {"epsilon": 1, "sensitivity_kw": 3}, "steps": 24, "pad": "' + \
            b"x" * 20000 + b'"}'
        for i in range(0, len(data), 1000):
            yield data[i:i + 1000]

    r = client.post(path, content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    assert r.json()["error"] == "UploadTooLargeError"
    assert client.get("/api/runs").json() == [] and client.get("/api/fleets").json() == []


def test_without_a_frontend_the_root_is_a_placeholder(client):
    r = client.get("/")
    assert r.status_code == 200 and "/docs" in r.text
    assert client.get("/docs").status_code == 200


def test_the_frontend_folder_is_served_with_an_spa_route(tmp_path):
    front = tmp_path / "frontend"
    (front / "js").mkdir(parents=True)
    (front / "index.html").write_text("<!doctype html><title>dash</title>")
    (front / "js" / "main.js").write_text("export {};")
    with migrated_settings("sqlite", tmp_path, frontend_dir=front) as settings, \
            TestClient(create_app(settings)) as client:
        assert "dash" in client.get("/").text
        assert client.get("/js/main.js").text == "export {};"
        assert "dash" in client.get("/runs/17").text
        assert client.get("/api/health").status_code == 200


def test_the_openapi_schema_has_every_path_scripts_rely_on(client):
    paths = set(client.get("/openapi.json").json()["paths"])
    assert paths >= {
        "/api/health", "/api/fleets", "/api/fleets/{fleet_id}",
        "/api/fleets/{fleet_id}/buildings.csv", "/api/profiles", "/api/profiles/{profile_id}",
        "/api/profiles/{profile_id}.csv", "/api/runs", "/api/runs/{run_id}",
        "/api/runs/{run_id}/cancel", "/api/runs/{run_id}/timeseries.csv",
        "/api/runs/{run_id}/buildings.csv", "/api/runs/{run_id}/manifest.json", "/api/demo",
    }


def test_an_unmigrated_database_stops_the_app_with_a_clear_message(tmp_path):
    from service_support import sqlite_settings

    with pytest.raises(SchemaOutdatedError, match="dpflex migrate"), \
            TestClient(create_app(sqlite_settings(tmp_path))):
        pass
