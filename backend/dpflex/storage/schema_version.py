"""Is the database at the latest migration? Every command that uses the database asks
first (``dpflex serve``, ``worker``, ``users``, ``keys``, ``orgs``, ``sources``).

Answered without importing Alembic (which costs the account commands more than half a
second at start-up): the latest migration is read from the ``revision`` and
``down_revision`` of the files in ``migrations/versions`` (the one revision no other
names as its parent), the database's from the ``alembic_version`` table that Alembic
writes. ``tests/storage/test_schema_version.py`` checks both against Alembic's own
answers. Migrating (:mod:`dpflex.storage.migrate`) is Alembic's job.
"""

from __future__ import annotations

import ast
import threading
from pathlib import Path

from sqlalchemy import Engine, text

from dpflex.config import Settings
from dpflex.storage.errors import DatabaseUnreachableError
from dpflex.storage.errors import SchemaOutdatedError as SchemaOutdatedError

VERSION_TABLE = "alembic_version"
"""Where Alembic keeps the revision a database is at (column ``version_num``)."""


def _names(node: ast.expr | None) -> tuple[str, ...]:
    """The revisions a ``down_revision`` value names (None, a string or a tuple)."""
    if node is None:
        return ()
    value = ast.literal_eval(node)
    if value is None:
        return ()
    return (value,) if isinstance(value, str) else tuple(value)


def _revision_of(path: Path) -> tuple[str, tuple[str, ...]] | None:
    """(revision, its parents) of a migration file, None for a file that is none."""
    revision: str | None = None
    parents: tuple[str, ...] = ()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        target, value = None, None
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target, value = node.targets[0], node.value
        elif isinstance(node, ast.AnnAssign):
            target, value = node.target, node.value
        if not isinstance(target, ast.Name):
            continue
        if target.id == "revision" and value is not None:
            found = ast.literal_eval(value)
            revision = found if isinstance(found, str) else None
        elif target.id == "down_revision":
            parents = _names(value)
    return None if revision is None else (revision, parents)


def migration_heads(migrations_dir: Path) -> list[str]:
    """The revisions of ``migrations_dir/versions`` that no other revision builds on,
    sorted (one, unless the history has branches)."""
    revisions: set[str] = set()
    parents: set[str] = set()
    for path in sorted((migrations_dir / "versions").glob("*.py")):
        found = _revision_of(path)
        if found is not None:
            revisions.add(found[0])
            parents.update(found[1])
    return sorted(revisions - parents)


def head_revision(settings: Settings) -> str | None:
    """The latest migration of the code (None: there is none)."""
    heads = migration_heads(settings.resolved_migrations_dir())
    if len(heads) > 1:
        raise RuntimeError(f"the migrations have {len(heads)} heads ({', '.join(heads)}): "
                           "merge them")
    return heads[0] if heads else None


def current_revision(engine: Engine) -> str | None:
    """The migration the database is at (None: not migrated, an empty database)."""
    with engine.connect() as conn:
        if not engine.dialect.has_table(conn, VERSION_TABLE):
            return None
        rows = conn.execute(text(f"SELECT version_num FROM {VERSION_TABLE}")).all()
    if len(rows) > 1:
        raise RuntimeError(f"the database is at {len(rows)} migrations at once "
                           f"({', '.join(sorted(str(r[0]) for r in rows))})")
    return str(rows[0][0]) if rows else None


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
