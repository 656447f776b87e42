"""Run the Alembic migrations of ``migrations/`` (``dpflex migrate``, tests, bench).

Whether a database is at the latest migration is asked without Alembic
(:mod:`dpflex.storage.schema_version`); :func:`head_revision` and
:func:`current_revision` here are Alembic's own answers."""

from __future__ import annotations

from collections.abc import Callable

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from dpflex.config import Settings
from dpflex.storage.database import create_db_engine
from dpflex.storage.schema_version import SchemaOutdatedError as SchemaOutdatedError
from dpflex.storage.schema_version import check_current as check_current
from dpflex.storage.schema_version import check_current_within as check_current_within


def alembic_config(settings: Settings) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(settings.resolved_migrations_dir()))
    return cfg


def _with_connection(settings: Settings, action: Callable[[Config], None]) -> None:
    """Run an Alembic command on one connection to the database of ``settings``.

    On SQLite, foreign keys are off while migrations run (Alembic's batch mode rebuilds a
    table by copying it and dropping the original, which with foreign keys on would
    cascade to the rows that refer to it) and checked before the commit.
    """
    engine = create_db_engine(settings)
    try:
        with engine.connect() as conn:
            sqlite = conn.dialect.name == "sqlite"
            if sqlite:  # outside any transaction, where SQLite honours it
                conn.connection.dbapi_connection.execute(  # type: ignore[union-attr]
                    "PRAGMA foreign_keys = OFF")
            try:
                with conn.begin():
                    cfg = alembic_config(settings)
                    cfg.attributes["connection"] = conn
                    action(cfg)
                    if sqlite:
                        broken = conn.exec_driver_sql("PRAGMA foreign_key_check").all()
                        if broken:
                            raise RuntimeError(f"migration broke foreign keys: {broken[:5]}")
            finally:
                if sqlite:
                    conn.connection.dbapi_connection.execute(  # type: ignore[union-attr]
                        "PRAGMA foreign_keys = ON")
    finally:
        engine.dispose()


def upgrade(settings: Settings, revision: str = "head") -> None:
    """Bring the database of ``settings`` to ``revision`` (default: the latest)."""
    _with_connection(settings, lambda cfg: command.upgrade(cfg, revision))


def downgrade(settings: Settings, revision: str) -> None:
    _with_connection(settings, lambda cfg: command.downgrade(cfg, revision))


def head_revision(settings: Settings) -> str | None:
    return ScriptDirectory.from_config(alembic_config(settings)).get_current_head()


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()
