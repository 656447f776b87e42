"""Run the Alembic migrations of ``migrations/`` (``dpflex migrate``, tests, bench)."""

from __future__ import annotations

import threading
from collections.abc import Callable

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from dpflex.config import Settings
from dpflex.storage.database import create_db_engine
from dpflex.storage.errors import DatabaseUnreachableError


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


class SchemaOutdatedError(RuntimeError):
    """The database is not at the latest migration (run ``dpflex migrate``)."""


def check_current(engine: Engine, settings: Settings) -> None:
    """Raise :class:`SchemaOutdatedError` unless the database is at the head revision."""
    current, head = current_revision(engine), head_revision(settings)
    if current != head:
        raise SchemaOutdatedError(
            f"the database {engine.url.render_as_string(hide_password=True)} is at "
            f"migration {current or 'none (empty)'}, the code needs {head}: run "
            "`dpflex migrate` (or `alembic upgrade head`) first"
        )


def check_current_within(engine: Engine, settings: Settings, timeout_s: float) -> None:
    """:func:`check_current`, giving up after ``timeout_s`` with DatabaseUnreachableError
    (the check runs in a daemon thread, which a stalled database may keep)."""
    outcome: dict[str, BaseException | None] = {}

    def check() -> None:
        try:
            check_current(engine, settings)
            outcome["error"] = None
        except BaseException as err:
            outcome["error"] = err

    thread = threading.Thread(target=check, name="dpflex-schema-check", daemon=True)
    thread.start()
    thread.join(timeout_s)
    where = engine.url.render_as_string(hide_password=True)
    if "error" not in outcome:
        raise DatabaseUnreachableError(
            f"the database {where} did not answer within {timeout_s:g} s "
            "(DPFLEX_STARTUP_TIMEOUT_S): is it running and reachable?")
    err = outcome["error"]
    if isinstance(err, SchemaOutdatedError):
        raise err
    if err is not None:
        raise DatabaseUnreachableError(
            f"the database {where} cannot be used: {type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}") from err
