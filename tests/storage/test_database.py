"""Engine set-up (SQLite WAL, busy timeout, foreign keys, BEGIN IMMEDIATE for writes)
and migrations (they build exactly the models' schema, and go down and up again)."""

from __future__ import annotations

import sqlite3

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import text

from dpflex.storage import migrate
from dpflex.storage.database import Database, normalise_url
from dpflex.storage.models import Base
from service_support import sqlite_settings


def test_postgres_urls_use_psycopg_3():
    assert normalise_url("postgresql://u@h/db").drivername == "postgresql+psycopg"
    assert normalise_url("postgres://u@h/db").drivername == "postgresql+psycopg"
    assert normalise_url("sqlite:///x.db").drivername == "sqlite"


def test_migrations_build_exactly_the_models_schema(db):
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []


def test_migrations_go_down_and_up_again(settings, db):
    head = migrate.head_revision(settings)
    assert migrate.current_revision(db.engine) == head
    migrate.downgrade(settings, "base")
    assert migrate.current_revision(db.engine) is None
    migrate.upgrade(settings)
    assert migrate.current_revision(db.engine) == head


def test_sqlite_connections_use_wal_busy_timeout_and_foreign_keys(tmp_path):
    settings = sqlite_settings(tmp_path, sqlite_busy_timeout_s=7.5)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    with db.read() as session:
        assert session.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert session.execute(text("PRAGMA busy_timeout")).scalar() == 7500
        assert session.execute(text("PRAGMA foreign_keys")).scalar() == 1
    db.dispose()


def test_sqlite_write_sessions_take_the_write_lock_at_begin(tmp_path):
    """BEGIN IMMEDIATE: while a write session is open (before it writes anything), another
    writer cannot start; a read session does not block writers (WAL)."""
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    db = Database.from_settings(settings)
    path = str(tmp_path / "dpflex.sqlite3")
    other = sqlite3.connect(path, timeout=0, isolation_level=None)
    with db.write() as session:
        session.execute(text("SELECT 1"))  # the transaction has begun, nothing written
        with pytest.raises(sqlite3.OperationalError, match="locked"):
            other.execute("BEGIN IMMEDIATE")
    other.execute("BEGIN IMMEDIATE")
    other.execute("ROLLBACK")
    with db.read() as session:
        session.execute(text("SELECT count(*) FROM fleets")).scalar()
        other.execute("BEGIN IMMEDIATE")  # readers do not block a writer
        other.execute("ROLLBACK")
    other.close()
    db.dispose()


_SLOW_SQL = {
    # a recursive count to 10^9: seconds of work on either database
    "sqlite": "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c "
              "WHERE x < 1000000000) SELECT count(*) FROM c",
    "postgres": "SELECT pg_sleep(30)",
}


def test_a_statement_longer_than_the_statement_timeout_is_interrupted(settings, backend):
    from sqlalchemy.exc import OperationalError

    db = Database.from_settings(settings.model_copy(
        update={"database_statement_timeout_s": 0.3}))
    try:
        with pytest.raises(OperationalError), db.engine.connect() as conn:
            conn.execute(text(_SLOW_SQL[backend]))
        with db.engine.connect() as conn:  # the next statement has its own time again
            assert conn.execute(text("SELECT 1")).scalar() == 1
    finally:
        db.dispose()


def test_a_write_whose_caller_gave_up_rolls_back(db):
    import threading

    from dpflex.storage import fleets as fleet_repo
    from dpflex.storage.accounts import local_organisation_id as local_org
    from dpflex.storage.clock import utcnow
    from dpflex.storage.database import CallerGoneError, watch_caller
    from service_support import small_fleet

    gone = threading.Event()

    def write_after_the_caller_left():
        watch_caller(gone)
        with db.write() as s:
            fleet_repo.create_fleet(session=s, organisation_id=local_org(session=s),
                                    name="late", fleet=small_fleet(2),
                                    sha256="0" * 64, now=utcnow())
            gone.set()  # the request was answered 503 meanwhile

    import contextvars

    with pytest.raises(CallerGoneError):
        contextvars.copy_context().run(write_after_the_caller_left)
    with db.read() as s:
        assert fleet_repo.list_fleets(session=s, organisation_id=local_org(session=s), limit=10,
                                      offset=0) == []
