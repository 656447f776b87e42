"""Migration 0009 (live sessions) goes up and down on SQLite and PostgreSQL with the
ledger in it: a release's spends survive both ways; after it a spend may belong to a live
session (no release, ``live_session_id`` set), once per (source, instant, session); going
down removes the live tables and the sessions' spends (0008 cannot hold a spend without
a release), and up again works."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from dpflex.storage import migrate
from dpflex.storage.database import Database

LIVE_TABLES = {"live_sessions", "live_building_readings", "live_meter_readings",
               "live_steps", "live_commands", "live_alarms"}
T0 = datetime(2024, 7, 1, 12, tzinfo=UTC)


def _tables(db: Database) -> set[str]:
    return set(inspect(db.engine).get_table_names())


def _seed_release_spend(db: Database) -> None:
    with db.engine.begin() as conn:
        conn.execute(text("INSERT INTO organisations (name, created_at, privacy_delta) "
                          "VALUES ('o', :t, 1e-6)"), {"t": T0})
        conn.execute(text("INSERT INTO pv_sources (organisation_id, name, is_default, "
                          "created_at) VALUES (1, 's', true, :t)"), {"t": T0})
        conn.execute(text(
            "INSERT INTO releases (organisation_id, pv_source_id, token_hash, "
            "created_by_actor, created_at, mechanism, steps, t_step_h, epsilon_per_step, "
            "rho_per_step, epsilon_per_day, step_starts, timestamps, reference_kw, "
            "new_instants, spend, privacy) VALUES (1, 1, 'h', 'a', :t, 'laplace', 1, 1.0, "
            "0.1, 0.005, 0.1, '[]', '[]', '[]', 1, '{}', '{}')"), {"t": T0})
        conn.execute(text(
            "INSERT INTO privacy_spends (organisation_id, source_id, instant_utc, run_id, "
            "release_id, mechanism, noise_scale_kw, created_at) VALUES (1, 1, :t, 5, 1, "
            "'laplace', 10.0, :t)"), {"t": T0})


def _live_spend(db: Database, session_id: int) -> None:
    with db.engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO privacy_spends (organisation_id, source_id, instant_utc, run_id, "
            "release_id, live_session_id, mechanism, noise_scale_kw, created_at) VALUES "
            "(1, 1, :t, NULL, NULL, :s, 'laplace', 10.0, :t)"), {"t": T0, "s": session_id})


def _spends(db: Database) -> int:
    with db.engine.connect() as conn:
        return int(conn.execute(text("SELECT count(*) FROM privacy_spends")).scalar_one())


def test_0009_goes_down_and_up_with_the_ledger_in_it(settings, db):
    assert LIVE_TABLES <= _tables(db)
    _seed_release_spend(db)
    _live_spend(db, 1)
    _live_spend(db, 2)  # another session's draw at the same instant
    with pytest.raises(IntegrityError):  # one spend per (source, instant, session)
        _live_spend(db, 1)
    assert _spends(db) == 3
    migrate.downgrade(settings, "0008")
    assert not LIVE_TABLES & _tables(db)
    assert _spends(db) == 1  # the release's spend stays; the sessions' cannot
    with pytest.raises(IntegrityError):  # 0008: a spend needs its release
        with db.engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO privacy_spends (organisation_id, source_id, instant_utc, "
                "run_id, release_id, mechanism, noise_scale_kw, created_at) VALUES "
                "(1, 1, :t, 6, NULL, 'laplace', 10.0, :t)"), {"t": T0})
    migrate.upgrade(settings)
    assert LIVE_TABLES <= _tables(db) and _spends(db) == 1
    _live_spend(db, 1)
    assert _spends(db) == 2
