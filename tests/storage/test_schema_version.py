"""Whether the database is at the latest migration, answered without Alembic
(:mod:`dpflex.storage.schema_version`), agrees with Alembic's own answers: the head of
``migrations/versions`` and the revision a database is at (empty, migrated, downgraded),
on SQLite and PostgreSQL; a history with two heads is refused, a merge has one."""

from __future__ import annotations

from pathlib import Path

import pytest

from dpflex.storage import migrate, schema_version
from dpflex.storage.database import Database
from service_support import BACKENDS, sqlite_settings


def test_the_head_is_alembics():
    settings = sqlite_settings(Path("/nonexistent"))
    head = migrate.head_revision(settings)
    assert head is not None
    assert schema_version.head_revision(settings) == head
    assert schema_version.migration_heads(settings.resolved_migrations_dir()) == [head]


def _write(versions: Path, revision: str, down: str) -> None:
    (versions / f"{revision}_x.py").write_text(
        f'"""A migration."""\nrevision: str = "{revision}"\ndown_revision = {down}\n'
        "branch_labels = None\n\n\ndef upgrade() -> None:\n    revision = 'not this'\n")


def test_branches_are_refused_and_a_merge_is_one_head(tmp_path):
    versions = tmp_path / "versions"
    versions.mkdir()
    (versions / "__init__.py").write_text("")
    _write(versions, "a1", "None")
    _write(versions, "b1", "'a1'")
    _write(versions, "c1", "'a1'")
    assert schema_version.migration_heads(tmp_path) == ["b1", "c1"]
    with pytest.raises(RuntimeError, match="2 heads"):
        schema_version.head_revision(sqlite_settings(tmp_path, migrations_dir=tmp_path))
    _write(versions, "d1", "('b1', 'c1')")
    assert schema_version.head_revision(
        sqlite_settings(tmp_path, migrations_dir=tmp_path)) == "d1"


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_current_revision_is_alembics(backend, tmp_path):
    from service_support import postgres_settings

    if backend == "sqlite":
        settings = sqlite_settings(tmp_path)
        context = None
    else:
        context = postgres_settings(tmp_path)
        settings = context.__enter__()
    try:
        db = Database.from_settings(settings)
        try:
            assert schema_version.current_revision(db.engine) is None  # empty
            with pytest.raises(schema_version.SchemaOutdatedError, match="none \\(empty\\)"):
                schema_version.check_current(db.engine, settings)
            migrate.upgrade(settings)
            head = migrate.head_revision(settings)
            assert schema_version.current_revision(db.engine) == head == \
                migrate.current_revision(db.engine)
            schema_version.check_current(db.engine, settings)
            migrate.downgrade(settings, "0007")
            assert schema_version.current_revision(db.engine) == "0007" == \
                migrate.current_revision(db.engine)
            with pytest.raises(schema_version.SchemaOutdatedError,
                               match=f"at migration 0007, the code needs {head}"):
                schema_version.check_current(db.engine, settings)
        finally:
            db.dispose()
    finally:
        if context is not None:
            context.__exit__(None, None, None)
