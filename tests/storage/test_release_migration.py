"""The ledger survives a restart and a migration: a database with data at 0003 is
upgraded to 0004 (its organisations get no budget, and nothing else changes), a release
made afterwards stays spent for a new app on the same database (and after `upgrade
head` again), and 0004 goes down and up again with releases in it."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from dpflex.api.app import create_app
from dpflex.storage import migrate
from dpflex.storage.database import normalise_url
from release_support import EPSILON_PER_DAY, set_budget, succeeded_run, upload_inputs
from service_support import BACKENDS as _BACKENDS
from service_support import bearer, create_key, migrated_settings


def _count(settings, sql):
    engine = create_engine(
        normalise_url(settings.database_url),
        connect_args=(
            {"options": f"-csearch_path={settings.database_schema}"}
            if settings.database_schema
            else {}
        ),
    )
    try:
        with engine.connect() as conn:
            return conn.execute(text(sql)).scalar_one()
    finally:
        engine.dispose()


@pytest.mark.parametrize("backend", _BACKENDS)
def test_the_ledger_survives_a_migration_from_0003_and_a_restart(backend, tmp_path):
    with migrated_settings(backend, tmp_path) as settings:
        key = create_key(settings)
        with TestClient(create_app(settings), headers=bearer(key)) as client:
            fleet_id, profile_id = upload_inputs(client)
            run_id = succeeded_run(client, fleet_id, profile_id)
        migrate.downgrade(settings, "0003")  # the data as 0003 had it
        assert _count(settings, "SELECT count(*) FROM runs") == 1
        migrate.upgrade(settings)
        assert (
            _count(
                settings,
                "SELECT count(*) FROM organisations WHERE "
                "privacy_budget_epsilon_per_day IS NULL AND privacy_delta = 1e-06",
            )
            == _count(settings, "SELECT count(*) FROM organisations")
            == 1
        )
        with TestClient(create_app(settings), headers=bearer(key)) as client:
            assert client.get("/api/organisation/privacy-budget").json()["set"] is False
            assert client.get(f"/api/runs/{run_id}").json()["status"] == "succeeded"
            assert (
                client.post(f"/api/runs/{run_id}/releases").json()["error"]
                == "PrivacyBudgetNotSetError"
            )
            set_budget(client, 1.5 * EPSILON_PER_DAY)
            made = client.post(f"/api/runs/{run_id}/releases")
            assert made.status_code == 201, made.text
            url = made.json()["url"]
        migrate.upgrade(settings)  # a no-op at head: nothing lost
        with TestClient(create_app(settings), headers=bearer(key)) as client:  # a restart
            refused = client.post(f"/api/runs/{run_id}/releases")
            assert refused.status_code == 409
            assert refused.json()["budget"]["epsilon_spent"] == pytest.approx(EPSILON_PER_DAY)
            path = "/" + url.split("://", 1)[1].split("/", 1)[1]
            assert client.get(path, headers={"Authorization": ""}).status_code == 200
        migrate.downgrade(settings, "0003")  # going down drops the ledger, keeps the rest
        migrate.upgrade(settings)
        assert _count(settings, "SELECT count(*) FROM releases") == 0
        assert _count(settings, "SELECT count(*) FROM runs") == 1
