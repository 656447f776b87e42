"""The ledger survives the move to PV sources: a database at 0004 holding releases made
the way 0004 kept them (one ledger per profile data fingerprint, a run released twice)
is upgraded; every organisation gets a default source holding its profiles, whose
sensitivity is the largest any release claimed; every release's instants become spends
on that source (the run released twice spends once); budgets and the audit log are
kept; the app then refuses what the moved spends leave no room for. 0005 goes down and
up again with the releases in it."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime, timedelta

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from dpflex.api.app import create_app
from dpflex.storage import migrate
from dpflex.storage.database import normalise_url
from release_support import PROFILE_STEPS, succeeded_run, upload_inputs
from service_support import BACKENDS as _BACKENDS
from service_support import bearer, create_key, migrated_settings

#: the revision this migration follows (the releases table as 0004 made it)
BEFORE = "0007"

_releases = sa.table(
    "releases", *(sa.column(c) for c in (
        "organisation_id", "ledger_id", "run_id", "profile_id", "data_fingerprint",
        "token_hash", "created_by", "created_by_actor", "created_at", "mechanism", "steps",
        "t_step_h", "epsilon_per_step", "rho_per_step", "delta_per_step",
        "epsilon_per_day")),
    sa.column("step_starts", sa.JSON()), sa.column("timestamps", sa.JSON()),
    sa.column("reference_kw", sa.JSON()), sa.column("privacy", sa.JSON()),
)


def _engine(settings):
    return create_engine(
        normalise_url(settings.database_url),
        connect_args=(
            {"options": f"-csearch_path={settings.database_schema}"}
            if settings.database_schema
            else {}
        ),
    )


def _count(settings, sql):
    engine = _engine(settings)
    try:
        with engine.connect() as conn:
            return conn.execute(text(sql)).scalar_one()
    finally:
        engine.dispose()


def _old_release(run_id, profile_id, k, sensitivity_kw, epsilon, starts):
    """A release row as 0004's code wrote it."""
    scale = sensitivity_kw / epsilon
    return {
        "organisation_id": 1, "ledger_id": 1, "run_id": run_id, "profile_id": profile_id,
        "data_fingerprint": "0" * 64, "token_hash": hashlib.sha256(f"t{k}".encode()).hexdigest(),
        "created_by": None, "created_by_actor": "old code", "created_at": datetime.now(UTC),
        "mechanism": "laplace", "steps": len(starts), "t_step_h": 1.0,
        "epsilon_per_step": epsilon, "rho_per_step": epsilon**2 / 2, "delta_per_step": None,
        "epsilon_per_day": epsilon * len(starts), "step_starts": starts, "timestamps": starts,
        "reference_kw": [1.0] * len(starts),
        "privacy": {"mechanism": "laplace", "epsilon_per_step": epsilon,
                    "epsilon_per_day": epsilon * len(starts), "sensitivity_kw": sensitivity_kw,
                    "noise_scale_kw": scale},
    }


@pytest.mark.parametrize("backend", _BACKENDS)
def test_releases_of_0004_move_onto_their_default_sources_ledger(backend, tmp_path):
    with migrated_settings(backend, tmp_path) as settings:
        key = create_key(settings)
        with TestClient(create_app(settings), headers=bearer(key)) as client:
            fleet_id, profile_id = upload_inputs(client, sensitivity_kw=None)
            run_a = succeeded_run(client, fleet_id, profile_id)
            run_b = succeeded_run(client, fleet_id, profile_id, steps=12, sensitivity_kw=5.0)
            run_c = succeeded_run(client, fleet_id, profile_id)
            start = datetime.fromisoformat(
                client.get(f"/api/profiles/{profile_id}").json()["start"])
        starts = [(start + timedelta(hours=k)).astimezone(UTC).isoformat()
                  for k in range(PROFILE_STEPS)]
        migrate.downgrade(settings, BEFORE)
        engine = _engine(settings)
        try:
            with engine.begin() as conn:
                conn.execute(text("UPDATE organisations SET privacy_budget_epsilon_per_day = 30"))
                conn.execute(text("INSERT INTO privacy_ledgers (organisation_id, "
                                  "data_fingerprint, created_at) VALUES (1, :f, :t)"),
                             {"f": "0" * 64, "t": datetime.now(UTC)})
                conn.execute(_releases.insert(), [
                    _old_release(run_a, profile_id, 1, 3.0, 0.5, starts),
                    _old_release(run_a, profile_id, 2, 3.0, 0.5, starts),  # the same draw
                    _old_release(run_b, profile_id, 3, 5.0, 0.5, starts[:12]),
                ])
        finally:
            engine.dispose()
        audit_before = _count(settings, "SELECT count(*) FROM audit_log")
        migrate.upgrade(settings)
        assert _count(settings, "SELECT count(*) FROM pv_sources WHERE is_default") == _count(
            settings, "SELECT count(*) FROM organisations")
        assert _count(settings, "SELECT sensitivity_kw FROM pv_sources") == 5.0
        assert _count(settings, "SELECT count(*) FROM profiles WHERE pv_source_id IS NULL") == 0
        assert _count(settings, "SELECT count(*) FROM privacy_spends") == PROFILE_STEPS + 12
        assert _count(settings, "SELECT sum(new_instants) FROM releases") == PROFILE_STEPS + 12
        assert _count(settings, "SELECT new_instants FROM releases WHERE id = 2") == 0
        assert _count(settings, "SELECT privacy_budget_epsilon_per_day FROM organisations") == 30
        assert _count(settings, "SELECT count(*) FROM audit_log") == audit_before
        with TestClient(create_app(settings), headers=bearer(key)) as client:
            ledger = client.get(f"/api/profiles/{profile_id}/ledger").json()
            assert len(ledger["releases"]) == 3
            assert ledger["pv_source"] == {"id": 1, "name": "Default", "sensitivity_kw": 5.0}
            # against the source's 5 kW run a (b = 6 kW) spends 5/6 per step, run b
            # (b = 10 kW) 1/2: 24 + 12 spends in the fullest window
            assert ledger["epsilon_basic_max_window"] == pytest.approx(
                PROFILE_STEPS * 5 / 6 + 12 * 5 / 10)
            assert max(ledger["windows"]["spends"]) == PROFILE_STEPS + 12
            again = client.post(f"/api/runs/{run_a}/releases")  # the same draw: free
            assert again.status_code == 201 and again.json()["new_instants"] == 0
            refused = client.post(f"/api/runs/{run_c}/releases")  # PLD 35.4 > 30
            assert refused.status_code == 409, refused.text
            assert refused.json()["error"] == "PrivacyBudgetExceededError"
        migrate.downgrade(settings, BEFORE)  # down keeps the releases on one ledger
        assert _count(settings, "SELECT count(*) FROM releases") == 4
        assert _count(settings, "SELECT count(DISTINCT ledger_id) FROM releases") == 1
        migrate.upgrade(settings)
        assert _count(settings, "SELECT count(*) FROM privacy_spends") == PROFILE_STEPS + 12
